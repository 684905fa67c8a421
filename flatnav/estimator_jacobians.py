"""Analytic Jacobians of the estimator's model (flatnav/estimator.py): eq. 1 with the
external force, and the IMU's readings (flatnav/sensors.py).

Prediction: the continuous Jacobian A = df/dx of eq. 1 about the state, with the thrusts'
inputs u1..u4 of eq. 2 held,

    d(p)/dt = v                      d(v)/dt = u1 r(phi, theta, psi) - D v + f
    d(angles)/dt = rates             d(rates)/dt = (u3, u2, u4) - (d5, d4, d6) rates
    d(f)/dt = f'                     biases, f': random walks

with r = (c_psi s_theta c_phi + s_psi s_phi, s_psi s_theta c_phi - c_psi s_phi,
c_theta c_phi), and the step's transition I + A dt + (A dt)^2 / 2 + (A dt)^3 / 6 (the
series of exp(A dt), A at the step's midpoint attitude: what a finite difference of the RK4
step gives, to second order in dt). The mean is still propagated by the RK4 step
itself (flatnav/dynamics.py).

IMU: gyro = body rates of the Euler rates + b_g; accelerometer = (0, 0, u1) + R^T (f - D v)
+ b_a in flight, R^T (0, 0, g) + b_a at rest on the ground (flatnav/sensors.py: the branch
is that of the state, its boundary has no derivative).

These replace finite differences of the RK4 step (19 steps per sub-step) and of the IMU's
model (20 evaluations per sample), which took most of the estimator's time: a tick has to
be done well within a control period for the command to reach the vehicle in time.
``tests/test_estimator_jacobians.py`` checks them against finite differences.
"""

from __future__ import annotations

import math

import numpy as np

from flatnav.camera import body_rotation, rot_x, rot_y, rot_z
from flatnav.config import VehicleConfig
from flatnav.sensors import resting

N = 24
_V, _ANG, _RATES = slice(3, 6), slice(6, 9), slice(9, 12)
_BG, _BA, _F, _FR = slice(12, 15), slice(15, 18), slice(18, 21), slice(21, 24)


def _d_rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[0.0, 0.0, 0.0], [0.0, -s, -c], [0.0, c, -s]])


def _d_rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, 0.0, c], [0.0, 0.0, 0.0], [-c, 0.0, -s]])


def _d_rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, -c, 0.0], [c, -s, 0.0], [0.0, 0.0, 0.0]])


def continuous_jacobian(vehicle: VehicleConfig, x: np.ndarray, thrust) -> np.ndarray:
    """A = df/dx of the model at ``x`` (24 states) under the thrusts T1..T4."""
    m = vehicle.m
    u1 = sum(thrust) / m
    k1, k2, k3, k4, k5, k6 = vehicle.drag
    ph, th, ps = x[6], x[7], x[8]
    cph, sph, cth, sth, cps, sps = (math.cos(ph), math.sin(ph), math.cos(th), math.sin(th),
                                    math.cos(ps), math.sin(ps))
    A = np.zeros((N, N))
    A[0:3, _V] = np.eye(3)
    A[_V, _V] = -np.diag([k1 / m, k2 / m, k3 / m])
    A[_V, _ANG] = u1 * np.array([
        [-cps * sth * sph + sps * cph, cps * cth * cph, -sps * sth * cph + cps * sph],
        [-sps * sth * sph - cps * cph, sps * cth * cph, cps * sth * cph + sps * sph],
        [-cth * sph, -sth * cph, 0.0]])
    A[_V, _F] = np.eye(3)
    A[_ANG, _RATES] = np.eye(3)
    A[_RATES, _RATES] = -np.diag([vehicle.l * k5 / vehicle.I2, vehicle.l * k4 / vehicle.I1,
                                  k6 / vehicle.I3])
    A[_F, _FR] = np.eye(3)
    return A


def transition(vehicle: VehicleConfig, x: np.ndarray, thrust, dt: float) -> np.ndarray:
    """The step's state transition exp(A dt), to third order, A at the step's midpoint
    attitude (A depends on the state through the attitude only)."""
    mid = x.copy()
    mid[_ANG] += 0.5 * dt * x[_RATES]
    Ad = continuous_jacobian(vehicle, mid, thrust) * dt
    Ad2 = Ad @ Ad
    return np.eye(N) + Ad + Ad2 / 2.0 + Ad2 @ Ad / 6.0


def imu_jacobian(vehicle: VehicleConfig, x: np.ndarray, u1: float) -> np.ndarray:
    """d(gyro, accelerometer)/dx (6 x 24) of the IMU's model at ``x``."""
    H = np.zeros((6, N))
    ph, th = x[6], x[7]
    dph, dth, dps = x[9], x[10], x[11]
    cph, sph, cth, sth = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th)
    # gyro: (dph - dps s_th, dth c_ph + dps s_ph c_th, -dth s_ph + dps c_ph c_th) + b_g
    H[0:3, 6:8] = [[0.0, -dps * cth],
                   [-dth * sph + dps * cph * cth, -dps * sph * sth],
                   [-dth * cph - dps * sph * cth, -dps * cph * sth]]
    H[0:3, _RATES] = [[1.0, 0.0, -sth], [0.0, cph, sph * cth], [0.0, -sph, cph * cth]]
    H[0:3, _BG] = np.eye(3)
    # accelerometer: R^T w + b_a (+ u1 e3 in flight); R = Rz(psi) Ry(theta) Rx(phi)
    rx, ry, rz = rot_x(ph), rot_y(th), rot_z(x[8])
    f = x[_F]
    if resting(vehicle, x[:12], u1, f[2]):
        w = np.array([0.0, 0.0, vehicle.g])
    else:
        k1, k2, k3 = vehicle.drag[:3]
        drag = np.array([k1, k2, k3]) / vehicle.m
        w = f - drag * x[_V]
        rt = body_rotation(ph, th, x[8]).T
        H[3:6, _V] = -rt * drag
        H[3:6, _F] = rt
    H[3:6, 6] = _d_rot_x(ph).T @ ry.T @ rz.T @ w
    H[3:6, 7] = rx.T @ _d_rot_y(th).T @ rz.T @ w
    H[3:6, 8] = rx.T @ ry.T @ _d_rot_z(x[8]).T @ w
    H[3:6, _BA] = np.eye(3)
    return H
