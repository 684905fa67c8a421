"""Eq. 1 + eq. 2 under RK4, ground contact, gust profile."""

import math

import numpy as np
import pytest

from flatnav.config import GustConfig, VehicleConfig
from flatnav.dynamics import advance, gust_force, step
from flatnav.mixer import inputs_from_thrusts
from flatnav.state import VehicleState

V = VehicleConfig()
HOVER = V.m * V.g / 4.0


def state(**kw) -> VehicleState:
    base = dict(t=0.0, x=0.0, y=0.0, z=10.0, vx=0.0, vy=0.0, vz=0.0, roll=0.0, pitch=0.0,
                yaw=0.0, roll_rate=0.0, pitch_rate=0.0, yaw_rate=0.0)
    base.update(kw)
    return VehicleState(**base)


def test_hover_thrust_keeps_state_constant():
    s0 = state(x=1.0, y=-2.0, yaw=0.7)
    s1 = advance(V, s0, [HOVER] * 4, 2.0, 0.001)
    assert s1.t == pytest.approx(2.0)
    np.testing.assert_allclose(s1.vector(), s0.vector(), atol=1e-9)


def test_free_fall():
    t = 1.0
    s1 = advance(V, state(z=100.0), [0.0] * 4, t, 0.001)
    assert s1.z == pytest.approx(100.0 - 0.5 * V.g * t * t, abs=1e-9)
    assert s1.vz == pytest.approx(-V.g * t, abs=1e-9)
    assert s1.x == 0.0 and s1.y == 0.0


def test_pitch_acceleration_matches_u2_of_eq2():
    d = 0.05
    thrusts = [HOVER - d, HOVER - d, HOVER + d, HOVER + d]
    u2 = inputs_from_thrusts(V, thrusts)[1]
    assert u2 == pytest.approx(V.l * 4 * d / V.I1)
    t = 0.2
    s1 = advance(V, state(), thrusts, t, 0.001)
    assert s1.pitch_rate == pytest.approx(u2 * t, rel=1e-9)
    assert s1.pitch == pytest.approx(0.5 * u2 * t * t, rel=1e-9)
    assert s1.roll == pytest.approx(0.0, abs=1e-12)
    assert s1.yaw == pytest.approx(0.0, abs=1e-12)
    # pitch > 0 tilts the thrust towards +x (eq. 1 with psi = 0)
    assert s1.vx > 0.0


def test_roll_and_yaw_inputs_follow_eq2():
    d = 0.02
    thrusts = [HOVER - d, HOVER + d, HOVER + d, HOVER - d]   # u3 > 0 only
    s1 = advance(V, state(), thrusts, 0.1, 0.001)
    assert s1.roll_rate == pytest.approx(inputs_from_thrusts(V, thrusts)[2] * 0.1, rel=1e-9)
    assert s1.vy < 0.0   # eq. 1: y'' = -u1 sin(phi) at psi = theta = 0
    thrusts = [HOVER + d, HOVER - d, HOVER + d, HOVER - d]   # u4 > 0 only
    s1 = advance(V, state(), thrusts, 0.1, 0.001)
    assert s1.yaw_rate == pytest.approx(inputs_from_thrusts(V, thrusts)[3] * 0.1, rel=1e-9)
    assert s1.roll == pytest.approx(0.0, abs=1e-12) and s1.pitch == pytest.approx(0.0, abs=1e-12)


def _manoeuvre(dt: float) -> np.ndarray:
    thrusts = [HOVER * 1.1 - 0.04, HOVER * 1.1 - 0.01, HOVER * 1.1 + 0.05, HOVER * 1.1 + 0.02]
    vehicle = VehicleConfig(drag=(0.3, 0.2, 0.4, 0.01, 0.02, 0.03))
    return advance(vehicle, state(vx=1.0, roll=0.1, yaw=0.5), thrusts, 1.0, dt).vector()


def test_rk4_fourth_order_convergence():
    ref = _manoeuvre(1e-4)
    e1 = np.max(np.abs(_manoeuvre(0.04) - ref))
    e2 = np.max(np.abs(_manoeuvre(0.02) - ref))
    assert e1 > 1e-9   # the manoeuvre is not trivially integrated exactly
    assert 12.0 < e1 / e2 < 20.0


def test_drag_decays_velocity():
    k = (0.5, 0.5, 0.5, 0.1, 0.1, 0.1)
    vehicle = VehicleConfig(drag=k)
    s0 = state(vx=2.0, vy=-1.0, vz=0.5, roll_rate=1.0, pitch_rate=-1.0, yaw_rate=2.0)
    t = 1.0
    s1 = advance(vehicle, s0, [0.0] * 4, t, 0.001, lambda _t: (0.0, 0.0, V.m * V.g))
    assert s1.vx == pytest.approx(2.0 * math.exp(-k[0] / V.m * t), rel=1e-9)
    assert s1.vy == pytest.approx(-1.0 * math.exp(-k[1] / V.m * t), rel=1e-9)
    assert s1.vz == pytest.approx(0.5 * math.exp(-k[2] / V.m * t), rel=1e-9)
    assert s1.pitch_rate == pytest.approx(-math.exp(-V.l * k[3] / V.I1 * t), rel=1e-9)
    assert s1.roll_rate == pytest.approx(math.exp(-V.l * k[4] / V.I2 * t), rel=1e-9)
    assert s1.yaw_rate == pytest.approx(2.0 * math.exp(-k[5] / V.I3 * t), rel=1e-9)


def test_rests_on_ground_with_low_thrust():
    s0 = state(z=0.0, yaw=0.4)
    thrusts = [HOVER * 0.9, HOVER * 0.8, HOVER * 0.95, HOVER * 0.7]   # below weight, with torques
    s1 = advance(V, s0, thrusts, 1.0, 0.001)
    np.testing.assert_array_equal(s1.vector(), s0.vector())


def test_hover_thrust_on_ground_does_not_lift():
    s1 = advance(V, state(z=0.0), [HOVER] * 4, 1.0, 0.001)
    assert s1.z == 0.0 and s1.vz == 0.0


def test_lift_off_when_thrust_exceeds_weight():
    thrusts = [HOVER * 1.2] * 4
    t = 1.0
    s1 = advance(V, state(z=0.0), thrusts, t, 0.001)
    a = 4 * HOVER * 1.2 / V.m - V.g
    assert s1.z == pytest.approx(0.5 * a * t * t, rel=1e-6)
    assert s1.vz == pytest.approx(a * t, rel=1e-6)


def test_no_penetration_and_rest_after_touchdown():
    s = tuple(state(z=0.5, vx=1.0, vz=-2.0).vector())
    for _ in range(2000):
        s = step(V, s, (0.0,) * 4, 0.001)
        assert s[2] >= 0.0
    assert s[2] == 0.0 and s[3:6] == (0.0, 0.0, 0.0)


def test_gust_profile():
    gust = GustConfig(start_s=2.0, duration_s=1.0, force_n=(1.0, -2.0, 0.5))
    assert gust_force(gust, 1.99) == (0.0, 0.0, 0.0)
    assert gust_force(gust, 2.0) == (0.0, 0.0, 0.0)
    assert gust_force(gust, 3.0) == (0.0, 0.0, 0.0)
    assert gust_force(gust, 10.0) == (0.0, 0.0, 0.0)
    np.testing.assert_allclose(gust_force(gust, 2.5), (1.0, -2.0, 0.5))
    np.testing.assert_allclose(gust_force(gust, 2.25), (0.5, -1.0, 0.25))
    # smooth rise and fall: symmetric and monotone on each half
    ts = np.linspace(2.0, 2.5, 51)
    fx = [gust_force(gust, t)[0] for t in ts]
    assert np.all(np.diff(fx) > 0)
    assert gust_force(gust, 2.2) == pytest.approx(gust_force(gust, 2.8))
    assert gust_force(GustConfig(), 0.0) == (0.0, 0.0, 0.0)


def test_gust_pushes_vehicle():
    gust = GustConfig(start_s=0.0, duration_s=1.0, force_n=(0.67, 0.0, 0.0))
    s1 = advance(V, state(), [HOVER] * 4, 1.0, 0.001, lambda t: gust_force(gust, t))
    # impulse = peak * duration / 2 -> delta v = 0.5 m/s
    assert s1.vx == pytest.approx(0.5, rel=1e-6)


def test_nan_thrust_propagates():
    s1 = advance(V, state(), [HOVER, float("nan"), HOVER, HOVER], 0.01, 0.001)
    assert not s1.is_finite()
    s1 = advance(V, state(z=0.0), [float("nan")] * 4, 0.01, 0.001)   # also from the ground
    assert not s1.is_finite()


def bench_step(n: int = 100_000) -> float:
    """Microseconds per RK4 step (not a test)."""
    import timeit
    s = tuple(state(vx=0.1, roll=0.01, pitch=0.02).vector())
    return timeit.timeit(lambda: step(V, s, (1.7, 1.6, 1.65, 1.66), 0.001), number=n) / n * 1e6
