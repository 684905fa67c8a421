"""Mission phases (docs/conventions.md, topics: ``mission/status``): pure logic for the planner service.

climb -> search -> plan -> track [-> descend] -> done, or abort. Time comes
from messages. The logic says *when* to plan and which phase it is; the
service calls the planner and publishes.
"""

from __future__ import annotations

from dataclasses import dataclass

from flatnav.config import Config, MissionConfig
from flatnav.state import VehicleState


# Phases in which the mission still uses vision targets (to decide when to plan);
# afterwards the offline plan is flown and targets only go to the log.
TARGET_PHASES = ("climb", "search")


def start_state(cfg: Config) -> VehicleState:
    """On the ground at the take-off point, at rest."""
    m = cfg.mission
    return VehicleState.at_rest(0.0, m.start_xy[0], m.start_xy[1], 0.0, m.start_yaw)


@dataclass(frozen=True)
class PlanWindow:
    track_start: float   # t_i, absolute
    track_end: float     # t_f
    end: float           # last reference sample (descent included)


class Mission:
    def __init__(self, cfg: MissionConfig):
        self.cfg = cfg
        self.phase = "climb"
        self.detail = "taking off"
        self._streak = 0
        self.window: PlanWindow | None = None

    def _set(self, phase: str, detail: str) -> bool:
        changed = phase != self.phase or detail != self.detail
        self.phase, self.detail = phase, detail
        return changed

    def on_time(self, t: float) -> bool:
        """Advance with time; True when the phase (or its detail) changed."""
        if self.phase in ("done", "abort"):
            return False
        if t >= self.cfg.timeout_s:
            return self._set("abort", f"mission timeout at t = {t:.1f} s in phase {self.phase}")
        if self.phase == "climb" and t >= self.cfg.search_after_s:
            return self._set("search", f"looking for the target at {self.cfg.altitude_m:g} m")
        w = self.window
        if w is None or self.phase == "plan" and t < w.track_start:
            return False
        if t >= w.end + self.cfg.hold_s:
            return self._set("done", f"held the end of the plan for {self.cfg.hold_s:g} s")
        if t >= w.track_end and w.end > w.track_end:
            return self._set("descend", f"descending until t = {w.end:.2f} s")
        if t >= w.track_start and self.phase != "descend":
            return self._set("track", f"tracking the plan until t = {w.track_end:.2f} s")
        return False

    def next_change_t(self) -> float | None:
        """Earliest time at which :meth:`on_time` may change the phase (None: never).

        Lockstep uses it: the sim waits for the planner only at such instants.
        """
        if self.phase in ("done", "abort"):
            return None
        t, w = self.cfg.timeout_s, self.window
        if self.phase == "climb":
            return min(t, self.cfg.search_after_s)
        if w is None:
            return t
        if self.phase == "plan":
            return min(t, w.track_start)
        if self.phase == "track" and w.end > w.track_end:
            return min(t, w.track_end)
        return min(t, w.end + self.cfg.hold_s)

    def on_target(self, detected: bool) -> bool:
        """Count consecutive detections while searching; True when it is time to plan."""
        if self.phase != "search":
            return False
        self._streak = self._streak + 1 if detected else 0
        return self._streak >= self.cfg.detect_frames

    def snapshot(self) -> tuple[str, str, int, PlanWindow | None]:
        """(phase, detail, streak, window): with :meth:`restore`, the whole mission state."""
        return self.phase, self.detail, self._streak, self.window

    def restore(self, phase: str, detail: str, streak: int, window: PlanWindow | None) -> None:
        self.phase, self.detail, self._streak, self.window = phase, detail, streak, window

    def planned(self, feasible: bool, window: PlanWindow | None, reasons: str) -> bool:
        if not feasible:
            return self._set("abort", f"plan infeasible, hovering: {reasons}")
        self.window = window
        return self._set("plan", f"plan accepted, tracking from t = {window.track_start:.2f} s")
