"""planner service: mission phases and the offline plan of step 1 (flatnav.planner)."""

from __future__ import annotations

from flatnav.config import Config
from flatnav.messages import MISSION_STATUS, PLANNER_PLAN, SIM_STATE, VISION_TARGET
from flatnav.mission import Mission, PlanWindow
from flatnav.planner import PlanRequest, plan, plan_message
from services.bus import Bus


class PlannerNode:
    def __init__(self, cfg: Config, bus: Bus):
        self.cfg, self.bus = cfg, bus
        self.mission = Mission(cfg.mission)
        self.state: dict | None = None
        self.plan = None
        self._announced = False
        bus.subscribe(SIM_STATE, self.on_state)
        bus.subscribe(VISION_TARGET, self.on_target)

    def _status(self, t: float) -> None:
        self.bus.publish(MISSION_STATUS, {"t": t, "phase": self.mission.phase,
                                          "detail": self.mission.detail})

    def on_state(self, msg: dict) -> None:
        self.state = msg
        if self.mission.on_time(msg["t"]) or not self._announced:
            self._announced = True
            self._status(msg["t"])

    def on_target(self, msg: dict) -> None:
        if self.state is None or not self.mission.on_target(msg["detected"]):
            return
        u, v = (msg["est_u"], msg["est_v"]) if msg["est_u"] is not None else (msg["u"], msg["v"])
        s = self.state
        req = PlanRequest(msg["t"] + self.cfg.mission.plan_latency_s, (u, v), s["x"], s["y"],
                          self.cfg.mission.altitude_m, s["yaw"])
        result = plan(self.cfg, req)
        self.plan = result
        self.bus.publish(PLANNER_PLAN, plan_message(result))
        window = PlanWindow(*result.path_window, float(result.t[-1])) if result.feasible else None
        reasons = "; ".join(f"{c.name}: {c.detail}" for c in result.failed())
        self.mission.planned(result.feasible, window, reasons)
        self._status(msg["t"])
