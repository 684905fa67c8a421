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
from typing import TYPE_CHECKING

import numpy as np

from flatnav.config import CameraConfig, TargetConfig, VisionConfig
from flatnav.track_zone import predicted, zone
from flatnav.vision import Detection, Roi

if TYPE_CHECKING:
    from filterpy.kalman import KalmanFilter


def _new_filter() -> KalmanFilter:
    """filterpy's filter with this model's H. Imported at the first track, not with this
    module: filterpy's package brings scipy's statistics (about 0.7 s), which a vision
    service imports after it is alive (``warm`` in services/dataflow.yml)."""
    # The package first: when another thread is importing it (the service's warm import),
    # this waits for the whole package under its lock. `from filterpy.kalman import` alone
    # takes filterpy.kalman's lock and then needs ones that thread holds, while it needs
    # filterpy.kalman's: the two deadlock (a fresh-clone CI run lost vision to it once).
    import filterpy  # noqa: F401
    from filterpy.kalman import KalmanFilter
    kf = KalmanFilter(dim_x=6, dim_z=3)
    kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
    return kf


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


class TargetTracker:
    """Track of one target; feed it every frame that arrives, in time order."""

    def __init__(self, cfg: VisionConfig, camera_cfg: CameraConfig = CameraConfig(),
                 target_cfg: TargetConfig = TargetConfig()):
        self._cfg = cfg
        self._frame_dt = 1.0 / camera_cfg.rate_hz
        self._target_cfg = target_cfg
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
        kf = _new_filter()
        kf.x = np.array([[det.u], [det.v], [det.area], [0.0], [0.0], [0.0]])
        r = self._measurement_noise(det.area)
        # the area's initial rate: up to its own size per second (fast descent)
        kf.P = np.diag([r[0, 0], r[1, 1], r[2, 2], self._cfg.init_speed_px_s ** 2,
                        self._cfg.init_speed_px_s ** 2, det.area ** 2])
        self._kf = kf
        self._t_measured = t
        self._hits = 1
        self.starts += 1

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

        f, q, _, _ = predicted(self._cfg, self._kf.x, self._kf.P, dt)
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
            kf = _new_filter()
            kf.x = np.array(x, float).reshape(6, 1)
            kf.P = np.array(p, float)
            self._kf = kf
            self._hits = self._cfg.confirm_frames   # a checkpointed track counts as confirmed
            self.starts += 1                        # ... and as a new track

    def roi(self, t: float | None = None) -> Roi | None:
        """Zone of interest for the frame at ``t`` (default: one frame period after the last
        step; flatnav/track_zone.py); None when not tracking (search the whole frame) or
        ``t`` is not after it."""
        if self._kf is None:
            return None
        dt = self._frame_dt if t is None else t - self._t
        return zone(self._cfg, self._target_cfg, self._kf.x, self._kf.P, dt)
