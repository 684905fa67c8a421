"""The tracker's motion model and zone of interest, without the filter (paper section 5,
Fig. 10): what :class:`flatnav.tracker.TargetTracker` predicts with, and what a viewer of
its ``vision/track`` messages draws (services/foxglove/convert.py) without importing
filterpy (and scipy behind it): a recorder or a live view starts faster.

State [u, v, area, du, dv, darea] (flatnav/tracker.py gives the model's choices): F and Q
of the time between frames, the prediction of (x, P) over it, and the zone: centred on the
predicted position, the target's extent plus ``gate_sigma`` times the innovation std.
"""

from __future__ import annotations

import math

import numpy as np

from flatnav.config import TargetConfig, VisionConfig
from flatnav.vision import Roi


def transition(dt: float) -> np.ndarray:
    f = np.eye(6)
    f[0:3, 3:6] = dt * np.eye(3)
    return f


def process_noise(dt: float, q_u: float, q_area: float) -> np.ndarray:
    """Discretized continuous white-noise acceleration, per axis
    [[dt^3/3, dt^2/2], [dt^2/2, dt]]."""
    q = np.zeros((6, 6))
    for axis, intensity in ((0, q_u), (1, q_u), (2, q_area)):
        q[axis, axis] = intensity * dt ** 3 / 3.0
        q[axis, axis + 3] = q[axis + 3, axis] = intensity * dt ** 2 / 2.0
        q[axis + 3, axis + 3] = intensity * dt
    return q


def predicted(cfg: VisionConfig, x: np.ndarray, p: np.ndarray,
              dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(F, Q, x, P) ``dt`` after the state (x: 6x1, P: 6x6); the area's process noise
    scales with the area squared."""
    q_area = cfg.area_process_noise * max(float(x[2, 0]), 1.0) ** 2
    f, q = transition(dt), process_noise(dt, cfg.process_noise, q_area)
    return f, q, f @ x, f @ p @ f.T + q


def radius_per_sqrt_area(target: TargetConfig) -> float:
    """The target's half-diagonal over the square root of its area: its image radius from
    its image area."""
    return (0.5 * math.hypot(target.length_m, target.width_m)
            / math.sqrt(target.length_m * target.width_m))


def zone(cfg: VisionConfig, target: TargetConfig, x: np.ndarray, p: np.ndarray,
         dt: float) -> Roi | None:
    """The zone of interest ``dt`` after the state (x, P); None unless ``dt`` is finite
    and positive."""
    if not math.isfinite(dt) or dt <= 0.0:
        return None
    _, _, x, p = predicted(cfg, x, p, dt)
    sigma2 = cfg.measurement_noise_px ** 2
    extent = radius_per_sqrt_area(target) * math.sqrt(max(float(x[2, 0]), 0.0))
    half_u = extent + cfg.gate_sigma * math.sqrt(p[0, 0] + sigma2)
    half_v = extent + cfg.gate_sigma * math.sqrt(p[1, 1] + sigma2)
    return Roi(float(x[0, 0]), float(x[1, 0]), max(half_u, cfg.roi_half_px),
               max(half_v, cfg.roi_half_px))
