"""The estimator's args (services/dataflow.yml): the sim's (it takes the thrusts the vehicle
takes, the same way), its clock, and whether the commands reach the vehicle by radio."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from services.sim.args import SimArgs


class EstimatorArgs(SimArgs, frozen=True):
    clock: Annotated[Literal["sim", "wall"], msgspec.Meta(
        description="sim: ticks on sim/state's times; wall: at the control rate of wall "
                    "time, on the camera's time base (no simulator)")] = "sim"
    link: Annotated[bool, msgspec.Meta(
        description="the commands reach the vehicle through the radio link's codes")] = False

    def __post_init__(self):
        super().__post_init__()
        if self.clock == "wall" and self.mode != "realtime":
            raise ValueError("the wall clock (no simulator) needs mode realtime")
