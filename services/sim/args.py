"""The sim's args (services/dataflow.yml): how it advances, and where its thrusts come from."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from services.args import NodeArgs


class SimArgs(NodeArgs, frozen=True):
    mode: Annotated[Literal["lockstep", "realtime"], msgspec.Meta(
        description="lockstep: a step once every member acknowledged; realtime: one per "
                    "control period of wall time")] = "lockstep"
    thrust_from: Annotated[Literal["control/command", "card/output"], msgspec.Meta(
        description="the commanded thrusts, or what the joystick card drives (hardware in "
                    "the loop)")] = "control/command"

    def __post_init__(self):
        if self.thrust_from == "card/output" and self.mode != "realtime":
            raise ValueError("thrusts from card/output (hardware in the loop) need mode "
                             "realtime: the serial link runs on wall time")
