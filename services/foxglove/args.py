"""The live view's args (services/dataflow.yml)."""

from __future__ import annotations

from typing import Annotated

import msgspec

from services.args import NodeArgs


class FoxgloveArgs(NodeArgs, frozen=True):
    host: Annotated[str, msgspec.Meta(description="the WebSocket's address")] = "127.0.0.1"
    port: Annotated[int, msgspec.Meta(ge=0, le=65535,
                                      description="its TCP port (0: a free one)")] = 8765
