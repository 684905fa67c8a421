"""The estimator as its own process: on ``clock: wall`` (the real Phantom, no simulator) it
ticks the node at ``control.rate_hz`` of wall time.

The flight's time is the camera's (services/estimator/node.py). The driver finds the
camera's t = 0 on this process's monotonic clock once the first ``SYNC_TARGETS`` targets
have arrived: the camera's own (``camera/time_base``) when it is on this boot's clock, else
the least of arrival - t (flatnav/time_base.py: late by the least latency, 1.8-4.9 ms on
`flatnav phantom`, but not by the first frame's, the largest of the flight), and tick
k is then due at ``k / rate_hz`` of that time base, from the first one not yet past. Until
then the driver polls once a control period. A driver that fell more than a period behind
(a stalled process) slips: it goes on from the next tick due rather than publish a burst of
estimates at once, as the real-time sim does (services/sim/driver.py). On ``clock: sim``
the node ticks on ``sim/state`` and the driver does nothing. On the wall clock it also
tells the node the flight's time when a command arrives
(``estimator.command_arrival_delay_s``).
"""

from __future__ import annotations

import logging
import math
import time

from flatnav.messages import CAMERA_TIME_BASE, VISION_TARGET, CameraTimeBase, VisionTarget
from flatnav.time_base import TimeBase, choose_origin
from services.host_clock import boot_id

log = logging.getLogger("flatnav.estimator")
SYNC_TARGETS = 5   # at the camera's 15 Hz: the clock starts a third of a second in


class EstimatorDriver:
    def __init__(self, ctx, bus, node, clock=time.monotonic):
        self.node, self.bus, self.clock = node, bus, clock
        self.wall = node.clock == "wall"
        self.period = 1.0 / ctx.cfg.control.rate_hz
        self.time_base = TimeBase(SYNC_TARGETS)
        self.origin: float | None = None   # the wall time (monotonic) of the flight's t = 0
        self.k = 0                         # the next tick: t = k * period
        self.ticks = self.slips = 0
        self.camera_t0: CameraTimeBase | None = None   # the camera's own t = 0, published
        self._origin: float | None = None               # chosen once, when the bound is in
        if self.wall:
            self.boot = boot_id()
            bus.subscribe(VISION_TARGET, self._on_target)
            bus.subscribe(CAMERA_TIME_BASE, self._on_camera_t0)
            fetch = getattr(bus, "fetch_latest", None)   # a restart: delivered before us
            if fetch is not None and self.camera_t0 is None:
                self._on_camera_t0(fetch(CAMERA_TIME_BASE))
            node.flight_time = self.flight_time

    def flight_time(self) -> float | None:
        """The flight's time now; None until the camera's t = 0 is known."""
        origin = self.camera_origin()
        return None if origin is None else self.clock() - origin

    def camera_origin(self) -> float | None:
        """The camera's t = 0 here: its own when on this boot's clock, else the arrivals'."""
        if self._origin is None:
            t0 = self.camera_t0
            self._origin = choose_origin(self.time_base.origin,
                                         None if t0 is None else t0.monotonic_s,
                                         "" if t0 is None else t0.boot_id, self.boot)
            if self._origin is not None:
                log.info("camera t = 0 %s: arrivals' bound %.6f s, camera's %s",
                         "from the camera" if self._origin != self.time_base.origin
                         else "from the arrivals", self.time_base.origin,
                         "none" if t0 is None else f"{t0.monotonic_s:.6f} s ({t0.boot_id})")
        return self._origin

    def _on_target(self, msg: VisionTarget) -> None:
        self.time_base.observe(msg.t, self.clock())

    def _on_camera_t0(self, msg: CameraTimeBase | None) -> None:
        if msg is not None and self._origin is None:
            self.camera_t0 = msg

    def poll(self, now: float) -> float | None:
        if not self.wall:
            return None
        if self.origin is None:
            if self.camera_origin() is None:
                return self.period
            self.origin = self.camera_origin()
            self.k = math.ceil((now - self.origin) / self.period - 1e-9)
            log.info("wall clock started at t = %.3f s (%d targets in): t = 0 at "
                     "CLOCK_MONOTONIC %.6f s", self.k * self.period, SYNC_TARGETS, self.origin)
        due = self.origin + self.k * self.period
        if now < due:
            return due - now
        self.node.tick(self.k * self.period)
        self.ticks += 1
        self.k += 1
        if now - (self.origin + self.k * self.period) > self.period:
            self.slips += 1
            self.k = math.floor((now - self.origin) / self.period) + 1
        return max(0.0, self.origin + self.k * self.period - now)

    def finish(self) -> None:
        while self.bus.spin():
            pass
        if self.wall:
            log.info("stopped: %d wall-clock ticks, %d slips", self.ticks, self.slips)
            lags = sorted(self.node.command_lags)
            if lags:
                log.info("commands arrived %.1f ms after their time (median of the last %d; "
                         "max %.1f ms, %d commands)", 1e3 * lags[len(lags) // 2], len(lags),
                         1e3 * self.node.command_lag_max, self.node.commands_timed)
