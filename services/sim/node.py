"""sim service: eq. 1 at 1 kHz driven by the commanded thrusts, camera at 15 Hz.

Frames are rendered at the physics step where they fall due, dropped or
corrupted by the link model. Two ways to advance one control period (ZOH
thrusts):

- ``lockstep``: when the command for the last published state has arrived
  and, if that state is at or after the instant the mission may next change
  phase (``next_t`` of the planner's last ``lockstep/ack``), the planner has
  acknowledged it: the sim then knows of a ``done`` or an ``abort`` before it
  would step past it. While the
  mission still uses targets (``TARGET_PHASES``), a state that follows a frame
  is published only once the planner has acknowledged the target of that
  frame: the planner then always sees a frame's target after the states
  before the frame and before the states after it, whatever the transport's
  timing. The sim never runs ahead of the mission logic, so the flight is the
  same on every transport and at every speed; once the plan is made, vision
  runs alongside (its output only goes to the log).
- ``realtime``: the service calls :meth:`SimNode.tick` every control period of
  wall time, with the latest command received.

The sim stops advancing when the mission is done, or ``ABORT_HOVER_S`` after
an abort (so the log shows the hover).
"""

from __future__ import annotations

import base64
import logging
import math

import numpy as np

from flatnav.camera import project
from flatnav.config import Config
from flatnav.dynamics import gust_force, step
from flatnav.link_faults import LinkFaults
from flatnav.mission import TARGET_PHASES
from flatnav.messages import (CONTROL_COMMAND, LOCKSTEP_ACK, MISSION_STATUS, SIM_ALTIMETER,
                              SIM_CAMERA, SIM_STATE, SIM_TARGET_TRUTH, VISION_TARGET, stamp,
                              stamp_time)
from flatnav.render import Renderer
from flatnav.state import VehicleState
from services.bus import Bus

log = logging.getLogger("flatnav.sim")

MODES = ("lockstep", "realtime")
ABORT_HOVER_S = 1.0   # keep flying this long after an abort


def camera_message(t: float, frame: np.ndarray) -> dict:
    h, w = frame.shape
    return {"timestamp": stamp(t), "frame_id": "camera", "width": int(w), "height": int(h),
            "encoding": "mono8", "step": int(w), "data": base64.b64encode(frame.tobytes()).decode()}


def state_message(s: VehicleState) -> dict:
    return {name: getattr(s, name) for name in VehicleState.field_names()}


class SimNode:
    def __init__(self, cfg: Config, bus: Bus, mode: str = "lockstep"):
        if mode not in MODES:
            raise ValueError(f"sim mode {mode!r} is not one of {MODES}")
        self.cfg, self.bus, self.mode = cfg, bus, mode
        m = cfg.mission
        self.state = VehicleState(0.0, m.start_xy[0], m.start_xy[1], 0.0, 0.0, 0.0, 0.0,
                                  0.0, 0.0, m.start_yaw, 0.0, 0.0, 0.0)
        self.renderer = Renderer(cfg.camera, cfg.target, cfg.sim, cfg.vehicle)
        self.faults = LinkFaults(cfg.sim, cfg.camera.rate_hz)
        self.rng = np.random.default_rng([cfg.sim.seed, 0x5E45])
        self.substeps = max(1, round(1.0 / (cfg.control.rate_hz * cfg.sim.dt_s)))
        self.frame_index = 0
        self.stale_commands = 0
        self.late_commands = 0
        self.diverged = False
        self.finished = False
        self._abort_t: float | None = None
        self._phase = "climb"
        self._command: dict | None = None   # lockstep: for the current state; realtime: latest
        self._awaiting: set[tuple[str, float]] = set()   # lockstep acks the next step needs
        self._state_published = False
        self._due: list[tuple[int, VehicleState]] = []   # frame slots reached, not yet rendered
        self._next_ack_t: float | None = 0.0     # the planner's: wait for it from this state time
        self._target_w = np.array([cfg.target.xy[0], cfg.target.xy[1], 0.0])
        bus.subscribe(CONTROL_COMMAND, self.on_command)
        bus.subscribe(MISSION_STATUS, self.on_status)
        if mode == "lockstep":
            bus.subscribe(LOCKSTEP_ACK, self.on_ack)

    @property
    def can_step(self) -> bool:
        return not (self.finished or self.diverged)

    def start(self) -> None:
        self._frames_due()
        self._publish_step()

    def _publish_state(self) -> None:
        """Publish the current state, unless a frame's target is still being waited for."""
        self._state_published = False
        if self.mode == "lockstep":
            if any(key == VISION_TARGET.key for key, _ in self._awaiting):
                return   # on_ack publishes it
            if self._next_ack_t is not None and self.state.t >= self._next_ack_t:
                self._awaiting.add((SIM_STATE.key, self.state.t))
        self._state_published = True
        self.bus.publish(SIM_STATE, state_message(self.state))

    def republish_state(self) -> None:
        """Lockstep: send the state waiting for its command again (control was restarted)."""
        if self.mode == "lockstep" and self._state_published and self.can_step:
            self.bus.publish(SIM_STATE, state_message(self.state))

    def on_status(self, msg: dict) -> None:
        self._phase = msg["phase"]
        if self.mode == "lockstep" and self._phase not in TARGET_PHASES:
            self._release_frames()   # frames are no longer waited for
        if msg["phase"] == "done":
            self.finished = True
        elif msg["phase"] == "abort" and self._abort_t is None:
            self._abort_t = msg["t"]
        if self.mode == "lockstep":
            self._try_lockstep()

    def _release_frames(self) -> None:
        self._awaiting = {a for a in self._awaiting if a[0] != VISION_TARGET.key}
        if not self._state_published:
            self._publish_state()

    def on_ack(self, msg: dict) -> None:
        self._awaiting.discard((msg["input"], msg["input_t"]))
        self._next_ack_t = msg["next_t"]
        if not self._state_published:
            self._publish_state()
        self._try_lockstep()

    def on_command(self, cmd: dict) -> None:
        if self.mode == "realtime":
            if cmd["t"] <= self.state.t:
                self._command = cmd
            return
        if cmd["t"] != self.state.t or not self.can_step:
            self.stale_commands += 1
            return
        self._command = cmd
        self._try_lockstep()

    def _try_lockstep(self) -> None:
        if (self._command is not None and self._state_published and not self._awaiting
                and self.can_step):
            cmd, self._command = self._command, None
            self._advance(cmd["thrust"])

    def tick(self) -> None:
        """Realtime: one control period with the latest command (no thrust before the first)."""
        if not self.can_step:
            return
        if self._command is not None and self._command["t"] != self.state.t:
            self.late_commands += 1   # the command for this state has not arrived in time
        self._advance(self._command["thrust"] if self._command else (0.0, 0.0, 0.0, 0.0))

    def _frames_due(self) -> None:
        """Note the frame slots the current state reaches (rendered by _emit_frames)."""
        while self.frame_index / self.cfg.camera.rate_hz <= self.state.t + 1e-9:
            self._due.append((self.frame_index, self.state))
            self.frame_index += 1

    def _emit_frames(self) -> None:
        gate = self.mode == "lockstep" and self._phase in TARGET_PHASES
        for index, s in self._due:
            p = project(self.cfg.camera, self._target_w, [s.x, s.y, s.z], s.roll, s.pitch, s.yaw)
            # the frame's time as the RawImage stamp carries it, so truth and vision agree
            t_frame = stamp_time(stamp(s.t))
            self.bus.publish(SIM_TARGET_TRUTH, {"t": t_frame, "u": p.u if p.visible else None,
                                                "v": p.v if p.visible else None,
                                                "visible": p.visible})
            dropped, corrupted = self.faults.decide(index)
            if not dropped:
                frame = self.renderer.render(s, self.rng)
                if corrupted:
                    frame = self.faults.corrupt(frame, self.rng)
                if gate:
                    self._awaiting.add((VISION_TARGET.key, t_frame))
                self.bus.publish(SIM_ALTIMETER, {"t": t_frame, "z": s.z})
                self.bus.publish(SIM_CAMERA, camera_message(t_frame, frame))
        self._due.clear()

    def _publish_step(self) -> None:
        """The frames of the step and its final state. While frames gate the step, frames
        first (the state waits for their targets); otherwise the state first, so the
        command is computed while the frames render."""
        if self.mode == "lockstep" and self._phase in TARGET_PHASES:
            self._emit_frames()
            self._publish_state()
        else:
            self._publish_state()
            self._emit_frames()

    def _advance(self, thrust) -> None:
        thrusts = tuple(float(v) for v in thrust)
        dt, gust = self.cfg.sim.dt_s, self.cfg.sim.gust
        s, t0 = self.state.values(), self.state.t
        n0 = round(t0 / dt)  # integer step count keeps the times exact multiples of dt
        for k in range(self.substeps):
            s = step(self.cfg.vehicle, s, thrusts, dt, gust_force(gust, t0 + (k + 0.5) * dt))
            t = (n0 + k + 1) * dt
            if not math.isfinite(sum(s)):   # NaN or inf anywhere (an overflow is divergence too)
                self.diverged = True
                log.error("vehicle state diverged at t = %.3f s", t)
                return
            if self.frame_index / self.cfg.camera.rate_hz <= t + 1e-9 or k == self.substeps - 1:
                self.state = VehicleState.from_vector(t, s)
                self._frames_due()
        if self._abort_t is not None and self.state.t >= self._abort_t + ABORT_HOVER_S:
            self.finished = True
        self._publish_step()
