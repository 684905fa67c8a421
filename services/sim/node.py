"""sim service: eq. 1 at 1 kHz driven by the commanded thrusts, camera at 15 Hz.

Lockstep: the vehicle advances one control period (ZOH thrusts) when the
command for its last published state arrives; frames are rendered at the
physics step where they fall due, dropped or corrupted by the link model.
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
from flatnav.messages import CONTROL_COMMAND, SIM_CAMERA, SIM_STATE, SIM_TARGET_TRUTH, stamp, stamp_time
from flatnav.render import Renderer
from flatnav.state import VehicleState
from services.bus import Bus

log = logging.getLogger("flatnav.sim")


def camera_message(t: float, frame: np.ndarray) -> dict:
    h, w = frame.shape
    return {"timestamp": stamp(t), "frame_id": "camera", "width": int(w), "height": int(h),
            "encoding": "mono8", "step": int(w), "data": base64.b64encode(frame.tobytes()).decode()}


def state_message(s: VehicleState) -> dict:
    return {name: getattr(s, name) for name in VehicleState.field_names()}


class SimNode:
    def __init__(self, cfg: Config, bus: Bus):
        self.cfg, self.bus = cfg, bus
        m = cfg.mission
        self.state = VehicleState(0.0, m.start_xy[0], m.start_xy[1], 0.0, 0.0, 0.0, 0.0,
                                  0.0, 0.0, m.start_yaw, 0.0, 0.0, 0.0)
        self.renderer = Renderer(cfg.camera, cfg.target, cfg.sim, cfg.vehicle)
        self.faults = LinkFaults(cfg.sim, cfg.camera.rate_hz)
        self.rng = np.random.default_rng([cfg.sim.seed, 0x5E45])
        self.substeps = max(1, round(1.0 / (cfg.control.rate_hz * cfg.sim.dt_s)))
        self.frame_index = 0
        self.stale_commands = 0
        self.diverged = False
        self._target_w = np.array([cfg.target.xy[0], cfg.target.xy[1], 0.0])
        bus.subscribe(CONTROL_COMMAND, self.on_command)

    def start(self) -> None:
        self._frames_due()
        self.bus.publish(SIM_STATE, state_message(self.state))

    def _frames_due(self) -> None:
        s = self.state
        while self.frame_index / self.cfg.camera.rate_hz <= s.t + 1e-9:
            p = project(self.cfg.camera, self._target_w, [s.x, s.y, s.z], s.roll, s.pitch, s.yaw)
            # the frame's time as the RawImage stamp carries it, so truth and vision agree
            t_frame = stamp_time(stamp(s.t))
            self.bus.publish(SIM_TARGET_TRUTH, {"t": t_frame, "u": p.u if p.visible else None,
                                                "v": p.v if p.visible else None,
                                                "visible": p.visible})
            dropped, corrupted = self.faults.decide(self.frame_index)
            if not dropped:
                frame = self.renderer.render(s, self.rng)
                if corrupted:
                    frame = self.faults.corrupt(frame, self.rng)
                self.bus.publish(SIM_CAMERA, camera_message(t_frame, frame))
            self.frame_index += 1

    def on_command(self, cmd: dict) -> None:
        if cmd["t"] != self.state.t or self.diverged:
            self.stale_commands += 1
            return
        thrusts = tuple(float(v) for v in cmd["thrust"])
        dt, gust = self.cfg.sim.dt_s, self.cfg.sim.gust
        s, t0 = self.state.values(), self.state.t
        n0 = round(t0 / dt)  # integer step count keeps the times exact multiples of dt
        for k in range(self.substeps):
            s = step(self.cfg.vehicle, s, thrusts, dt, gust_force(gust, t0 + (k + 0.5) * dt))
            t = (n0 + k + 1) * dt
            if not all(math.isfinite(v) for v in s):
                self.diverged = True
                log.error("vehicle state diverged at t = %.3f s", t)
                return
            if self.frame_index / self.cfg.camera.rate_hz <= t + 1e-9 or k == self.substeps - 1:
                self.state = VehicleState.from_vector(t, s)
                self._frames_due()
        self.bus.publish(SIM_STATE, state_message(self.state))
