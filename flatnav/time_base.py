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


MAX_LATENCY_S = 0.5   # a published origin further before the arrivals' bound: not our clock


def choose_origin(inferred: float | None, published: float | None, published_boot: str,
                  local_boot: str) -> float | None:
    """The camera's t = 0 on the local clock, once the arrivals have given ``inferred`` (their
    bound; None: not yet). The camera's own ``published`` origin is exact, so it is taken when
    it comes from the same boot (the same CLOCK_MONOTONIC) and is consistent with the arrivals
    (at most the bound, within ``MAX_LATENCY_S``); else the bound, late by the least latency."""
    if inferred is None:
        return None
    if (published is not None and published_boot and published_boot == local_boot
            and inferred - MAX_LATENCY_S <= published <= inferred):
        return published
    return inferred
