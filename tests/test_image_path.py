"""Eqs. 35-40: the desired image path and its timing."""
import numpy as np
import pytest

from flatnav.image_path import ImagePath, line_curve, paper_curve, via_curve
from flatnav.jet import Jet, polyval
from flatnav.smoothstep import smoothstep_coeffs, smoothstep_jet

START, END = (280.0, 200.0), (220.0, 120.0)


def eq36(x, start=START, end=END):
    (xi, yi), (xf, yf) = start, end
    r = (x - xi) / (xf - xi)
    return yi + (yf - yi) * r * (9 - 12 * r + 4 * r**2)


def test_eq39_coefficients():
    assert list(smoothstep_coeffs(5)[6:]) == [462, -1980, 3465, -3080, 1386, -252]


def test_boundary_conditions_eqs_37_38():
    s = smoothstep_jet(np.array([2.0, 17.0]), 2.0, 17.0, 5)
    d = s.derivatives()
    assert np.allclose(d[0], [0.0, 1.0])
    assert np.allclose(d[1:], 0.0, atol=1e-9)
    # Just inside the window the derivatives are already (tiny but) non-zero: it moves.
    inner = smoothstep_jet(np.array([9.5]), 2.0, 17.0, 5).derivatives()
    assert inner[1, 0] > 0


def test_constraints_eq35():
    c = paper_curve(START, END)
    s = Jet.variable(np.array([0.0, 0.5, 1.0]), 2)
    x, y = polyval(c.cx, s), polyval(c.cy, s)
    assert np.allclose(x.value, [280, 250, 220])
    assert np.allclose(y.value, [200, 2 * END[1] - START[1], 120])
    # dy/dx = (dy/ds)/(dx/ds) = 0 at the peak; d2y/dx2 has the sign of -(y_f - y_i)
    assert np.isclose(y.derivative(1)[1], 0.0)
    d2y_dx2 = y.derivative(2)[1] / x.derivative(1)[1] ** 2
    assert np.sign(d2y_dx2) == -np.sign(END[1] - START[1])
    # same curve as eq. 36 written in x*
    xs = np.linspace(220, 280, 13)
    px, py = c.point((xs - START[0]) / (END[0] - START[0]))
    assert np.allclose(py, eq36(xs))


def test_timed_path_eq39_derivatives_are_exact():
    path = ImagePath(paper_curve(START, END), 1.0, 16.0)
    t = np.linspace(1.0, 16.0, 301)
    x, y = path.jets(t, 5)
    sigma = (t - 1.0) / 15.0
    x_expected = 280 + (220 - 280) * np.polynomial.polynomial.polyval(sigma, smoothstep_coeffs(5))
    assert np.allclose(x.value, x_expected)
    assert np.allclose(y.value, eq36(x.value))
    dpoly = np.polynomial.polynomial.polyder(smoothstep_coeffs(5))
    assert np.allclose(x.derivative(1), -60 / 15 * np.polynomial.polynomial.polyval(sigma, dpoly))


def test_degenerate_vertical_path():
    c = paper_curve((200.0, 200.0), (200.0, 150.0))
    s = np.linspace(0, 1, 101)
    x, y = c.point(s)
    assert np.all(x == 200.0) and np.all(np.isfinite(y))
    assert np.isclose(y[50], 100.0)  # the peak row 2 y_f - y_i
    assert np.isclose(y[-1], 150.0)


def test_via_point_and_line():
    c = via_curve(START, (300.0, 100.0), END)
    s = np.linspace(0, 1, 2001)
    x, y = c.point(s)
    assert np.isclose(x[0], 280) and np.isclose(y[-1], 120)
    assert np.min(np.hypot(x - 300.0, y - 100.0)) < 0.5
    lx, ly = line_curve(START, END).point(np.array([0.5]))
    assert np.allclose([lx[0], ly[0]], [250, 160])


def test_bad_window():
    with pytest.raises(ValueError):
        smoothstep_jet(np.array([0.0]), 2.0, 2.0, 3)


def test_peak_accelerations_behind_the_climb_choice():
    """flatnav/altitude.py chooses the quintic climb from these peaks of S''."""
    from flatnav.smoothstep import peak_derivatives
    assert np.isclose(peak_derivatives(2)[2], 10 / np.sqrt(3), rtol=1e-4)  # 5.77
    assert np.isclose(peak_derivatives(5)[2], 11.2666, rtol=1e-4)
