"""Vehicle state and reference sample shared by the simulator, the controller and the planner.

Angles and rates are those of eq. 1: ``roll`` = phi, ``pitch`` = theta,
``yaw`` = psi (ZYX Euler, world z up) and their time derivatives (the model of
eq. 1 drives the Euler angles' second derivatives directly).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import msgspec
import numpy as np


class VehicleState(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Also the ``sim/state`` message (flatnav/messages.py): one field list, no conversion.
    SI units: m, m/s, rad, rad/s; ``t`` sim seconds."""
    t: float
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    roll: float
    pitch: float
    yaw: float
    roll_rate: float
    pitch_rate: float
    yaw_rate: float

    def time_s(self) -> float:
        return self.t

    def values(self) -> tuple[float, ...]:
        """(x, y, z, vx, vy, vz, roll, pitch, yaw, roll_rate, pitch_rate, yaw_rate)."""
        return (self.x, self.y, self.z, self.vx, self.vy, self.vz, self.roll, self.pitch,
                self.yaw, self.roll_rate, self.pitch_rate, self.yaw_rate)

    def is_finite(self) -> bool:
        return math.isfinite(self.t) and all(map(math.isfinite, self.values()))

    def vector(self) -> np.ndarray:
        """The values() as an array."""
        return np.array(self.values(), float)

    @classmethod
    def at_rest(cls, t: float, x: float, y: float, z: float, yaw: float = 0.0) -> "VehicleState":
        """Level, still, at (x, y, z) heading ``yaw``."""
        return cls(t, x, y, z, 0.0, 0.0, 0.0, 0.0, 0.0, yaw, 0.0, 0.0, 0.0)

    @classmethod
    def from_vector(cls, t: float, s) -> "VehicleState":
        return cls(float(t), *(float(v) for v in s))

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return cls.__struct_fields__


@dataclass(frozen=True)
class ReferenceSample:
    """Flat outputs of eq. 27 and their derivatives at one instant.

    ``x[k]``, ``y[k]``, ``z[k]`` are the k-th time derivatives (k = 0..4: eq. 30 needs
    x_d^(4)); ``yaw[k]`` for k = 0..2 (eq. 34, third line).
    """
    t: float
    x: tuple[float, float, float, float, float]
    y: tuple[float, float, float, float, float]
    z: tuple[float, float, float, float, float]
    yaw: tuple[float, float, float]

    @classmethod
    def hover(cls, t: float, x: float, y: float, z: float, yaw: float) -> "ReferenceSample":
        return cls(t, (x, 0.0, 0.0, 0.0, 0.0), (y, 0.0, 0.0, 0.0, 0.0),
                   (z, 0.0, 0.0, 0.0, 0.0), (yaw, 0.0, 0.0))
