"""planner service: mission phases and the offline plan of step 1 (flatnav.planner).

Every target while the mission still uses targets (``TARGET_PHASES``), and
every state at or after the instant the mission may next change phase by time
(``Mission.next_change_t``, carried by the acks as ``next_t``), is
acknowledged on ``lockstep/ack``: the lockstep sim waits for exactly these
(services/sim/node.py). Status and ack times are the latest time the node has
seen, so they never go backwards on their topics.

After every message that changed it, the node publishes its checkpoint on
``planner/state`` (mission phase, detection streak, plan window, lockstep progress). A
restarted planner is built from the latest checkpoint on the bus (the manifest's
``checkpoint``, services/runtime.py) and catches up with the latest state and target it has not acknowledged:
the mission goes on as if nothing had happened, instead of starting over. An input it
has already acknowledged (sent again after a lost ack: a router restart) is acknowledged
again, with the mission status again, not handled twice.

The vehicle state the mission logic reads (its time, and the position and yaw a plan
starts from) comes from ``state`` (a manifest arg): the simulator's ``sim/state`` by default,
the estimator's ``state/estimate`` on the real Phantom (the ``hardware`` profile: no
simulator), whose time is then the mission's clock; an estimate not ``valid`` still moves
the mission's time on (control flies it as failsafe).
"""

from __future__ import annotations

import msgspec

from flatnav.config import Config
from flatnav.lockstep import Member
from flatnav.messages import (LOCKSTEP_ACK, MISSION_STATUS, PLANNER_PLAN, PLANNER_STATE,
                              SIM_STATE, STATE_ESTIMATE, VISION_TARGET, MissionStatus,
                              PlannerState, StateEstimate, Topic, VisionTarget)
from flatnav.mission import TARGET_PHASES, Mission, PlanWindow
from flatnav.planner import PlanRequest, plan, plan_message
from flatnav.state import VehicleState
from services.bus import Bus

STATE_TOPICS = {t.key: t for t in (SIM_STATE, STATE_ESTIMATE)}


class PlannerNode:
    def __init__(self, cfg: Config, bus: Bus, service: str = "planner",
                 restore: PlannerState | None = None, state: str = SIM_STATE.key):
        if state not in STATE_TOPICS:
            raise ValueError(f"planner state {state!r} is not one of {sorted(STATE_TOPICS)}")
        self.cfg, self.bus = cfg, bus
        self.state_topic = STATE_TOPICS[state]
        self.mission = Mission(cfg.mission)
        self.lockstep = Member(service)
        self.state: VehicleState | None = None
        self.now = 0.0   # latest message time seen
        self._announced = False
        self._checkpoint: PlannerState | None = None
        self._last_status: MissionStatus | None = None   # the latest this process published
        if restore is not None:
            self._restore(restore)
        bus.subscribe(self.state_topic, self.on_state)
        bus.subscribe(VISION_TARGET, self.on_target)

    def checkpoint(self) -> PlannerState:
        phase, detail, streak, w = self.mission.snapshot()
        return PlannerState(t=self.now, phase=phase, detail=detail, streak=streak,
                            window=None if w is None else [w.track_start, w.track_end, w.end],
                            next_state_t=self.lockstep.next_state_t,
                            acked=dict(self.lockstep.acked), announced=self._announced)

    def _restore(self, st: PlannerState) -> None:
        """Go on from a checkpoint this node published before it was restarted."""
        self.mission.restore(st.phase, st.detail, st.streak,
                             None if st.window is None else PlanWindow(*st.window))
        self.lockstep.next_state_t = st.next_state_t
        self.lockstep.acked = dict(st.acked)
        self.now, self._announced = st.t, st.announced
        self._checkpoint = st

    def catch_up(self, latest: dict) -> None:
        """After a restore: the latest state and target on the bus (by key), which the dead
        node may not have handled; in lockstep the sim is waiting for exactly these."""
        state, target = latest.get(self.state_topic.key), latest.get(VISION_TARGET.key)
        if state is not None and (self.state is None or state.t > self.state.t):
            self.on_state(state)
        if target is not None and not self.lockstep.acknowledged(VISION_TARGET.key, target.t):
            self.on_target(target)

    def _save(self) -> None:
        """Publish the checkpoint when more than ``t`` changed (a stale ``t`` is harmless: the
        next status or ack takes the time of the message that causes it)."""
        st = self.checkpoint()
        if self._checkpoint is None or msgspec.structs.replace(self._checkpoint, t=st.t) != st:
            self._checkpoint = st
            self.bus.publish(PLANNER_STATE, st)

    def _status(self) -> None:
        self._last_status = MissionStatus(t=self.now, phase=self.mission.phase,
                                          detail=self.mission.detail)
        self.bus.publish(MISSION_STATUS, self._last_status)

    def _ack(self, topic: Topic, t: float) -> None:
        ack = self.lockstep.ack(topic.key, t, self.now, self.mission.next_change_t())
        # the checkpoint holds what is acknowledged before the sim can step on the ack: a
        # planner killed between the two came back from an older checkpoint, without the
        # last target, and flew another plan
        self._save()
        self.bus.publish(LOCKSTEP_ACK, ack)

    def _again(self, topic: Topic, t: float) -> None:
        """An input handled already, sent again: its ack was lost (a router restart), and so
        may the status published with it have been. Both again: a "done" lost with the router
        left the sim stepping, the planner awaited no more, past the mission's end. The status
        as it was, so that the recorder keeps one (a restarted planner has none: a new one)."""
        if self._last_status is None:
            self._status()
        else:
            self.bus.publish(MISSION_STATUS, self._last_status)
        self._ack(topic, t)

    def on_state(self, msg: VehicleState | StateEstimate) -> None:
        if msg.t == self.lockstep.acked.get(SIM_STATE.key):
            self._again(SIM_STATE, msg.t)
            return
        self.state = msg.state() if isinstance(msg, StateEstimate) else msg
        self.now = max(self.now, msg.t)
        # the lockstep sim's barrier waits for its states; an estimate has none (no sim)
        awaited = self.state_topic is SIM_STATE and self.lockstep.state_awaited(msg.t)
        if self.mission.on_time(msg.t) or not self._announced:
            self._announced = True
            self._status()
        if awaited:
            self._ack(SIM_STATE, msg.t)
        else:
            self._save()

    def on_target(self, msg: VisionTarget) -> None:
        if self.mission.phase not in TARGET_PHASES:
            return
        if self.lockstep.acknowledged(VISION_TARGET.key, msg.t):
            self._again(VISION_TARGET, msg.t)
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
