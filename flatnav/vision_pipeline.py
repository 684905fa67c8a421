"""Per-frame vision processing of section 5: detection in the zone of interest, Kalman
tracking, and the fields of the ``vision/target`` message (docs/conventions.md, topics).

While a track exists the detector searches the zone of interest predicted for
the frame's time (Fig. 10, red rectangle); otherwise the whole frame. The detector is the
paper's (``flatnav.vision``) or the local-contrast one for real ground
(``flatnav.vision_local``), by ``vision.detector``. A detection the Kalman gate refuses goes
out as ``detected: false`` (reason "gated"): the outlier is not published as the target;
so do the detections of a tentative track (``vision.confirm_frames``, reason "tentative").
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from flatnav.config import CameraConfig, TargetConfig, VisionConfig
from flatnav.messages import VisionTarget
from flatnav.tracker import TargetTracker, TrackEstimate
from flatnav.vision import Detection, detect
from flatnav.vision_local import detect_local


class VisionPipeline:
    """One target, one camera. Call :meth:`process` for every frame that arrives, in order."""

    def __init__(self, vision_cfg: VisionConfig, camera_cfg: CameraConfig, target_cfg: TargetConfig):
        self._vision, self._camera, self._target = vision_cfg, camera_cfg, target_cfg
        self.tracker = TargetTracker(vision_cfg, camera_cfg, target_cfg)
        self._detect = detect_local if vision_cfg.detector == "local" else detect
        self._last_search: float | None = None   # time of the last whole-frame search

    def process(self, frame: np.ndarray, t: float, altitude_m: float) -> VisionTarget | None:
        """``vision/target`` fields for the frame taken at ``t`` (s) from ``altitude_m`` (m).

        None when ``t`` is not after the previous frame's (out of order, or not a
        number): the frame is ignored and nothing should be published.
        """
        if not isinstance(t, numbers.Real) or not math.isfinite(t):
            return None
        roi = self.tracker.roi(t)
        if self.tracker.tracking and roi is None:
            return None  # t is not after the last frame
        detection = self._detect(frame, altitude_m, self._vision, self._camera, self._target, roi)
        if roi is not None and self._reacquire_due(t):
            detection = self._reacquire(frame, altitude_m, detection, roi)
        estimate = self.tracker.step(t, detection)
        if estimate.gated or not estimate.confirmed:   # an outlier, or not confirmed yet
            detection = Detection(False, candidates=detection.candidates,
                                  reason="gated" if estimate.gated else "tentative")
        return _message(t, detection, estimate) if estimate.valid else None

    def _reacquire_due(self, t: float) -> bool:
        every = self._vision.reacquire_s
        if every is None or self._detect is not detect_local:
            return False
        if self._last_search is None or t - self._last_search >= every:
            self._last_search = t
            return True
        return False

    def _reacquire(self, frame: np.ndarray, altitude_m: float, detection: Detection,
                   roi) -> Detection:
        """A whole-frame search while tracking: a better blob outside the zone of interest
        (the robot, while the track holds the drone's shadow) replaces the track."""
        wide = detect_local(frame, altitude_m, self._vision, self._camera, self._target)
        outside = wide.detected and (abs(wide.u - roi.u) > roi.half_u
                                     or abs(wide.v - roi.v) > roi.half_v)
        if outside and (not detection.detected or wide.score < detection.score):
            self.tracker.reset()
            return wide
        return detection

    def predict_only(self, t: float) -> VisionTarget | None:
        """Fields for a frame known to be lost at ``t``: no detection, the Kalman prediction."""
        if not isinstance(t, numbers.Real) or not math.isfinite(t):
            return None
        estimate = self.tracker.step(t, None)
        return _message(t, Detection(False), estimate) if estimate.valid else None


def _message(t: float, detection: Detection, estimate: TrackEstimate) -> VisionTarget:
    return VisionTarget(t=float(t), detected=detection.detected, u=detection.u, v=detection.v,
                        area=detection.area, est_u=estimate.est_u, est_v=estimate.est_v,
                        est_area=estimate.est_area)
