"""Altitude reference z_d(t), planned separately from (x_d, y_d, psi_d) (paper §3.2.1, §4.2).

A chain of rest-to-rest segments, each a smoothstep of eq. 39's family:

- the climb from the ground uses the quintic (zero velocity and acceleration at
  both ends): its peak acceleration 5.77 h / T^2 keeps u1 = (nu_z + g) below 15
  for 15 m in 4.2 s, where eq. 39's degree-11 law would need 11.27 h / T^2
  (u1 ~ 20 for the same climb);
- a descent (section 4.2: 15 m to 1 m) uses eq. 39 itself, smooth up to the 5th
  derivative, because it may happen while the lateral reference is tracked and
  the exact flatness law uses z_d up to the 4th derivative.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flatnav.jet import Jet
from flatnav.smoothstep import EQ39_ORDER, smoothstep_derivatives, smoothstep_jet

CLIMB_SMOOTHNESS = 2   # quintic
DESCENT_SMOOTHNESS = EQ39_ORDER


@dataclass(frozen=True)
class Segment:
    t0: float
    t1: float
    z0: float
    z1: float
    n: int


@dataclass(frozen=True)
class AltitudeProfile:
    z_start: float
    segments: tuple[Segment, ...] = ()

    def jet(self, t, order: int = 4) -> Jet:
        t = np.asarray(t, float)
        z = Jet.constant(self.z_start, order, t.shape)
        for seg in self.segments:
            z = z + smoothstep_jet(t, seg.t0, seg.t1, order, seg.n) * (seg.z1 - seg.z0)
        return z

    def derivatives_at(self, t: float, order: int = 4) -> tuple[float, ...]:
        """z_d and its first ``order`` derivatives at one float t (same values as :meth:`jet`)."""
        z = [self.z_start] + [0.0] * order
        for seg in self.segments:
            for k, d in enumerate(smoothstep_derivatives(t, seg.t0, seg.t1, order, seg.n)):
                z[k] += d * (seg.z1 - seg.z0)
        return tuple(z)

    def end_time(self) -> float:
        return max((s.t1 for s in self.segments), default=0.0)

    def then(self, t0: float, duration: float, z1: float, n: int) -> "AltitudeProfile":
        z0 = self.segments[-1].z1 if self.segments else self.z_start
        return AltitudeProfile(self.z_start, self.segments + (Segment(t0, t0 + duration, z0, z1, n),))


def climb(z_ground: float, altitude: float, duration: float, t0: float = 0.0) -> AltitudeProfile:
    """Take-off from the ground to the search altitude."""
    return AltitudeProfile(z_ground).then(t0, duration, altitude, CLIMB_SMOOTHNESS)
