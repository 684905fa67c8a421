"""The recorder's args (services/dataflow.yml)."""

from __future__ import annotations

from typing import Annotated

import msgspec

from services.args import NodeArgs


class RecorderArgs(NodeArgs, frozen=True):
    out: Annotated[str, msgspec.Meta(description="the MCAP file it writes")] = "flight.mcap"
