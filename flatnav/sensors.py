"""The emulated sensors and their measurement models, shared by the simulator
(which adds noise and bias) and the estimator (which inverts them).

Gyro: body angular rates of the ZYX Euler angles of eq. 1 (R = Rz(psi) Ry(theta) Rx(phi)),

    p = phi' - psi' sin theta
    q = theta' cos phi + psi' sin phi cos theta
    r = -theta' sin phi + psi' cos phi cos theta

Accelerometer: the specific force in body axes, R^T (a - g_w): with eq. 1's translational
part, u1 e3 + R^T (F/m - D v / m) (thrust along body z, the external force F, the drag
D = diag(K1, K2, K3)); resting on the ground it reads R^T (0, 0, g).

Altimeter: z plus white noise (barometer-like, relative to the take-off point).

Pure: each sample's noise comes from (seed, tag, sample index); the biases from (seed, tag),
drawn once per flight, so a resumed simulation gives the same samples.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from flatnav.camera import body_rotation
from flatnav.config import Config, VehicleConfig
from flatnav.messages import Altimeter, ImuSample

_IMU_TAG, _ALT_TAG, _BIAS_TAG = 0x1A0, 0x1A1, 0x1A2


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


class SensorModel:
    """The simulator's IMU and altimeter: which samples a step reaches, and their values."""

    def __init__(self, cfg: Config):
        self.cfg, self.sc = cfg, cfg.sensors
        rng = np.random.default_rng([cfg.sim.seed, _BIAS_TAG])
        self.gyro_bias = rng.normal(0.0, self.sc.gyro_bias_std, 3)
        self.accel_bias = rng.normal(0.0, self.sc.accel_bias_std, 3)

    @property
    def enabled(self) -> bool:
        return self.sc.imu or self.sc.altimeter

    @staticmethod
    def _index(rate_hz: float, t: float) -> int | None:
        """The sample index whose time is t (to the microsecond), else None."""
        k = round(t * rate_hz)
        return k if abs(k / rate_hz - t) < 1e-6 else None

    def samples(self, t: float, s: Sequence[float], thrusts: Sequence[float],
                force_n: Sequence[float]) -> list[ImuSample | Altimeter]:
        """The samples due at physics time ``t`` (state ``s``, thrusts and world force held)."""
        out: list[ImuSample | Altimeter] = []
        seed = self.cfg.sim.seed
        if self.sc.imu and (k := self._index(self.sc.imu_rate_hz, t)) is not None:
            rng = np.random.default_rng([seed, _IMU_TAG, k])
            v = self.cfg.vehicle
            u1 = sum(thrusts) / v.m
            gyro = np.array(body_rates(s[6], s[7], s[9:12])) + self.gyro_bias
            accel = specific_force(v, s, u1, [f / v.m for f in force_n]) + self.accel_bias
            gyro += rng.normal(0.0, self.sc.gyro_noise_std, 3)
            accel += rng.normal(0.0, self.sc.accel_noise_std, 3)
            out.append(ImuSample(t=t, gyro=gyro.tolist(), accel=accel.tolist()))
        if self.sc.altimeter and (k := self._index(self.sc.altimeter_rate_hz, t)) is not None:
            rng = np.random.default_rng([seed, _ALT_TAG, k])
            noise = rng.normal(0.0, self.sc.altimeter_noise_std)
            z = s[2] + noise
            for g in self.cfg.faults.sensor_glitches:
                if g.start_s <= t < g.start_s + g.duration_s:
                    z += g.offset_m
            out.append(Altimeter(t=t, z=float(z)))
        return out
