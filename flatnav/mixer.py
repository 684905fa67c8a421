"""Rotor thrusts <-> inputs (u1..u4): eq. 2 and its inverse, eq. 41.

    u1 = (T1 + T2 + T3 + T4) / m
    u2 = l (-T1 - T2 + T3 + T4) / I1
    u3 = l (-T1 + T2 + T3 - T4) / I2
    u4 = C (T1 - T2 + T3 - T4) / I3                                    (eq. 2)

With the Phantom's parameters the inverse reproduces the matrix of eq. 41.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from flatnav.config import VehicleConfig


def allocation_matrix(vehicle: VehicleConfig) -> np.ndarray:
    """M with u = M T (eq. 2)."""
    m, l, c = vehicle.m, vehicle.l, vehicle.C
    return np.array([
        [1 / m, 1 / m, 1 / m, 1 / m],
        [-l / vehicle.I1, -l / vehicle.I1, l / vehicle.I1, l / vehicle.I1],
        [-l / vehicle.I2, l / vehicle.I2, l / vehicle.I2, -l / vehicle.I2],
        [c / vehicle.I3, -c / vehicle.I3, c / vehicle.I3, -c / vehicle.I3],
    ])


@lru_cache(maxsize=8)   # VehicleConfig is frozen: one inverse per vehicle, not per command
def mixer_matrix(vehicle: VehicleConfig) -> np.ndarray:
    """M^-1 with T = M^-1 u (eq. 41)."""
    m = np.linalg.inv(allocation_matrix(vehicle))
    m.flags.writeable = False
    return m


def inputs_from_thrusts(vehicle: VehicleConfig, thrusts) -> np.ndarray:
    return allocation_matrix(vehicle) @ np.asarray(thrusts, float)


def thrusts_from_inputs(vehicle: VehicleConfig, u) -> tuple[tuple[float, ...], bool]:
    """Thrusts for inputs u, clipped to [0, thrust_max_n]; True when clipping was needed.

    The product is numpy's (its rounding is the reference: ``ndarray.dot`` runs the same
    matrix-vector kernel as ``@``, without the array conversion); the clip of four
    numbers is plain floats (np.clip on a 4-vector costs more than the control law's
    arithmetic)."""
    raw = mixer_matrix(vehicle).dot(u).tolist()
    top = vehicle.thrust_max_n
    clipped = tuple(min(max(v, 0.0), top) for v in raw)
    return clipped, any(abs(c - r) > 1e-12 for c, r in zip(clipped, raw))
