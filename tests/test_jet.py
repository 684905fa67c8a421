"""Jets give exact derivatives of composed expressions."""
import numpy as np
import pytest

from flatnav.jet import Jet, atan2, polyval

T = np.linspace(0.1, 2.0, 7)


def test_variable_and_polynomial():
    t = Jet.variable(T, 4)
    p = polyval([1.0, -2.0, 0.5, 3.0], t)  # 1 - 2t + 0.5t^2 + 3t^3
    d = p.derivatives()
    assert np.allclose(d[0], 1 - 2 * T + 0.5 * T**2 + 3 * T**3)
    assert np.allclose(d[1], -2 + T + 9 * T**2)
    assert np.allclose(d[2], 1 + 18 * T)
    assert np.allclose(d[3], 18)
    assert np.allclose(d[4], 0)


def test_sin_exp_division_sqrt():
    t = Jet.variable(T, 5)
    s = (t * 2.0).sin()
    for k in range(6):
        assert np.allclose(s.derivative(k), 2.0**k * np.sin(2 * T + k * np.pi / 2))
    e = (t * -3.0).exp()
    assert np.allclose(e.derivative(3), -27 * np.exp(-3 * T))
    q = t.sin() / (t + 1.0)
    h = 1e-4  # a finite-difference cross-check of the first derivative only
    fd = (np.sin(T + h) / (T + h + 1) - np.sin(T - h) / (T - h + 1)) / (2 * h)
    assert np.allclose(q.derivative(1), fd, atol=1e-7)
    r = (t * t + 1.0).sqrt()
    assert np.allclose(r.derivative(2), 1 / (T**2 + 1) ** 1.5)


def test_arctan_arcsin_atan2():
    t = Jet.variable(T, 3)
    a = (t * 0.3).arctan()
    assert np.allclose(a.derivative(1), 0.3 / (1 + 0.09 * T**2))
    assert np.allclose(a.derivative(2), -2 * 0.027 * T / (1 + 0.09 * T**2) ** 2)
    b = (t * 0.4).arcsin()
    assert np.allclose(b.derivative(1), 0.4 / np.sqrt(1 - 0.16 * T**2))
    ang = atan2(t.sin(), t.cos())  # = t
    assert np.allclose(ang.value, T)
    assert np.allclose(ang.derivative(1), 1.0)
    assert np.allclose(ang.derivative(2), 0.0, atol=1e-12)


def test_power_rejects_negative():
    with pytest.raises(ValueError):
        Jet.variable(T, 2) ** -1
