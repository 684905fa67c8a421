"""The reference the controller tracks, at any instant.

- Before a plan: the climb of the mission (flatnav.altitude) at the take-off point.
- With a plan: the ``planner/plan`` samples, interpolated with cubic Hermite
  polynomials (each derivative order uses the next one as its slope; the
  highest order is linear). The plan starts and ends at rest (eq. 39), so it is
  held exactly before its first and after its last sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flatnav.altitude import AltitudeProfile, climb
from flatnav.config import MissionConfig
from flatnav.messages import Plan
from flatnav.state import ReferenceSample


def climb_profile(mission: MissionConfig) -> AltitudeProfile:
    return climb(0.0, mission.altitude_m, mission.climb_s)


def climb_reference(mission: MissionConfig, profile: AltitudeProfile, t: float) -> ReferenceSample:
    x0, y0 = mission.start_xy
    return ReferenceSample(t, (x0, 0.0, 0.0, 0.0, 0.0), (y0, 0.0, 0.0, 0.0, 0.0),
                           profile.derivatives_at(t, 4), (mission.start_yaw, 0.0, 0.0))


def _hermite(d: np.ndarray, i: int, s: float, h: float) -> tuple[float, ...]:
    """Interpolate every derivative order of ``d`` (orders x samples) at s in [0, 1]."""
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
    out = []
    last = d.shape[0] - 1
    for k in range(last + 1):
        p0, p1 = d[k, i], d[k, i + 1]
        if k == last:
            out.append(float(p0 + s * (p1 - p0)))
        else:
            out.append(float(h00 * p0 + h10 * h * d[k + 1, i] + h01 * p1 + h11 * h * d[k + 1, i + 1]))
    return tuple(out)


@dataclass(frozen=True)
class ReferenceTrajectory:
    t: np.ndarray
    x: np.ndarray     # (5, N)
    y: np.ndarray
    z: np.ndarray
    yaw: np.ndarray   # (3, N)

    @classmethod
    def from_plan_message(cls, msg: Plan) -> "ReferenceTrajectory":
        ref = msg.reference
        der = ref.derivatives
        if der is None:
            raise ValueError("the plan's reference has no derivatives: it cannot be tracked")

        def stack(name):
            return np.array([getattr(ref, name)] + getattr(der, name), dtype=float)

        return cls(np.array(ref.t, float), stack("x"), stack("y"), stack("z"), stack("yaw"))

    @property
    def start(self) -> float:
        return float(self.t[0])

    @property
    def end(self) -> float:
        return float(self.t[-1])

    def sample(self, t: float) -> ReferenceSample:
        tt = self.t
        if t <= tt[0] or t >= tt[-1]:
            i = 0 if t <= tt[0] else len(tt) - 1
            # .tolist(): Python floats, not numpy.float64 (they reach the messages)
            return ReferenceSample(t, tuple(self.x[:, i].tolist()), tuple(self.y[:, i].tolist()),
                                   tuple(self.z[:, i].tolist()), tuple(self.yaw[:, i].tolist()))
        i = int(np.searchsorted(tt, t, side="right")) - 1
        h = float(tt[i + 1] - tt[i])
        s = (t - float(tt[i])) / h
        return ReferenceSample(t, _hermite(self.x, i, s, h), _hermite(self.y, i, s, h),
                               _hermite(self.z, i, s, h), _hermite(self.yaw, i, s, h))
