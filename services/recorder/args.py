"""The recorder's args (services/dataflow.yml)."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from services.args import NodeArgs


class RecorderArgs(NodeArgs, frozen=True):
    out: Annotated[str, msgspec.Meta(description="the MCAP file it writes")] = "flight.mcap"
    mode: Annotated[Literal["lockstep", "realtime"], msgspec.Meta(
        description="the flight's: in lockstep it acknowledges each state and target as it "
                    "arrives (a member of the sim's barrier); in real time it only "
                    "records")] = "lockstep"
