"""planner service: mission phases and the offline plan of step 1 (flatnav.planner).

Every target while the mission still uses targets (``TARGET_PHASES``), and
every state at or after the instant the mission may next change phase by time
(``Mission.next_change_t``, carried by the acks as ``next_t``), is
acknowledged on ``lockstep/ack``: the lockstep sim waits for exactly these
(services/sim/node.py). Status and ack times are the latest time the node has
seen, so they never go backwards on their topics.
"""

from __future__ import annotations

from flatnav.config import Config
from flatnav.lockstep import Member
from flatnav.messages import (LOCKSTEP_ACK, MISSION_STATUS, PLANNER_PLAN, SIM_STATE,
                              VISION_TARGET, MissionStatus, Topic, VisionTarget)
from flatnav.mission import TARGET_PHASES, Mission, PlanWindow
from flatnav.planner import PlanRequest, plan, plan_message
from flatnav.state import VehicleState
from services.bus import Bus


class PlannerNode:
    def __init__(self, cfg: Config, bus: Bus, service: str = "planner"):
        self.cfg, self.bus = cfg, bus
        self.mission = Mission(cfg.mission)
        self.lockstep = Member(service)
        self.state: VehicleState | None = None
        self.now = 0.0   # latest message time seen
        self._announced = False
        bus.subscribe(SIM_STATE, self.on_state)
        bus.subscribe(VISION_TARGET, self.on_target)

    def _status(self) -> None:
        self.bus.publish(MISSION_STATUS, MissionStatus(t=self.now, phase=self.mission.phase,
                                                       detail=self.mission.detail))

    def _ack(self, topic: Topic, t: float) -> None:
        self.bus.publish(LOCKSTEP_ACK, self.lockstep.ack(topic.key, t, self.now,
                                                         self.mission.next_change_t()))

    def on_state(self, msg: VehicleState) -> None:
        self.state = msg
        self.now = max(self.now, msg.t)
        awaited = self.lockstep.state_awaited(msg.t)
        if self.mission.on_time(msg.t) or not self._announced:
            self._announced = True
            self._status()
        if awaited:
            self._ack(SIM_STATE, msg.t)

    def on_target(self, msg: VisionTarget) -> None:
        if self.mission.phase not in TARGET_PHASES:
            return
        self.now = max(self.now, msg.t)
        if self.state is not None and self.mission.on_target(msg.detected):
            self._plan(msg)
        self._ack(VISION_TARGET, msg.t)

    def _plan(self, target: VisionTarget) -> None:
        if target.est_u is not None:
            u, v = target.est_u, target.est_v
        else:
            u, v = target.u, target.v
        s = self.state
        req = PlanRequest(target.t + self.cfg.mission.plan_latency_s, (u, v), s.x, s.y,
                          self.cfg.mission.altitude_m, s.yaw)
        result = plan(self.cfg, req)
        self.bus.publish(PLANNER_PLAN, plan_message(result))
        window = PlanWindow(*result.path_window, float(result.t[-1])) if result.feasible else None
        reasons = "; ".join(f"{c.name}: {c.detail}" for c in result.failed())
        self.mission.planned(result.feasible, window, reasons)
        self._status()
