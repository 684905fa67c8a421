"""The planner's args (services/dataflow.yml)."""

from __future__ import annotations

from typing import Annotated

import msgspec

from services.args import NodeArgs


class PlannerArgs(NodeArgs, frozen=True):
    state: Annotated[str, msgspec.Meta(
        description="the vehicle state the mission logic reads: sim/state or "
                    "state/estimate")] = "sim/state"
