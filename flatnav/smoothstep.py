"""Rest-to-rest timing laws: eq. 39 and its family.

Eq. 39 is the degree-11 polynomial S(sigma) with S(0) = 0, S(1) = 1 and zero
derivatives up to the 5th at both ends (eqs. 37-38), sigma = (t - t_i)/(t_f - t_i)
(eq. 40). The family with zero derivatives up to the n-th is

    S_n(sigma) = sigma^(n+1) * sum_k C(n+k, k) C(2n+1, n-k) (-sigma)^k,  k = 0..n

so n = 5 gives eq. 39's coefficients 462, -1980, 3465, -3080, 1386, -252 and
n = 2 the quintic 10, -15, 6 (used for the climb: its lower peak acceleration
keeps |u1| < 15 on a 15 m climb in about 4 s).
"""

from __future__ import annotations

from functools import lru_cache
from math import comb

import numpy as np

from flatnav.jet import Jet, polyval

EQ39_ORDER = 5


def smoothstep_coeffs(n: int = EQ39_ORDER) -> np.ndarray:
    """Coefficients (lowest degree first) of S_n, degree 2n + 1."""
    c = np.zeros(2 * n + 2)
    for k in range(n + 1):
        c[n + 1 + k] = comb(n + k, k) * comb(2 * n + 1, n - k) * (-1) ** k
    return c


def smoothstep_jet(t, t_i: float, t_f: float, order: int, n: int = EQ39_ORDER) -> Jet:
    """Jet of S_n(sigma(t)) (eqs. 39-40), 0 before t_i and 1 after t_f."""
    if t_f <= t_i:
        raise ValueError(f"t_f = {t_f} must be after t_i = {t_i}")
    t = np.asarray(t, float)
    sigma = Jet.variable((np.clip(t, t_i, t_f) - t_i) / (t_f - t_i), order)
    # d sigma / dt = 1 / (t_f - t_i) inside the window, 0 outside (the path is at rest there).
    inside = ((t > t_i) & (t < t_f)).astype(float)
    if order >= 1:
        sigma.c[1] = inside / (t_f - t_i)
    return polyval(smoothstep_coeffs(n), sigma)


@lru_cache(maxsize=None)
def _derivative_coeffs(n: int, order: int) -> tuple[tuple[float, ...], ...]:
    """Coefficients (highest degree first, for Horner) of S_n and its first ``order`` derivatives."""
    c = np.polynomial.Polynomial(smoothstep_coeffs(n))
    return tuple(tuple(float(a) for a in c.deriv(k).coef[::-1]) for k in range(order + 1))


def smoothstep_derivatives(t: float, t_i: float, t_f: float, order: int,
                           n: int = EQ39_ORDER) -> tuple[float, ...]:
    """d^k/dt^k S_n(sigma(t)), k = 0..order, at one float t (the controller's fast path)."""
    if t_f <= t_i:
        raise ValueError(f"t_f = {t_f} must be after t_i = {t_i}")
    if t <= t_i or t >= t_f:
        return (0.0 if t <= t_i else 1.0,) + (0.0,) * order
    T = t_f - t_i
    sigma = (t - t_i) / T
    out = []
    for k, coeffs in enumerate(_derivative_coeffs(n, order)):
        acc = 0.0
        for a in coeffs:
            acc = acc * sigma + a
        out.append(acc / T ** k)
    return tuple(out)


def peak_derivatives(n: int = EQ39_ORDER, samples: int = 20001) -> np.ndarray:
    """max |S_n^(k)| over [0, 1] for k = 0..5 (for feasibility estimates and docs)."""
    s = Jet.variable(np.linspace(0.0, 1.0, samples), 5)
    return np.abs(polyval(smoothstep_coeffs(n), s).derivatives()).max(axis=1)
