"""The estimator as its own process: on ``clock: wall`` (the real Phantom, no simulator) it
ticks the node at ``control.rate_hz`` of wall time.

The flight's time is the camera's (services/estimator/node.py). The driver finds the
camera's t = 0 on this process's monotonic clock from the arrival of the first
``SYNC_TARGETS`` targets (flatnav/time_base.py: the least of arrival - t, so the first
frame's own latency, the largest of the flight, is not in every command's delay), and tick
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

from flatnav.messages import VISION_TARGET, VisionTarget
from flatnav.time_base import TimeBase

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
        if self.wall:
            bus.subscribe(VISION_TARGET, self._on_target)
            node.flight_time = self.flight_time

    def flight_time(self) -> float | None:
        """The flight's time now; None until the camera's t = 0 is known."""
        origin = self.time_base.origin
        return None if origin is None else self.clock() - origin

    def _on_target(self, msg: VisionTarget) -> None:
        self.time_base.observe(msg.t, self.clock())

    def poll(self, now: float) -> float | None:
        if not self.wall:
            return None
        if self.origin is None:
            if self.time_base.origin is None:
                return self.period
            self.origin = self.time_base.origin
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
