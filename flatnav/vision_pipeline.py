"""Per-frame vision processing of section 5: detection in the zone of interest, Kalman
tracking, and the fields of the ``vision/target`` message (docs/conventions.md, topics).

While a track exists the detector searches the zone of interest predicted for
the frame's time (Fig. 10, red rectangle); otherwise the whole frame. The detector is the
paper's (``flatnav.vision``) or the local-contrast one for real ground
(``flatnav.vision_local``), by ``vision.detector``. A detection the Kalman gate refuses goes
out as ``detected: false`` (reason "gated"): the outlier is not published as the target and
never replaces a confirmed track; so do the detections of a tentative track
(``vision.confirm_frames``, reason "tentative"); with the local detector a tentative track
is confirmed by whole-frame searches, not its zone of interest. A track dropped after
``vision.lost_after_frames`` misses is reported (reason "lost", :attr:`VisionPipeline.lost_total`)
and the next track is acquired by the same rules as the first. The frame's reason
(:attr:`VisionPipeline.reason`: the detector's "ok", "ambiguous", "no_candidate", "torn", ...,
or the pipeline's "gated", "tentative", "lost") stays off the bus message, whose fields are
the paper's.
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
        self.reason = ""        # why this frame's detection is what it is (module docstring)
        self.lost_total = 0     # tracks dropped after too many misses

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
        # a tentative track is confirmed by whole-frame searches (the paper's detector keeps its
        # zone of interest): each must find it again and no rival too close to call
        search = None if self._detect is detect_local and not self.tracker.confirmed else roi
        detection = self._detect(frame, altitude_m, self._vision, self._camera, self._target,
                                 search)
        estimate = self._step(t, detection)
        if estimate.gated or not estimate.confirmed:   # an outlier, or not confirmed yet
            detection = Detection(False, candidates=detection.candidates,
                                  reason="gated" if estimate.gated else "tentative")
        if self.reason != "lost":
            self.reason = detection.reason
        return _message(t, detection, estimate) if estimate.valid else None

    def _step(self, t: float, detection: Detection | None) -> TrackEstimate:
        was_tracking = self.tracker.tracking
        estimate = self.tracker.step(t, detection)
        lost = was_tracking and estimate.valid and not estimate.tracking and estimate.misses > 0
        self.lost_total += lost
        self.reason = "lost" if lost else ""
        return estimate

    def predict_only(self, t: float) -> VisionTarget | None:
        """Fields for a frame known to be lost at ``t``: no detection, the Kalman prediction."""
        if not isinstance(t, numbers.Real) or not math.isfinite(t):
            return None
        estimate = self._step(t, None)
        self.reason = self.reason or "frame_lost"
        return _message(t, Detection(False), estimate) if estimate.valid else None


def _message(t: float, detection: Detection, estimate: TrackEstimate) -> VisionTarget:
    return VisionTarget(t=float(t), detected=detection.detected, u=detection.u, v=detection.v,
                        area=detection.area, est_u=estimate.est_u, est_v=estimate.est_v,
                        est_area=estimate.est_area)
