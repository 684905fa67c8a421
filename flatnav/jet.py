"""Truncated Taylor series ("jets") for exact time derivatives.

The planner and the flatness controller need derivatives of composed
expressions up to the 5th order (x*(t) of eq. 39 has zero derivatives up to
the 5th; the reference needs x_d up to x_d^(4) for eq. 30). Finite differences
would lose precision exactly where it matters, so every quantity is carried as
a jet: ``c[k] = f^(k)(t) / k!`` for k = 0..order, vectorised over samples
(``c`` has shape ``(order + 1, *samples)``). Arithmetic and the elementary
functions below propagate the coefficients with the usual recurrences, so the
derivatives are exact up to rounding.
"""

from __future__ import annotations

from math import factorial

import numpy as np


class Jet:
    __slots__ = ("c",)

    def __init__(self, coeffs):
        self.c = np.asarray(coeffs, dtype=float)

    # ---- construction / access ---------------------------------------------------
    @classmethod
    def variable(cls, t, order: int) -> "Jet":
        """The independent variable itself: value t, first derivative 1."""
        t = np.asarray(t, float)
        c = np.zeros((order + 1,) + t.shape)
        c[0] = t
        if order >= 1:
            c[1] = 1.0
        return cls(c)

    @classmethod
    def constant(cls, value, order: int, shape=()) -> "Jet":
        c = np.zeros((order + 1,) + tuple(shape))
        c[0] = value
        return cls(c)

    @property
    def order(self) -> int:
        return self.c.shape[0] - 1

    @property
    def value(self) -> np.ndarray:
        return self.c[0]

    def derivative(self, k: int) -> np.ndarray:
        """f^(k) (not divided by k!)."""
        return self.c[k] * factorial(k)

    def derivatives(self) -> np.ndarray:
        """Array ``[f, f', ..., f^(order)]``."""
        scale = np.array([factorial(k) for k in range(self.order + 1)], float)
        return self.c * scale.reshape((-1,) + (1,) * (self.c.ndim - 1))

    def truncate(self, order: int) -> "Jet":
        return Jet(self.c[: order + 1])

    def diff(self) -> "Jet":
        """The jet of f' (one order less)."""
        k = np.arange(1, self.order + 1, dtype=float).reshape((-1,) + (1,) * (self.c.ndim - 1))
        return Jet(self.c[1:] * k)

    # ---- arithmetic -------------------------------------------------------------
    def _lift(self, other) -> "Jet":
        if isinstance(other, Jet):
            return other
        c = np.zeros_like(self.c)
        c[0] = other
        return Jet(c)

    def __add__(self, other):
        return Jet(self.c + self._lift(other).c)

    __radd__ = __add__

    def __sub__(self, other):
        return Jet(self.c - self._lift(other).c)

    def __rsub__(self, other):
        return Jet(self._lift(other).c - self.c)

    def __neg__(self):
        return Jet(-self.c)

    def __mul__(self, other):
        if not isinstance(other, Jet):
            return Jet(self.c * other)
        a, b = np.broadcast_arrays(self.c, other.c)
        n = min(self.order, other.order)
        out = np.zeros((n + 1,) + a.shape[1:])
        for k in range(n + 1):
            for j in range(k + 1):
                out[k] += a[j] * b[k - j]
        return Jet(out)

    __rmul__ = __mul__

    def __truediv__(self, other):
        if not isinstance(other, Jet):
            return Jet(self.c / other)
        a, b = np.broadcast_arrays(self.c, other.c)
        n = min(self.order, other.order)
        out = np.zeros((n + 1,) + a.shape[1:])
        for k in range(n + 1):
            acc = a[k].copy()
            for j in range(1, k + 1):
                acc -= b[j] * out[k - j]
            out[k] = acc / b[0]
        return Jet(out)

    def __rtruediv__(self, other):
        return self._lift(other) / self

    def __pow__(self, n: int):
        if not isinstance(n, int) or n < 0:
            raise ValueError("Jet power supports non-negative integers only")
        out = self._lift(1.0)
        for _ in range(n):
            out = out * self
        return out

    # ---- elementary functions ---------------------------------------------------
    def sincos(self) -> tuple["Jet", "Jet"]:
        """(sin f, cos f) from s' = c f', c' = -s f'."""
        g = self.c
        s = np.zeros_like(g)
        c = np.zeros_like(g)
        s[0], c[0] = np.sin(g[0]), np.cos(g[0])
        for k in range(1, self.order + 1):
            for j in range(1, k + 1):
                s[k] += j * g[j] * c[k - j]
                c[k] -= j * g[j] * s[k - j]
            s[k] /= k
            c[k] /= k
        return Jet(s), Jet(c)

    def sin(self) -> "Jet":
        return self.sincos()[0]

    def cos(self) -> "Jet":
        return self.sincos()[1]

    def exp(self) -> "Jet":
        g = self.c
        e = np.zeros_like(g)
        e[0] = np.exp(g[0])
        for k in range(1, self.order + 1):
            for j in range(1, k + 1):
                e[k] += j * g[j] * e[k - j]
            e[k] /= k
        return Jet(e)

    def sqrt(self) -> "Jet":
        g = self.c
        r = np.zeros_like(g)
        r[0] = np.sqrt(g[0])
        for k in range(1, self.order + 1):
            acc = g[k].copy()
            for j in range(1, k):
                acc -= r[j] * r[k - j]
            r[k] = acc / (2.0 * r[0])
        return Jet(r)

    def integrate(self, value0) -> "Jet":
        """The jet F with F' = self and F(t) = value0 (one order more)."""
        k = np.arange(1, self.order + 2, dtype=float).reshape((-1,) + (1,) * (self.c.ndim - 1))
        out = np.zeros((self.order + 2,) + self.c.shape[1:])
        out[0] = value0
        out[1:] = self.c / k
        return Jet(out)

    def arctan(self) -> "Jet":
        """arctan f, from (arctan f)' = f' / (1 + f^2)."""
        return (self.diff() / (1.0 + self.truncate(self.order - 1) ** 2)).integrate(
            np.arctan(self.c[0])) if self.order else Jet(np.arctan(self.c))

    def arcsin(self) -> "Jet":
        """arcsin f, from (arcsin f)' = f' / sqrt(1 - f^2)."""
        if not self.order:
            return Jet(np.arcsin(self.c))
        low = self.truncate(self.order - 1)
        return (self.diff() / (1.0 - low * low).sqrt()).integrate(np.arcsin(self.c[0]))


def atan2(y: Jet, x: Jet) -> Jet:
    """atan2(y, x), from d/dt atan2 = (x y' - y x') / (x^2 + y^2)."""
    angle = np.arctan2(y.c[0], x.c[0])
    n = min(y.order, x.order)
    if not n:
        return Jet(angle[None])
    xl, yl = x.truncate(n - 1), y.truncate(n - 1)
    rate = (xl * y.truncate(n).diff() - yl * x.truncate(n).diff()) / (xl * xl + yl * yl)
    return rate.integrate(angle)


def polyval(coeffs_low_first, s: Jet) -> Jet:
    """p(s) for a polynomial with coefficients ``[a0, a1, ...]`` (Horner on jets)."""
    out = s._lift(0.0)
    for a in reversed(list(coeffs_low_first)):
        out = out * s + a
    return out
