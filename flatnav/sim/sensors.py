"""The emulated IMU and barometer of the simulated world: which samples a physics step
reaches, and their values, from the measurement models of flatnav/sensors.py plus noise and
bias.

Pure: each sample's noise comes from (seed, tag, sample index); the biases from (seed, tag),
drawn once per flight, so a resumed simulation gives the same samples.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from flatnav.config import Config
from flatnav.messages import Altimeter, ImuSample
from flatnav.sensors import body_rates, specific_force

_IMU_TAG, _ALT_TAG, _BIAS_TAG = 0x1A0, 0x1A1, 0x1A2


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
