"""The radio's args (services/dataflow.yml)."""

from __future__ import annotations

from typing import Annotated

import msgspec

from services.args import NodeArgs


class RadioArgs(NodeArgs, frozen=True):
    port: Annotated[str, msgspec.Meta(
        description='pyserial URL of the radio link; "": radio.port of the scenario')] = ""
