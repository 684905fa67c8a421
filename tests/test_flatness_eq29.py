"""Eq. 29 against eq. 1 itself: the snap's drift and input matrix (flatnav/flatness.py)
checked by finite differences of eq. 1's horizontal acceleration along smooth attitude
and thrust histories. Written from eq. 1's trigonometric form, apart from eq. 27."""
import math

import numpy as np
import pytest

from flatnav.flatness import input_matrix, lateral_derivatives

H = 1e-3   # finite-difference step, s


def _history(t, tilt):
    """theta, phi, psi (rad) and u1 (m/s^2): smooth, with a far-turned yaw."""
    theta = tilt * math.sin(1.3 * t + 0.2)
    phi = -0.8 * tilt * math.cos(0.9 * t)
    psi = 1.4 + 0.7 * math.sin(0.5 * t)
    u1 = 9.81 + 1.5 * math.sin(2.1 * t)
    return theta, phi, psi, u1


def _accel(t, tilt):
    """(x'', y'') of eq. 1 (no drag, no wind)."""
    theta, phi, psi, u1 = _history(t, tilt)
    return np.array([
        u1 * (math.cos(psi) * math.sin(theta) * math.cos(phi) + math.sin(psi) * math.sin(phi)),
        u1 * (math.sin(psi) * math.sin(theta) * math.cos(phi) - math.cos(psi) * math.sin(phi))])


def _jet(f, t):
    """(f, f', f'') by central differences."""
    a, b, c = f(t - H), f(t), f(t + H)
    return b, (c - a) / (2 * H), (c - 2 * b + a) / H ** 2


@pytest.mark.parametrize("tilt", [0.05, 0.3, 0.6])
@pytest.mark.parametrize("t", [0.0, 0.7, 2.3])
def test_jerk_drift_and_input_matrix_match_eq1(t, tilt):
    theta, phi, psi = (_jet(lambda s, k=k: _history(s, tilt)[k], t) for k in range(3))
    w = _jet(lambda s: (lambda th, ph, ps, u: u * math.cos(th) * math.cos(ph))(
        *_history(s, tilt)), t)
    a, jerk, snap = _jet(lambda s: _accel(s, tilt), t)

    free = lambda j: (j[0], j[1], 0.0)   # noqa: E731 - theta'' = phi'' = 0: the drift alone
    (x2, x3, drift_x), (y2, y3, drift_y) = lateral_derivatives(free(theta), free(phi), psi, w)
    np.testing.assert_allclose([x2, y2], a, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose([x3, y3], jerk, rtol=1e-5, atol=1e-6)

    b = input_matrix(theta[0], phi[0], psi[0], w[0])
    predicted = np.array([drift_x, drift_y]) + b @ np.array([theta[2], phi[2]])
    np.testing.assert_allclose(predicted, snap, rtol=1e-4, atol=1e-4)

    # with the true theta'', phi'' the third output is the whole snap
    (_, _, snap_x), (_, _, snap_y) = lateral_derivatives(theta, phi, psi, w)
    np.testing.assert_allclose([snap_x, snap_y], snap, rtol=1e-4, atol=1e-4)


def test_input_matrix_is_the_snaps_sensitivity_to_u2_u3():
    # B's columns are d(snap)/d(theta'') and d(snap)/d(phi'') at fixed everything else
    theta, phi, psi, w = (0.2, 0.5, 0.0), (-0.3, -0.2, 0.0), (1.0, 0.3, 0.1), (10.0, 0.5, -0.2)
    base = np.array([d[2] for d in lateral_derivatives(theta, phi, psi, w)])
    cols = []
    for k in range(2):
        bumped = [theta, phi]
        bumped[k] = (bumped[k][0], bumped[k][1], 1.0)
        cols.append(np.array([d[2] for d in lateral_derivatives(*bumped, psi, w)]) - base)
    np.testing.assert_allclose(np.column_stack(cols), input_matrix(0.2, -0.3, 1.0, 10.0),
                               rtol=1e-12, atol=1e-12)
