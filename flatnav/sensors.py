"""The sensors' measurement models, shared by the simulated world (flatnav/sim/sensors.py adds
noise and bias) and the estimator (which inverts them).

Gyro: body angular rates of the ZYX Euler angles of eq. 1 (R = Rz(psi) Ry(theta) Rx(phi)),

    p = phi' - psi' sin theta
    q = theta' cos phi + psi' sin phi cos theta
    r = -theta' sin phi + psi' cos phi cos theta

Accelerometer: the specific force in body axes, R^T (a - g_w): with eq. 1's translational
part, u1 e3 + R^T (F/m - D v / m) (thrust along body z, the external force F, the drag
D = diag(K1, K2, K3)); resting on the ground it reads R^T (0, 0, g).

Altimeter: z (barometer-like, relative to the take-off point); the simulated one adds white
noise.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from flatnav.camera import body_rotation
from flatnav.config import VehicleConfig

def body_rates(roll: float, pitch: float, rates: Sequence[float]) -> tuple[float, float, float]:
    """(p, q, r) of the Euler rates (roll_rate, pitch_rate, yaw_rate)."""
    dph, dth, dps = rates
    cf, sf, ct, st = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    return (dph - dps * st, dth * cf + dps * sf * ct, -dth * sf + dps * cf * ct)


def resting(vehicle: VehicleConfig, s: Sequence[float], u1: float, fz: float) -> bool:
    """On the ground and not lifting off (the rest rule of flatnav/dynamics.py)."""
    return s[2] <= 0.0 and s[5] <= 0.0 and u1 + fz - vehicle.g <= 0.0


def specific_force(vehicle: VehicleConfig, s: Sequence[float], u1: float,
                   force_per_mass: Sequence[float]) -> np.ndarray:
    """Accelerometer reading (body, m/s^2) of state ``s`` (12 values) under the collective
    thrust acceleration ``u1`` and the external force per unit mass (world)."""
    r = body_rotation(s[6], s[7], s[8])
    if resting(vehicle, s, u1, force_per_mass[2]):
        return r.T @ np.array([0.0, 0.0, vehicle.g])
    k1, k2, k3 = vehicle.drag[:3]
    m = vehicle.m
    world = np.array([force_per_mass[0] - k1 * s[3] / m, force_per_mass[1] - k2 * s[4] / m,
                      force_per_mass[2] - k3 * s[5] / m])
    return np.array([0.0, 0.0, u1]) + r.T @ world
