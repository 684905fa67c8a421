"""control service: state in, thrust command out (flatnav.control, eqs. 15-17, 30-34, 41).

The adapter decides the mode: ``hover`` before the plan starts and after it
ends (holding its last sample), ``track`` inside it, ``failsafe`` when the
state is invalid or the law reports itself invalid.
"""

from __future__ import annotations

from flatnav.config import Config
from flatnav.control import compute_command, failsafe_command, reference_time
from flatnav.messages import CONTROL_COMMAND, PLANNER_PLAN, SIM_STATE, ControlCommand, Plan, RefPoint
from flatnav.reference import ReferenceTrajectory, climb_profile, climb_reference
from flatnav.state import VehicleState
from services.bus import Bus


class ControlNode:
    def __init__(self, cfg: Config, bus: Bus):
        self.cfg, self.bus = cfg, bus
        self.climb = climb_profile(cfg.mission)
        self.trajectory: ReferenceTrajectory | None = None
        self.last_state: VehicleState | None = None
        self.invalid_states = 0
        bus.subscribe(SIM_STATE, self.on_state, on_invalid=self.on_invalid_state)
        bus.subscribe(PLANNER_PLAN, self.on_plan)

    def on_plan(self, msg: Plan) -> None:
        if msg.feasible:
            self.trajectory = ReferenceTrajectory.from_plan_message(msg)

    def reference(self, t: float):
        tr = self.trajectory
        if tr is not None and t >= tr.start:
            return tr.sample(t), ("track" if t <= tr.end else "hover")
        return climb_reference(self.cfg.mission, self.climb, t), "hover"

    def on_state(self, state: VehicleState) -> None:
        ref_now, mode = self.reference(state.t)
        ref_lead, _ = self.reference(reference_time(self.cfg.control, state.t))
        out = compute_command(self.cfg.control, self.cfg.vehicle, state, ref_lead)
        if not out.valid:
            mode = "failsafe"
        self.last_state = state
        self._publish(state.t, out, ref_now, mode)

    def on_invalid_state(self, reason: str) -> None:
        """A state that does not decode (NaN, malformed): level and descend on the last good one."""
        self.invalid_states += 1
        if self.last_state is None:
            return
        out = failsafe_command(self.cfg.control, self.cfg.vehicle, self.last_state)
        ref, _ = self.reference(self.last_state.t)
        self._publish(self.last_state.t, out, ref, "failsafe")

    def _publish(self, t: float, out, ref, mode: str) -> None:
        self.bus.publish(CONTROL_COMMAND, ControlCommand(
            t=t, u=list(out.u), thrust=list(out.thrust),
            ref=RefPoint(x=ref.x[0], y=ref.y[0], z=ref.z[0], yaw=ref.yaw[0]),
            mode=mode, saturated=out.saturated))
