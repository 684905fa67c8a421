"""Kalman filter on the target's image position and size (paper section 5, Fig. 10).

State [u, v, area, du, dv, darea], constant velocity driven by white
acceleration; measurement [u, v, area] from :func:`flatnav.vision.detect`.
The paper gives no model; these choices are ours:

- frames are dropped, so F and Q are built from the time between frames
  (continuous white-noise acceleration, ``process_noise`` px^2/s^3 for u and v,
  ``area_process_noise * area^2`` for the area, which scales with 1/altitude^2);
- the area measurement noise is proportional to the area (``area_noise_frac``);
- the gate is the Mahalanobis distance of the *position* innovation only: the
  detector's size criterion already bounds the area, and a fast descent
  changes the area faster than a constant-rate model follows, which must not
  cut the track;
- ``misses`` counts frame periods (camera rate) since the last accepted
  measurement, so frames that never arrive count as well; after
  ``lost_after_frames`` of them the track is lost and the next detection
  starts a new one;
- a new track is tentative until ``confirm_frames`` detections agree: a miss ends it and a
  gated detection replaces it (a first detection on a corrupted frame or on the drone's
  shadow must not hold the zone of interest away from the target); with the default 1 a
  track is confirmed at once (the paper's behaviour); a restored track counts as confirmed;
- the zone of interest for a frame is centred on the prediction at its time,
  and holds the target's extent plus the gate (``gate_sigma`` times the
  innovation std): it grows while frames are missed.

A step whose time is not after the previous one is refused (``valid = False``),
the filter is left untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

from flatnav.config import CameraConfig, TargetConfig, VisionConfig
from flatnav.vision import Detection, Roi


@dataclass(frozen=True)
class TrackEstimate:
    """Tracker output at frame time ``t``; ``est_*`` are None when not tracking or not valid."""
    t: float
    valid: bool                 # False: time not after the last step, step refused
    tracking: bool
    est_u: float | None = None
    est_v: float | None = None
    est_area: float | None = None
    gated: bool = False         # this frame's detection was rejected as an outlier
    misses: int = 0             # frame periods since the last accepted measurement
    confirmed: bool = True      # False while the track is tentative (``confirm_frames``)


def _transition(dt: float) -> np.ndarray:
    f = np.eye(6)
    f[0:3, 3:6] = dt * np.eye(3)
    return f


def _process_noise(dt: float, q_u: float, q_area: float) -> np.ndarray:
    """Discretized continuous white-noise acceleration, per axis [[dt^3/3, dt^2/2], [dt^2/2, dt]]."""
    q = np.zeros((6, 6))
    for axis, intensity in ((0, q_u), (1, q_u), (2, q_area)):
        q[axis, axis] = intensity * dt ** 3 / 3.0
        q[axis, axis + 3] = q[axis + 3, axis] = intensity * dt ** 2 / 2.0
        q[axis + 3, axis + 3] = intensity * dt
    return q


class TargetTracker:
    """Track of one target; feed it every frame that arrives, in time order."""

    def __init__(self, cfg: VisionConfig, camera_cfg: CameraConfig = CameraConfig(),
                 target_cfg: TargetConfig = TargetConfig()):
        self._cfg = cfg
        self._frame_dt = 1.0 / camera_cfg.rate_hz
        # half-diagonal of the target over sqrt(area): its image radius from its image area
        self._radius_per_sqrt_area = (0.5 * math.hypot(target_cfg.length_m, target_cfg.width_m)
                                      / math.sqrt(target_cfg.length_m * target_cfg.width_m))
        self._kf: KalmanFilter | None = None
        self._t: float | None = None          # time of the last accepted step
        self._t_measured: float | None = None  # time of the last accepted measurement
        self.gated_total = 0                  # outliers rejected since construction
        self._hits = 0                        # accepted measurements of the current track
        self.starts = 0                       # tracks started (a new value: a new track)

    @property
    def tracking(self) -> bool:
        return self._kf is not None

    @property
    def confirmed(self) -> bool:
        """A track exists and is no longer tentative (``confirm_frames``)."""
        return self._kf is not None and self._hits >= self._cfg.confirm_frames

    def _measurement_noise(self, area: float) -> np.ndarray:
        sigma = self._cfg.measurement_noise_px
        return np.diag([sigma ** 2, sigma ** 2, (self._cfg.area_noise_frac * max(area, 1.0)) ** 2])

    def _start(self, t: float, det: Detection) -> None:
        kf = KalmanFilter(dim_x=6, dim_z=3)
        kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
        kf.x = np.array([[det.u], [det.v], [det.area], [0.0], [0.0], [0.0]])
        r = self._measurement_noise(det.area)
        # the area's initial rate: up to its own size per second (fast descent)
        kf.P = np.diag([r[0, 0], r[1, 1], r[2, 2], self._cfg.init_speed_px_s ** 2,
                        self._cfg.init_speed_px_s ** 2, det.area ** 2])
        self._kf = kf
        self._t_measured = t
        self._hits = 1
        self.starts += 1

    def _predicted(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(F, Q, x, P) of the prediction ``dt`` after the last step, filter untouched."""
        kf = self._kf
        q_area = self._cfg.area_process_noise * max(float(kf.x[2, 0]), 1.0) ** 2
        f, q = _transition(dt), _process_noise(dt, self._cfg.process_noise, q_area)
        return f, q, f @ kf.x, f @ kf.P @ f.T + q

    def _estimate(self, t: float, gated: bool, misses: int) -> TrackEstimate:
        x = self._kf.x[:, 0]
        return TrackEstimate(t, True, True, float(x[0]), float(x[1]), max(float(x[2]), 0.0),
                             gated, misses, self._hits >= self._cfg.confirm_frames)

    def step(self, t: float, detection: Detection | None) -> TrackEstimate:
        """Advance to frame time ``t`` (s) with this frame's detection (None: nothing detected)."""
        try:
            t = float(t)
        except (TypeError, ValueError):
            return TrackEstimate(math.nan, False, self.tracking)
        if not math.isfinite(t) or (self._t is not None and t <= self._t):
            return TrackEstimate(t, False, self.tracking)
        dt = 0.0 if self._t is None else t - self._t
        self._t = t
        detected = (detection is not None and detection.detected
                    and all(isinstance(x, (int, float)) and math.isfinite(x)
                            for x in (detection.u, detection.v, detection.area)))
        if self._kf is None:
            if not detected:
                return TrackEstimate(t, True, False)
            self._start(t, detection)
            return self._estimate(t, False, 0)
        tentative = self._hits < self._cfg.confirm_frames

        f, q, _, _ = self._predicted(dt)
        self._kf.predict(F=f, Q=q)
        gated = False
        if detected:
            kf = self._kf
            z = np.array([[detection.u], [detection.v], [detection.area]])
            r = self._measurement_noise(float(kf.x[2, 0]))
            innovation = z - kf.H @ kf.x
            s = kf.H @ kf.P @ kf.H.T + r
            d2 = float(innovation[:2, 0] @ np.linalg.solve(s[:2, :2], innovation[:2, 0]))
            if d2 <= self._cfg.gate_sigma ** 2:
                kf.update(z, R=r)
                self._t_measured = t
                self._hits += 1
            elif tentative:   # the tentative track was the wrong blob: start from this one
                self._start(t, detection)
                return self._estimate(t, False, 0)
            else:
                gated = True
                self.gated_total += 1
        if tentative and self._t_measured != t:   # a miss ends a tentative track
            self._kf = None
            return TrackEstimate(t, True, False)
        misses = int(round((t - self._t_measured) / self._frame_dt))
        if misses >= self._cfg.lost_after_frames:
            self._kf = None
            return TrackEstimate(t, True, False, gated=gated, misses=misses)
        return self._estimate(t, gated, misses)

    def reset(self) -> None:
        """Forget the track (the next detection starts a new one)."""
        self._kf = None

    def checkpoint(self) -> tuple:
        """(t, x, P, t_measured, gated_total): with :meth:`restore`, the whole tracker state
        (x and P as lists; None without a track)."""
        kf = self._kf
        return (self._t, None if kf is None else kf.x[:, 0].tolist(),
                None if kf is None else kf.P.tolist(), self._t_measured, self.gated_total)

    def restore(self, t, x, p, t_measured, gated_total) -> None:
        self._t, self._t_measured, self.gated_total = t, t_measured, gated_total
        self._kf = None
        if x is not None:
            kf = KalmanFilter(dim_x=6, dim_z=3)
            kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
            kf.x = np.array(x, float).reshape(6, 1)
            kf.P = np.array(p, float)
            self._kf = kf
            self._hits = self._cfg.confirm_frames   # a checkpointed track counts as confirmed
            self.starts += 1                        # ... and as a new track

    def roi(self, t: float | None = None) -> Roi | None:
        """Zone of interest for the frame at ``t`` (default: one frame period after the last
        step); None when not tracking (search the whole frame) or ``t`` is not after it."""
        if self._kf is None:
            return None
        dt = self._frame_dt if t is None else t - self._t
        if not math.isfinite(dt) or dt <= 0.0:
            return None
        _, _, x, p = self._predicted(dt)
        sigma2 = self._cfg.measurement_noise_px ** 2
        extent = self._radius_per_sqrt_area * math.sqrt(max(float(x[2, 0]), 0.0))
        half_u = extent + self._cfg.gate_sigma * math.sqrt(p[0, 0] + sigma2)
        half_v = extent + self._cfg.gate_sigma * math.sqrt(p[1, 1] + sigma2)
        return Roi(float(x[0, 0]), float(x[1, 0]), max(half_u, self._cfg.roi_half_px),
                   max(half_v, self._cfg.roi_half_px))
