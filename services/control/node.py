"""control service: state in, thrust command out. The decisions (reference, mode, the
rejoin after a gap, the command of eqs. 15-17, 30-34, 41) are flatnav/commander.py's; this
node decodes, calls and encodes.

The state it flies on (``state``, default ``control.state`` of the config): ``truth``, the
simulator's ``sim/state``, or ``estimate``, the estimator's ``state/estimate``
(services/estimator); while the estimate is not ``valid`` the command is the failsafe one
(level and descend, on the estimate's attitude). With ``control.wind_compensation`` the
command compensates the estimator's external force (flatnav.control._law); flying on the
truth, it then waits for the estimate of the same time, so the lockstep flight stays
deterministic. Flying on the estimate, the lateral gains are ``control.estimate_pole_rad_s``'s
(flatnav.control.for_state); on the truth, ``k2`` and ``k3``. Every change of mode is
logged, with why for a failsafe.
"""

from __future__ import annotations

import logging

import msgspec

from flatnav.commander import Commander, Decision
from flatnav.config import Config
from flatnav.control import NO_FORCE, for_state
from flatnav.messages import (CONTROL_COMMAND, PLANNER_PLAN, SIM_STATE, STATE_ESTIMATE,
                              ControlCommand, Plan, RefPoint, StateEstimate)
from flatnav.state import VehicleState
from services.bus import Bus

log = logging.getLogger("flatnav.control")
STATES = ("truth", "estimate")


class ControlNode:
    def __init__(self, cfg: Config, bus: Bus, state: str = ""):
        state = state or cfg.control.state
        if state not in STATES:
            raise ValueError(f"control state {state!r} is not one of {STATES}")
        self.cfg, self.bus, self.source = cfg, bus, state
        self.compensate = cfg.control.wind_compensation
        # the gains of the state flown on (flatnav.control.for_state)
        self.commander = Commander(msgspec.structs.replace(
            cfg, control=for_state(cfg.control, state)))
        self.last_state: VehicleState | None = None
        self.invalid_states = 0
        self.mode: str | None = None
        self._truth: VehicleState | None = None       # truth + compensation: waiting state
        self._estimate: StateEstimate | None = None   # ... and the latest estimate
        if state == "truth":
            bus.subscribe(SIM_STATE, self.on_truth, on_invalid=self.on_invalid_state)
        if state == "estimate" or self.compensate:
            bus.subscribe(STATE_ESTIMATE, self.on_estimate, on_invalid=self.on_invalid_state)
        bus.subscribe(PLANNER_PLAN, self.on_plan)

    def on_plan(self, msg: Plan) -> None:
        self.commander.on_plan(msg)

    def on_truth(self, state: VehicleState) -> None:
        if not self.compensate:
            self.on_state(state)
            return
        self._truth = state
        self._join()

    def on_estimate(self, msg: StateEstimate) -> None:
        if self.source == "truth":
            self._estimate = msg
            self._join()
        elif not msg.valid:
            self.invalid_states += 1
            self.last_state = msg.state()
            self._publish(msg.t, self.commander.failsafe(msg.state()),
                          f"estimate not valid: {msg.reason}")
        else:
            self.on_state(msg.state(), *(self._force(msg) if self.compensate else ()))

    def _join(self) -> None:
        s, e = self._truth, self._estimate
        if s is not None and e is not None and e.t == s.t:
            self._truth = None
            self.on_state(s, *(self._force(e) if e.valid else ()))

    @staticmethod
    def _force(e: StateEstimate) -> tuple:
        return tuple(e.force), tuple(e.force_rate)

    def on_state(self, state: VehicleState, force=NO_FORCE, force_rate=NO_FORCE) -> None:
        self.last_state = state
        self._publish(state.t, self.commander.command(state, force, force_rate))

    def on_invalid_state(self, reason: str) -> None:
        """A state that does not decode (NaN, malformed): level and descend on the last good one."""
        self.invalid_states += 1
        if self.last_state is not None:
            self._publish(self.last_state.t, self.commander.failsafe(self.last_state),
                          f"state refused: {reason}")

    def _publish(self, t: float, d: Decision, why: str = "") -> None:
        out, ref = d.out, d.ref
        if d.mode != self.mode:
            why = why or out.reason
            log.info("t = %.3f s: %s -> %s%s", t, self.mode, d.mode, f" ({why})" if why else "")
            self.mode = d.mode
        self.bus.publish(CONTROL_COMMAND, ControlCommand(
            t=t, u=list(out.u), thrust=list(out.thrust),
            ref=RefPoint(x=ref.x[0], y=ref.y[0], z=ref.z[0], yaw=ref.yaw[0]),
            mode=d.mode, saturated=out.saturated))
