"""Rejoining the planned path from wherever the vehicle is (beyond the paper; docs/recovery.md).

Eq. 27's error dynamics are Table 1's (s + 1)^4: a vehicle that comes back from a command
gap levelled, with errors in velocity, acceleration and jerk, is pulled back by four poles
at -1 rad/s, and that free response swings out by metres (an acceleration error of 1 m/s^2
alone peaks near 0.9 m). Instead, when the free response of the error from the current
state would grow by more than ``control.rejoin_growth_m`` (:class:`GrowthPredictor`), the
commanded reference becomes a transition in the flat outputs (x, y, z) that starts *at* the
vehicle's state and merges into the plan ``T`` later:

    r_c(t) = r_p(t) - E(t - t0),   E^(k)(0) = r_p^(k)(t0) - F^(k)(t0)  (k = 0..3),
                                   E^(k)(T) = 0                        (k = 0..4)

with E a degree-8 polynomial (x, y; for z only k = 0, 1 are matched, the vertical loop of
eq. 17 being second order): r_c is the vehicle's own position, velocity, acceleration and
jerk at t0 and is the plan, up to the snap that eq. 30 feeds forward, from t0 + T on. The
law of eqs. 15-17 and 30-34 then tracks r_c with its gains unchanged. ``T`` is the shortest
of ``REJOIN_DURATIONS_S`` (found by bisection, taking a longer transition to be no harder:
the shortest first, then at most 6 more checks, where a scan costs up to 21) whose r_c keeps the planner's limits (tilt of eq. 28, |u1| of
section 4.2, the thrust eq. 27 can invert) at every sample. F''(t0) and F'''(t0) are the
vehicle's from its attitude and rates (eq. 27 differentiated, flatness.lateral_derivatives)
with the thrust acceleration the law commands (eq. 16), as flatnav.control inverts eq. 27.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from flatnav.config import ControlConfig, LimitsConfig, VehicleConfig
from flatnav.control import NO_FORCE, Force, compute_command
from flatnav.flatness import lateral_derivatives, tilt_from_acceleration
from flatnav.state import ReferenceSample, VehicleState

REJOIN_DURATIONS_S = tuple(1.0 + 0.25 * k for k in range(21))   # 1 to 6 s
_GRID_S = 0.05               # r_c is checked against the limits this often
_HORIZON_S, _HORIZON_DT = 8.0, 0.05   # the free response's window and step


def _basis() -> np.ndarray:
    """(4, 9) coefficients (ascending powers of s in [0, 1]) of b_k, k = 0..3:
    b_k^(j)(0) = 1 if j == k else 0 (j = 0..3), b_k^(j)(1) = 0 (j = 0..4)."""
    n = 9
    rows = []
    for j in range(4):          # derivative j at s = 0: j! * c_j
        r = np.zeros(n)
        r[j] = math.factorial(j)
        rows.append(r)
    for j in range(5):          # derivative j at s = 1
        rows.append(np.array([math.perm(i, j) if i >= j else 0.0 for i in range(n)], float))
    a = np.array(rows)
    rhs = np.zeros((n, 4))
    rhs[:4, :4] = np.eye(4)
    return np.linalg.solve(a, rhs).T


_B = _basis()
_POWERS = np.arange(9)


def _derivative_rows(s: float) -> np.ndarray:
    """(5, 9): d^m/ds^m of s^i at s, m = 0..4."""
    out = np.zeros((5, 9))
    for m in range(5):
        for i in range(m, 9):
            out[m, i] = math.perm(i, m) * s ** (i - m)
    return out


@dataclass(frozen=True)
class Rejoin:
    """E of the module docstring for x, y, z, from ``t0`` over ``duration_s``."""
    t0: float
    duration_s: float
    coeffs: np.ndarray   # (3 axes, 9): E as a polynomial in s = (t - t0) / duration_s

    @classmethod
    def from_errors(cls, t0: float, duration_s: float, errors: np.ndarray) -> "Rejoin":
        """``errors``: (3, 4), E^(k)(0) per axis and k = 0..3 (in seconds, not in s)."""
        scale = duration_s ** np.arange(4)        # d/dtau = (1/T) d/ds
        return cls(t0, duration_s, (errors * scale) @ _B)

    @property
    def end(self) -> float:
        return self.t0 + self.duration_s

    def offset(self, t: float) -> np.ndarray:
        """(3, 5): E^(m)(t - t0), m = 0..4, per axis (zero outside the transition)."""
        if not self.t0 <= t < self.end:
            return np.zeros((3, 5))
        rows = _derivative_rows((t - self.t0) / self.duration_s)
        return (self.coeffs @ rows.T) / self.duration_s ** np.arange(5)

    def apply(self, ref: ReferenceSample) -> ReferenceSample:
        """The commanded reference r_p - E at ``ref.t``."""
        if not self.t0 <= ref.t < self.end:
            return ref
        e = self.offset(ref.t).tolist()
        return ReferenceSample(ref.t, *(tuple(a - b for a, b in zip(row, off))
                                        for row, off in zip((ref.x, ref.y, ref.z), e)),
                               ref.yaw)


def vehicle_flat_state(s: VehicleState, w: tuple[float, float]) -> np.ndarray:
    """(3, 4): x, y, z and their derivatives to the jerk (z: to the velocity, then 0),
    from the state and the thrust acceleration jet ``w`` = (w, w') (eq. 27)."""
    (ax, jx, _), (ay, jy, _) = lateral_derivatives(
        (s.pitch, s.pitch_rate, 0.0), (s.roll, s.roll_rate, 0.0), (s.yaw, s.yaw_rate, 0.0),
        (w[0], w[1], 0.0))
    return np.array([[s.x, s.vx, ax, jx], [s.y, s.vy, ay, jy], [s.z, s.vz, 0.0, 0.0]])


def flat_errors(control: ControlConfig, vehicle: VehicleConfig, s: VehicleState,
                ref: ReferenceSample, force: Force = NO_FORCE,
                force_rate: Force = NO_FORCE) -> np.ndarray:
    """(3, 4): reference minus vehicle, derivatives 0..3 (z: 0..1, the rest 0). The thrust
    acceleration is the one the law commands for ``ref`` (eq. 16: w = nu_z + g, w' = nu_z'),
    as eq. 27's inversion in flatnav.control takes it; with wind compensation (``force``,
    per unit mass, and its rate) as the law takes it too: the thrust delivers w - f_z, and
    the vehicle's accelerations and jerks are the thrust's plus f and f'."""
    zd = ref.z
    fx, fy, fz = force
    dfx, dfy, dfz = force_rate
    nu_z = zd[2] + control.k11 * (zd[1] - s.vz) + control.k12 * (zd[0] - s.z)
    nu_z1 = zd[3] + control.k11 * (zd[2] - nu_z) + control.k12 * (zd[1] - s.vz)
    flat = vehicle_flat_state(s, (vehicle.g + nu_z - fz, nu_z1 - dfz))
    flat[0, 2:] += fx, dfx
    flat[1, 2:] += fy, dfy
    e = np.array([ref.x[:4], ref.y[:4], zd[:4]]) - flat
    e[2, 2:] = 0.0
    return e


def rejoin_errors(control: ControlConfig, vehicle: VehicleConfig, s: VehicleState,
                  planned: ReferenceSample, force: Force = NO_FORCE,
                  force_rate: Force = NO_FORCE) -> np.ndarray:
    """E^(k)(0) of the module docstring. The law's thrust depends on the commanded z, so x
    and y are matched for the thrust it commands once z is: z and z' the vehicle's, z'' and
    z''' the plan's."""
    z_matched = ReferenceSample(planned.t, planned.x, planned.y,
                                (s.z, s.vz) + tuple(planned.z[2:]), planned.yaw)
    e = flat_errors(control, vehicle, s, z_matched, force, force_rate)
    e[2, :2] = planned.z[0] - s.z, planned.z[1] - s.vz
    return e


class GrowthPredictor:
    """How far the free response of e^(4) + k1 e^(3) + k2 e'' + k3 e' + k4 e = 0 (x with
    control.k2, y with control.k3) takes the horizontal error beyond its present size."""

    def __init__(self, cfg: ControlConfig):
        self._rows = (self._response(cfg.k2), self._response(cfg.k3))

    @staticmethod
    def _response(k) -> np.ndarray:
        a = np.zeros((4, 4))
        a[0, 1] = a[1, 2] = a[2, 3] = 1.0
        a[3] = [-k[3], -k[2], -k[1], -k[0]]
        step, term = np.eye(4), np.eye(4)
        for n in range(1, 25):                    # exp(A dt), Taylor: |A dt| < 1
            term = term @ a * (_HORIZON_DT / n)
            step = step + term
        rows, phi = [], np.eye(4)
        for _ in range(round(_HORIZON_S / _HORIZON_DT)):
            phi = step @ phi
            rows.append(phi[0].copy())
        return np.array(rows)

    def growth(self, e: np.ndarray) -> float:
        """``e``: (>= 2, 4) errors (x, y rows; derivatives 0..3)."""
        ex, ey = self._rows[0] @ e[0], self._rows[1] @ e[1]
        peak = float(np.sqrt(np.max(ex * ex + ey * ey)))
        return peak - math.hypot(e[0, 0], e[1, 0])


def states_on_reference(refs: list[ReferenceSample], g: float, dt: float = 1e-4
                        ) -> list[VehicleState]:
    """The vehicle exactly on each of ``refs``: attitude of eq. 28, its rates by central
    differences along each reference's own Taylor expansion."""
    jets = np.array([(r.x[2:5], r.y[2:5], r.z[2:5]) for r in refs])      # (n, 3, 3)
    yaw = np.array([r.yaw for r in refs])                                # (n, 3)

    def attitude(h: float):
        a = jets[:, :, 0] + jets[:, :, 1] * h + 0.5 * jets[:, :, 2] * h * h
        return tilt_from_acceleration(a[:, 0], a[:, 1], a[:, 2],
                                      yaw[:, 0] + yaw[:, 1] * h + 0.5 * yaw[:, 2] * h * h, g)
    (th0, ph0), (theta, phi), (th1, ph1) = attitude(-dt), attitude(0.0), attitude(dt)
    rates = np.stack([(ph1 - ph0) / (2 * dt), (th1 - th0) / (2 * dt)], axis=1).tolist()
    return [VehicleState(r.t, r.x[0], r.y[0], r.z[0], r.x[1], r.y[1], r.z[1], p, th, r.yaw[0],
                         pr, thr, r.yaw[1])
            for r, p, th, (pr, thr) in zip(refs, phi.tolist(), theta.tolist(), rates)]


def _feasible(control: ControlConfig, limits: LimitsConfig, vehicle: VehicleConfig,
              rejoin: Rejoin, planned: Callable[[int], ReferenceSample]) -> bool:
    """r_c within the planner's tilt and u1 limits (flatnav/feasibility.py), and the law's
    nominal command on it unsaturated (every rotor within its thrust range), every
    ``_GRID_S``; ``planned(k)``: the plan at t0 + k _GRID_S."""
    refs = [rejoin.apply(planned(k)) for k in range(round(rejoin.duration_s / _GRID_S))]
    a = np.array([(r.x[2], r.y[2], r.z[2] + vehicle.g) for r in refs])
    horizontal, w = np.hypot(a[:, 0], a[:, 1]), a[:, 2]
    if (w < control.thrust_accel_min).any():
        return False
    if (np.arctan2(horizontal, w) > math.radians(limits.tilt_max_deg)).any():
        return False
    if (np.hypot(horizontal, w) > min(control.u1_max, limits.u1_max)).any():
        return False
    return not any(compute_command(control, vehicle, s, r).saturated
                   for s, r in zip(states_on_reference(refs, vehicle.g), refs))


def plan_rejoin(control: ControlConfig, limits: LimitsConfig, vehicle: VehicleConfig,
                s: VehicleState, planned: Callable[[float], ReferenceSample],
                force: Force = NO_FORCE, force_rate: Force = NO_FORCE) -> Rejoin:
    """The shortest feasible transition from ``s`` onto ``planned`` (the longest if none is);
    ``force``, ``force_rate``: the compensated external force, as the law takes it."""
    errors = rejoin_errors(control, vehicle, s, planned(s.t), force, force_rate)
    grid: dict[int, ReferenceSample] = {}

    def on_grid(k: int) -> ReferenceSample:
        if k not in grid:
            grid[k] = planned(s.t + k * _GRID_S)
        return grid[k]

    def feasible(i: int) -> bool:
        return _feasible(control, limits, vehicle,
                         Rejoin.from_errors(s.t, REJOIN_DURATIONS_S[i], errors), on_grid)

    lo, hi = 1, len(REJOIN_DURATIONS_S) - 1   # the shortest first: most often it is feasible
    if feasible(0):
        hi = 0
    elif feasible(hi):
        while lo < hi:
            mid = (lo + hi) // 2
            if feasible(mid):
                hi = mid
            else:
                lo = mid + 1
    return Rejoin.from_errors(s.t, REJOIN_DURATIONS_S[hi], errors)
