"""The estimator as its own process: on ``clock: wall`` (the real Phantom, no simulator) it
ticks the node at ``CONTROL_RATE_HZ`` (``control.rate_hz``) of wall time.

The flight's time is the camera's (services/estimator/node.py): the clock starts when the
first target arrives, at that target's time, and tick k is due at ``k / rate_hz`` of that
time base. Until then the driver polls once a control period, so the start is seen within
one. A driver that fell more than a period behind (a stalled process) slips: it goes on
from the next tick due rather than publish a burst of estimates at once, as the real-time
sim does (services/sim/driver.py). On ``clock: sim`` the node ticks on ``sim/state`` and the
driver does nothing.
"""

from __future__ import annotations

import logging
import math

log = logging.getLogger("flatnav.estimator")


class EstimatorDriver:
    def __init__(self, ctx, bus, node):
        self.node, self.bus = node, bus
        self.wall = node.clock == "wall"
        self.period = 1.0 / ctx.cfg.control.rate_hz
        self.origin: float | None = None   # the wall time (monotonic) of the flight's t = 0
        self.k = 0                         # the next tick: t = k * period
        self.ticks = self.slips = 0

    def poll(self, now: float) -> float | None:
        if not self.wall:
            return None
        if self.origin is None:
            t0 = self.node.first_target_t
            if t0 is None:
                return self.period
            self.origin = now - t0
            self.k = math.ceil(t0 / self.period - 1e-9)
            log.info("wall clock started at t = %.3f s (the first target)", t0)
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
