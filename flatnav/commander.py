"""Control's decisions: which reference, which mode, and the command (pure; the control
service only decodes, calls this and encodes).

- The planned reference (flatnav/reference.py): the climb before a plan, the plan inside
  its window, its last sample held after it.
- Mode: ``hover`` outside the plan's window, ``track`` inside it, ``rejoin`` while a
  transition back onto the plan is commanded (flatnav/rejoin.py, ``control.rejoin``), and
  ``failsafe`` when the state is not usable (an invalid estimate, a state that does not
  decode) or the law reports itself invalid: level and descend (flatnav.control).
- The command: eqs. 15-17, 30-34 and 41 (flatnav.control.compute_command) on the commanded
  reference, sampled at ``reference_time``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flatnav.config import Config
from flatnav.control import (NO_FORCE, ControlOutput, Force, compute_command, failsafe_command,
                             reference_time)
from flatnav.messages import Plan
from flatnav.reference import ReferenceTrajectory, climb_profile, climb_reference
from flatnav.rejoin import GrowthPredictor, Rejoin, flat_errors, plan_rejoin
from flatnav.state import ReferenceSample, VehicleState


@dataclass(frozen=True)
class Decision:
    out: ControlOutput
    ref: ReferenceSample     # the commanded reference at the state's time
    mode: str


class Commander:
    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.climb = climb_profile(cfg.mission)
        self.trajectory: ReferenceTrajectory | None = None
        self.predictor = GrowthPredictor(cfg.control) if cfg.control.rejoin else None
        self.rejoin: Rejoin | None = None
        self.rejoins = 0   # transitions started
        self._refine_until = -math.inf   # re-plan on small growth until then

    def on_plan(self, msg: Plan) -> None:
        if msg.feasible:
            self.trajectory = ReferenceTrajectory.from_plan_message(msg)

    def planned(self, t: float) -> tuple[ReferenceSample, str]:
        """The planned reference at ``t`` and its mode (hover or track)."""
        tr = self.trajectory
        if tr is not None and t >= tr.start:
            return tr.sample(t), ("track" if t <= tr.end else "hover")
        return climb_reference(self.cfg.mission, self.climb, t), "hover"

    def commanded(self, t: float) -> ReferenceSample:
        ref = self.planned(t)[0]
        return ref if self.rejoin is None else self.rejoin.apply(ref)

    def command(self, state: VehicleState, force: Force = NO_FORCE,
                force_rate: Force = NO_FORCE) -> Decision:
        """The command for a usable state (truth, or a valid estimate)."""
        mode = self.planned(state.t)[1]
        if self.predictor is not None and state.is_finite():
            self._update_rejoin(state, force, force_rate)
            if self.rejoin is not None:
                mode = "rejoin"
        cfg = self.cfg
        out = compute_command(cfg.control, cfg.vehicle, state,
                              self.commanded(reference_time(cfg.control, state.t)), force,
                              force_rate)
        return Decision(out, self.commanded(state.t), mode if out.valid else "failsafe")

    def failsafe(self, state: VehicleState) -> Decision:
        """Level and descend on ``state``'s attitude (the state itself is not trusted)."""
        return Decision(failsafe_command(self.cfg.control, self.cfg.vehicle, state),
                        self.commanded(state.t), "failsafe")

    def _update_rejoin(self, state: VehicleState, force: Force, force_rate: Force) -> None:
        """Start a transition when the error's free response would grow by more than
        ``control.rejoin_growth_m`` (a disturbance: a gap, a gust, a restart), and until that
        transition's end re-plan from the vehicle whenever it would grow by more than
        ``control.rejoin_refine_m``; never twice within ``control.rejoin_replan_s``. Never beyond: a transition started at every state stops
        correcting anything (each starts where the vehicle is), and on an estimate the noise
        alone grows the free response by several centimetres."""
        c = self.cfg.control
        if self.rejoin is not None and state.t >= self.rejoin.end:
            self.rejoin = None
        growth = self.predictor.growth(flat_errors(c, self.cfg.vehicle, state,
                                                   self.commanded(state.t), force, force_rate))
        disturbed = growth > c.rejoin_growth_m
        if self.rejoin is not None and state.t < self.rejoin.t0 + c.rejoin_replan_s:
            return
        if disturbed or (growth > c.rejoin_refine_m and state.t < self._refine_until):
            self.rejoin = plan_rejoin(c, self.cfg.limits, self.cfg.vehicle, state,
                                      lambda t: self.planned(t)[0], force, force_rate)
            self.rejoins += 1
            if disturbed:
                self._refine_until = self.rejoin.end
