"""The simulated vehicle and camera: eq. 1 at ``sim.dt_s`` (RK4, 1 kHz) under zero-order-hold
thrusts for one control period, and the camera frames (15 Hz) the step reaches.

Pure: time is the integer step count (times are exact multiples of dt); the
terrain, noise and link faults come from the config's seed, and each frame's noise from
(seed, frame index), so a simulation resumed from a state (:meth:`Simulation.resume`)
renders the frames that follow exactly as the uninterrupted one would. A frame falls due at
the first physics step at or after its slot (``frame_index / rate_hz``) and is
taken from the state of that step. A scheduled video latency (``faults.video_latencies``)
holds a frame taken in its window until the first control step at or after its arrival
(its latency plus a jitter seeded by (seed, frame index), never before the frame taken
before it); it keeps the time it was taken. :meth:`Simulation.frame` renders it, decides
whether the link drops or corrupts it, and returns the messages it makes. The emulated
sensors (flatnav/sensors.py, off unless ``cfg.sensors`` turns them on) sample the physics
steps at their rates (:meth:`Simulation.take_samples`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flatnav.camera import project
from flatnav.config import Config
from flatnav.dynamics import gusts_force, stepper
from flatnav.messages import Altimeter, RawImage, TargetTruth, stamp, stamp_time
from flatnav.mission import start_state
from flatnav.sim.link_faults import LinkFaults
from flatnav.sim.render import Renderer
from flatnav.sim.sensors import SensorModel
from flatnav.state import VehicleState

FRAME_SLOT_EPS_S = 1e-9   # a slot at t counts as reached by a step ending at t
_NOISE_TAG = 0x5E45       # the sensor noise's stream, apart from the terrain's and the link's
_JITTER_TAG = 0x1A7E      # the video latency's jitter, a stream of its own


@dataclass(frozen=True)
class FrameSlot:
    index: int
    state: VehicleState   # the state the frame is taken from


@dataclass(frozen=True)
class Frame:
    truth: TargetTruth              # published for every slot, delivered or not
    altimeter: Altimeter | None     # None when the link lost the frame
    image: RawImage | None


class Simulation:
    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.state = start_state(cfg)
        self.renderer = Renderer(cfg.camera, cfg.target, cfg.sim, cfg.vehicle)
        self.faults = LinkFaults(cfg.sim, cfg.camera.rate_hz)
        self.substeps = max(1, round(1.0 / (cfg.control.rate_hz * cfg.sim.dt_s)))
        self.frame_index = 0
        self.diverged_at: float | None = None
        self._target_w = np.array([cfg.target.xy[0], cfg.target.xy[1], 0.0])
        self.sensors = SensorModel(cfg)
        self.samples: list = []   # sensor samples the steps reached, until take_samples()
        self._in_flight: list[tuple[float, FrameSlot]] = []   # (arrival, slot): frames held

    def resume(self, state: VehicleState) -> None:
        """Go on from ``state``, a state this simulation published: the frames of slots up
        to its time are taken (they went out with it or before it)."""
        self.state = state
        self.frame_index = math.floor((state.t + FRAME_SLOT_EPS_S) * self.cfg.camera.rate_hz) + 1
        self._in_flight = []   # what was on the video link is lost with the restart

    @property
    def diverged(self) -> bool:
        return self.diverged_at is not None

    def _slot_time(self) -> float:
        """When the next frame falls due."""
        return self.frame_index / self.cfg.camera.rate_hz

    def _slot_reached(self, t: float) -> bool:
        return self._slot_time() <= t + FRAME_SLOT_EPS_S

    def frames_due(self) -> list[FrameSlot]:
        """The frames that arrive by the current state, in order: the slots it reaches (at the
        start: frame 0), and those a video latency held that are due."""
        while self._slot_reached(self.state.t):
            slot = FrameSlot(self.frame_index, self.state)
            self._in_flight.append((slot.state.t + self._latency(slot), slot))
            self.frame_index += 1
        n = 0   # first in, first out: a frame due behind a later one waits for it
        now = self.state.t + FRAME_SLOT_EPS_S
        while n < len(self._in_flight) and self._in_flight[n][0] <= now:
            n += 1
        arrived, self._in_flight = self._in_flight[:n], self._in_flight[n:]
        return [slot for _, slot in arrived]

    def _latency(self, slot: FrameSlot) -> float:
        """The scheduled video latency of a frame taken at ``slot``: 0 outside every window."""
        for f in self.cfg.faults.video_latencies:
            if f.start_s <= slot.state.t < f.start_s + f.duration_s:
                rng = np.random.default_rng([self.cfg.sim.seed, _JITTER_TAG, slot.index])
                return f.latency_s + f.jitter_s * float(rng.random())
        return 0.0

    def advance(self, thrust) -> list[FrameSlot]:
        """One control period with the thrusts held; the frame slots it reached, in order.

        On a non-finite state the step stops, :attr:`diverged_at` is set and the state
        stays the last finite one.
        """
        dt, gusts = self.cfg.sim.dt_s, (self.cfg.sim.gust, *self.cfg.faults.gusts)
        thrusts = tuple(float(v) for v in thrust)
        rk4 = stepper(self.cfg.vehicle, thrusts, dt)
        s, t0 = self.state.values(), self.state.t
        n0 = round(t0 / dt)   # integer step count keeps the times exact multiples of dt
        last = self.substeps - 1
        slot_t = self._slot_time()
        slots: list[FrameSlot] = []
        for k in range(self.substeps):
            force = gusts_force(gusts, t0 + (k + 0.5) * dt)
            s = rk4(s, force)
            t = (n0 + k + 1) * dt
            if not math.isfinite(sum(s)):   # NaN or inf anywhere (an overflow is divergence too)
                self.diverged_at = t
                return slots
            if self.sensors.enabled:
                self.samples += self.sensors.samples(t, s, thrusts, force)
            if slot_t <= t + FRAME_SLOT_EPS_S or k == last:   # held frames: at the period's end
                self.state = VehicleState.from_vector(t, s)
                slots += self.frames_due()
                slot_t = self._slot_time()
        return slots

    def take_samples(self) -> list:
        """The sensor samples (flatnav/sensors.py) reached since the last call, in time order."""
        out, self.samples = self.samples, []
        return out

    def frame(self, slot: FrameSlot) -> Frame:
        """Render the frame of ``slot`` through the link model."""
        s = slot.state
        p = project(self.cfg.camera, self._target_w, [s.x, s.y, s.z], s.roll, s.pitch, s.yaw)
        # the frame's time as the RawImage stamp carries it, so truth and vision agree
        t_frame = stamp_time(stamp(s.t))
        truth = TargetTruth(t=t_frame, u=p.u if p.visible else None,
                            v=p.v if p.visible else None, visible=p.visible)
        dropped, corrupted = self.faults.decide(slot.index)
        if dropped or any(f.start_s <= s.t < f.start_s + f.duration_s
                          for f in self.cfg.faults.frame_losses):
            return Frame(truth, None, None)
        rng = np.random.default_rng([self.cfg.sim.seed, _NOISE_TAG, slot.index])
        image = self.renderer.render(s, rng)
        if corrupted:
            image = self.faults.corrupt(image, rng)
        return Frame(truth, Altimeter(t=t_frame, z=s.z), RawImage.mono8(t_frame, image))
