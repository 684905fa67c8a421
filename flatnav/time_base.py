"""The camera's time base on another clock, from the arrival of what is stamped with it.

A frame stamped t (seconds since the camera's first frame) reaches a service at local time
a = origin + t + latency, with latency >= 0: so a - t bounds the camera's t = 0 on the
local clock from above, by that latency. The least of the first ``samples`` bounds is taken
(the minimum filter of network clock synchronisation): the first frame is the slowest of a
flight (vision and the bus warming up: 13-32 ms measured on `flatnav phantom`, against a
steady few ms), and taking it as the origin put that one frame's latency, different in every
run, into every command's delay.
"""

from __future__ import annotations

import math


class TimeBase:
    def __init__(self, samples: int):
        if samples < 1:
            raise ValueError(f"a time base needs at least one sample, got {samples}")
        self.samples = samples
        self.seen = 0
        self._bound = math.inf

    def observe(self, t: float, arrival: float) -> None:
        """A message stamped ``t`` on the camera's clock arrived at local ``arrival``; only
        the first ``samples`` count, so the origin never moves once it is known."""
        if self.seen < self.samples and math.isfinite(t) and math.isfinite(arrival):
            self._bound = min(self._bound, arrival - t)
            self.seen += 1

    @property
    def origin(self) -> float | None:
        """The local time of the camera's t = 0, once ``samples`` have arrived."""
        return self._bound if self.seen >= self.samples else None
