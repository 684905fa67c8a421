"""Control's args (services/dataflow.yml)."""

from __future__ import annotations

from typing import Annotated

import msgspec

from services.args import NodeArgs


class ControlArgs(NodeArgs, frozen=True):
    state: Annotated[str, msgspec.Meta(
        description='the state it flies on, truth or estimate; "": control.state of the '
                    'scenario')] = ""
