"""Desired image path (x*(t), y*(t)) of eqs. 35-40, and the general case.

The path is a curve p(s) = (x(s), y(s)), s in [0, 1], timed by s = S(sigma(t))
of eqs. 39-40 (smooth start, fast middle, smooth arrival). Shapes:

- ``paper``: eq. 36 with s = (x* - x_i*)/(x_f* - x_i*):
      x(s) = x_i + (x_f - x_i) s,   y(s) = y_i + (y_f - y_i) s (9 - 12 s + 4 s^2)
  which passes through the peak ((x_f + x_i)/2, 2 y_f - y_i) of eq. 35 with zero
  slope there. Parameterising by s instead of x* removes eq. 36's division by
  x_f - x_i: for x_f = x_i the same curve degenerates to a vertical segment that
  goes out to the peak row, stops there and comes back (still smooth in time).
- ``line``: the straight segment.
- ``via``: the parabola through start, via-point and end (obstacle bypass), the
  via-point reached at s_v = chord-length fraction.

Coordinates are the normalized ones of eq. 5 (the shapes are affine-invariant, so
pixel and normalized forms describe the same curve).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flatnav.jet import Jet, polyval
from flatnav.smoothstep import smoothstep_jet


@dataclass(frozen=True)
class PathCurve:
    """p(s) as polynomials in s (coefficients lowest degree first)."""
    cx: tuple[float, ...]
    cy: tuple[float, ...]

    def point(self, s) -> tuple[np.ndarray, np.ndarray]:
        s = np.asarray(s, float)
        return np.polynomial.polynomial.polyval(s, self.cx), np.polynomial.polynomial.polyval(s, self.cy)

    def tangent(self, s_jet: Jet) -> tuple[Jet, Jet]:
        """dp/ds along a jet of s (the geometric direction, defined even at rest)."""
        dcx = np.polynomial.polynomial.polyder(self.cx)
        dcy = np.polynomial.polynomial.polyder(self.cy)
        return polyval(dcx, s_jet), polyval(dcy, s_jet)


def paper_curve(start, end) -> PathCurve:
    """Eq. 36 as a polynomial in s."""
    (xi, yi), (xf, yf) = start, end
    dx, dy = xf - xi, yf - yi
    return PathCurve((xi, dx), (yi, 9.0 * dy, -12.0 * dy, 4.0 * dy))


def line_curve(start, end) -> PathCurve:
    (xi, yi), (xf, yf) = start, end
    return PathCurve((xi, xf - xi), (yi, yf - yi))


def via_curve(start, via, end) -> PathCurve:
    """Quadratic through start (s=0), via (s=s_v) and end (s=1)."""
    p0, pv, p1 = (np.asarray(p, float) for p in (start, via, end))
    a, b = np.linalg.norm(pv - p0), np.linalg.norm(p1 - pv)
    if a + b == 0.0:
        return line_curve(start, end)
    s_v = min(max(a / (a + b), 0.05), 0.95)
    # Lagrange basis on nodes 0, s_v, 1 written as polynomials in s.
    l0 = np.polynomial.polynomial.polyfromroots([s_v, 1.0]) / (s_v * 1.0)
    lv = np.polynomial.polynomial.polyfromroots([0.0, 1.0]) / (s_v * (s_v - 1.0))
    l1 = np.polynomial.polynomial.polyfromroots([0.0, s_v]) / (1.0 - s_v)
    coeffs = np.outer(l0, p0) + np.outer(lv, pv) + np.outer(l1, p1)
    return PathCurve(tuple(coeffs[:, 0]), tuple(coeffs[:, 1]))


def make_curve(shape: str, start, end, via=None) -> PathCurve:
    if shape == "paper":
        return paper_curve(start, end)
    if shape == "line":
        return line_curve(start, end)
    if shape == "via":
        if via is None:
            raise ValueError("shape 'via' needs a via-point")
        return via_curve(start, via, end)
    raise ValueError(f"unknown path shape {shape!r}")


@dataclass(frozen=True)
class ImagePath:
    """The timed desired path x*(t), y*(t) between t_i and t_f (absolute times)."""
    curve: PathCurve
    t_i: float
    t_f: float

    def s_jet(self, t, order: int) -> Jet:
        return smoothstep_jet(t, self.t_i, self.t_f, order)

    def jets(self, t, order: int) -> tuple[Jet, Jet]:
        """(x*(t), y*(t)) with derivatives up to ``order`` (exact)."""
        s = self.s_jet(t, order)
        return polyval(self.curve.cx, s), polyval(self.curve.cy, s)
