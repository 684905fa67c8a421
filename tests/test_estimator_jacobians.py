"""The estimator's analytic Jacobians (flatnav/estimator_jacobians.py) against finite
differences of the models they linearise: the RK4 step of eq. 1 with the force, and the
IMU's readings, in flight and at rest on the ground."""
import numpy as np
import pytest

from flatnav.config import Config
from flatnav.dynamics import step
from flatnav.estimator_jacobians import N, imu_jacobian, transition
from flatnav.sensors import body_rates, specific_force

V = Config().vehicle
F, FR = slice(18, 21), slice(21, 24)


def _fd(fn, x, eps=1e-6):
    y0 = fn(x)
    J = np.zeros((len(y0), len(x)))
    for j in range(len(x)):
        xp = x.copy()
        xp[j] += eps
        J[:, j] = (fn(xp) - y0) / eps
    return J


def _rk4(x, thrust, dt):
    out = x.copy()
    f = x[F] + 0.5 * dt * x[FR]
    out[:12] = step(V, x[:12], thrust, dt, tuple(f * V.m), ground=False)
    out[F] = x[F] + dt * x[FR]
    return out


def _imu(x, u1):
    return np.concatenate([np.array(body_rates(x[6], x[7], x[9:12])) + x[12:15],
                           specific_force(V, x[:12], u1, x[F]) + x[15:18]])


def _flying_state(rng):
    x = rng.normal(0.0, 1.0, N)
    x[2] = 5.0 + abs(x[2])
    x[6:8] = rng.uniform(-0.5, 0.5, 2)   # tilts of flight
    x[8] = rng.uniform(-3.0, 3.0)
    x[F] *= 0.3
    return x


@pytest.mark.parametrize("seed", range(5))
def test_the_transition_is_the_rk4_steps_finite_difference(seed):
    rng = np.random.default_rng(seed)
    x = _flying_state(rng)
    thrust = tuple(rng.uniform(1.0, 5.0, 4))
    dt = 0.005
    fd = _fd(lambda s: _rk4(s, thrust, dt), x)
    a = transition(V, x, thrust, dt)
    # to second order in dt: 0.1 % of the attitude -> velocity entries at 1 rad/s rates
    assert np.abs(a - fd).max() < 5e-5
    # the coupling that matters: attitude -> velocity under thrust
    assert np.abs(a[3:6, 6:9]).max() > 1e-3


@pytest.mark.parametrize("seed", range(5))
def test_the_imu_jacobian_is_its_models_finite_difference_in_flight(seed):
    rng = np.random.default_rng(seed)
    x = _flying_state(rng)
    u1 = rng.uniform(5.0, 15.0)
    fd = _fd(lambda s: _imu(s, u1), x)
    assert np.abs(imu_jacobian(V, x, u1) - fd).max() < 1e-5


def test_the_imu_jacobian_at_rest_on_the_ground():
    x = np.zeros(N)
    x[6:9] = [0.02, -0.01, 0.7]
    u1 = 0.5 * V.g   # short of the weight: resting
    fd = _fd(lambda s: _imu(s, u1), x, eps=-1e-7)   # from inside the rest branch (z <= 0)
    H = imu_jacobian(V, x, u1)
    cols = [c for c in range(N) if c not in (2, 5)]   # z, vz: the branch's boundary
    assert np.abs(H[:, cols] - fd[:, cols]).max() < 1e-5
    assert not H[3:6, 18:21].any()   # at rest the force does not reach the accelerometer
