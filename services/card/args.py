"""The card emulator's args (services/dataflow.yml)."""

from __future__ import annotations

from typing import Annotated

import msgspec

from services.args import NodeArgs


class CardArgs(NodeArgs, frozen=True):
    port: Annotated[str, msgspec.Meta(
        description="pyserial URL, or fd:N (a descriptor open in the process)")] = "loop://"
    clock: Annotated[str, msgspec.Meta(
        description="sim: off until the first sim/state, then on sim time; wall: on the "
                    "bench (services/card/node.py)")] = "sim"
