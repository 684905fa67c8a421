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
and the next track is acquired by the same rules as the first.

A track must also stay on the ground while the vehicle climbs (``vision.max_climb_slip_px``,
both detectors; 0: no check): a point of the ground moves toward the principal point as
1 / altitude, and a blob fixed to the camera does not. Against a climb reference at most
``CLIMB_WINDOW_S`` old (the vehicle's own drift moves the ground too), a detection farther
than ``max_climb_slip_px`` from where the altitude's change puts the reference's ground point
drops the track, once that change moves the point more than ``max_climb_slip_px`` (before,
nothing can be told). Only a climb is judged: a descent flies onto the target, its drift
moving the ground as much as the zoom does. This is what catches the drone's own shadow,
which sits at one place in the image at every altitude, before the mission's search: on
photographed ground it outscores the robot for the paper's global threshold, and in the
search's hover nothing else tells it from a target (docs/vision.md).

With the local detector a track must move with the ground as well (``vision.max_ground_slip_px``;
0: no check): the target is static (``TargetConfig`` has no motion), so its image motion since it
was first seen is the ground's. The ground's shift since that first frame is measured by phase
correlation of the two frames (halved, ``cv2.phaseCorrelate``; a peak under ``MIN_RESPONSE``,
two frames with no ground in common, measures nothing) on every second accepted detection of
a track (``CHECK_EVERY``); when that shift puts the blob's first position farther than
``max_ground_slip_px`` from the detection, the shift is refined into a rotation and a shift of
the ground (``cv2.findTransformECC``, Euclidean) before the blob is judged: the vehicle's yaw
turns the image (the unicycle turns up to 90 degrees along its path), and under the turn a
translation alone made the target slip, dropped it and refused its place for the rest of the
flight (docs/vision.md, 2026-12-25, session 5). A zoom is no shift: once the altitude has
changed by more than ``MAX_ZOOM`` of the reference's, the reference is taken again from the
current frame (measured across the climb's zoom, the robot slipped 2 px within a few frames
and was dropped). A new
track found within ``RESUME_PX`` of where an earlier one was last seen, less than ``RESUME_S``
before, is the same blob found again: it continues that track's references (tentative tracks
on one blob, each ended by a miss, would otherwise each start afresh and never slip far
enough), and is checked at once. A track whose detection lies farther than
``max_ground_slip_px`` from its first position moved by the shift is dropped. Past
``REANCHOR_PX`` of shift the current frame becomes the reference. This catches a blob fixed to
the camera in a hover with drift; it is caught only once the vehicle has drifted
``max_ground_slip_px`` against the ground since the blob was first seen: until then, a
confirmed one goes out. A moving target would be dropped as well.

A dropped track (reason "slipping", :attr:`VisionPipeline.slipped_total`) has its place in the
image refused to the next acquisitions, within ``CAMERA_FIXED_PX``, for the pipeline's life:
the paper's detector takes the best other candidate, the local one's detection there goes out
as none (reason "camera_fixed").

The frame's reason (:attr:`VisionPipeline.reason`: the detector's "ok", "ambiguous",
"no_candidate", "torn", ..., or the pipeline's "gated", "tentative", "lost", "slipping",
"camera_fixed") stays off the bus message, whose fields are the paper's.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import cv2
import numpy as np

from flatnav.config import CameraConfig, TargetConfig, VisionConfig
from flatnav.messages import VisionTarget
from flatnav.tracker import TargetTracker, TrackEstimate
from flatnav.vision import Detection, detect
from flatnav.vision_evidence import CandidateEvidence
from flatnav.vision_local import detect_local


GROUND_SCALE = 2          # the ground's shift is measured on the frame halved (0.2 ms)
MIN_RESPONSE = 0.4        # a weaker peak: no ground in common, no measurement (the tuning
#                           sequences' frames: 0.54 and up; unrelated random grounds: 0.03-0.3)
REANCHOR_PX = 40.0        # past this shift the track's first frame is replaced by the current
CAMERA_FIXED_PX = 20.0    # a refused place: the +-3 deg rocking moves it +-10 px each way
MAX_CAMERA_FIXED = 8      # places remembered (the oldest forgotten)
ECC_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-4)
CHECK_EVERY = 2           # the shift is measured on every second detection of a track (cost)
RESUME_PX = 6.0           # a new track this close to where an earlier one was last seen
RESUME_S = 1.0            # ... within this time continues its ground reference
CLIMB_WINDOW_S = 1.0      # the climb check's reference is renewed after this (drift)
MAX_ZOOM = 0.01           # an altitude change past this share moves a point 150 px off the
#                           centre by 1.5 px: the ground's shift is then measured afresh
MAX_ANCHORS = 8           # ground references kept (the oldest forgotten)


class GroundShift:
    """Image shift (px, full frame) of the ground between a reference frame and later ones."""

    def __init__(self, frame: np.ndarray):
        self._ref = self._small(frame)
        h, w = self._ref.shape
        self._window = cv2.createHanningWindow((w, h), cv2.CV_32F)

    @staticmethod
    def _small(frame: np.ndarray) -> np.ndarray:
        h, w = frame.shape
        return cv2.resize(frame, (w // GROUND_SCALE, h // GROUND_SCALE),
                          interpolation=cv2.INTER_AREA).astype(np.float32)

    def where(self, frame: np.ndarray, u: float, v: float,
              near: tuple[float, float, float]) -> tuple[float, float] | None:
        """Where the ground point at (u, v) of the reference frame is in ``frame`` (px); None
        when the correlation is too weak to say (no ground in common). The ground's shift
        first (phase correlation); when that puts the point farther than ``near`` allows
        (``(x, y, tolerance)``: the detection and the slip allowed), the shift refined into a
        rotation and a shift (ECC, Euclidean), as the vehicle's yaw turns the image: a
        translation alone made the target slip under the unicycle's turn."""
        cur = self._small(frame)
        (du, dv), response = cv2.phaseCorrelate(self._ref, cur, self._window)
        if not response >= MIN_RESPONSE:
            return None
        shifted = u + GROUND_SCALE * du, v + GROUND_SCALE * dv
        x, y, tolerance = near
        if math.hypot(x - shifted[0], y - shifted[1]) <= tolerance:
            return shifted
        warp = np.array([[1.0, 0.0, du], [0.0, 1.0, dv]], np.float32)
        try:
            _, warp = cv2.findTransformECC(self._ref, cur, warp, cv2.MOTION_EUCLIDEAN,
                                           ECC_CRITERIA, None, 3)
        except cv2.error:   # did not converge: the shift stands
            return shifted
        pu, pv = warp @ np.array([u / GROUND_SCALE, v / GROUND_SCALE, 1.0])
        return GROUND_SCALE * float(pu), GROUND_SCALE * float(pv)


@dataclass
class _Anchor:
    """A blob's references: the ground's (the frame it was first seen in, None when the
    ground's shift is not measured; where, and from which altitude) and the climb's (where,
    when and from which altitude, at most ``CLIMB_WINDOW_S`` ago); and where it was last."""
    track: int               # TargetTracker.starts of the track it belongs to
    ground: GroundShift | None
    u0: float
    v0: float
    h0: float                # m
    last_t: float
    count: int = 0           # detections since
    last_u: float = math.nan
    last_v: float = math.nan
    climb: tuple[float, float, float, float] | None = None   # (u, v, altitude m, t)

    def __post_init__(self):
        self.last_u, self.last_v = self.u0, self.v0
        if self.climb is None:
            self.climb = (self.u0, self.v0, self.h0, self.last_t)


class VisionPipeline:
    """One target, one camera. Call :meth:`process` for every frame that arrives, in order."""

    def __init__(self, vision_cfg: VisionConfig, camera_cfg: CameraConfig, target_cfg: TargetConfig):
        self._vision, self._camera, self._target = vision_cfg, camera_cfg, target_cfg
        self.tracker = TargetTracker(vision_cfg, camera_cfg, target_cfg)
        self._local = vision_cfg.detector == "local"
        self.reason = ""        # why this frame's detection is what it is (module docstring)
        self.lost_total = 0     # tracks dropped after too many misses
        self.slipped_total = 0  # tracks dropped for not moving with the ground
        self.slip = math.nan    # the last slip measured (px; module docstring)
        self.camera_fixed: list[tuple[float, float]] = []   # places refused (module docstring)
        self._slip = vision_cfg.max_ground_slip_px if self._local else 0.0
        self._climb = vision_cfg.max_climb_slip_px
        self._anchors: list[_Anchor] = []   # ground references of the blobs tracked lately
        self._evidence = CandidateEvidence(vision_cfg.evidence_frames, vision_cfg.max_score)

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
        if self._local:
            detection = self._detect_local(frame, altitude_m, roi)
        else:   # the places found fixed to the camera are no candidates
            detection = detect(frame, altitude_m, self._vision, self._camera, self._target, roi,
                               () if self.tracker.tracking else self.camera_fixed,
                               CAMERA_FIXED_PX)
        if self._local and detection.detected and not self.tracker.tracking and any(
                math.hypot(detection.u - u, detection.v - v) <= CAMERA_FIXED_PX
                for u, v in self.camera_fixed):
            detection = Detection(False, candidates=detection.candidates, reason="camera_fixed")
        estimate = self._step(t, detection)
        if ((self._slip or self._climb) and detection.detected and estimate.tracking
                and not estimate.gated):
            estimate, detection = self._ground_check(frame, t, altitude_m, detection, estimate)
        if estimate.gated or not estimate.confirmed:   # an outlier, or not confirmed yet
            detection = Detection(False, candidates=detection.candidates,
                                  reason="gated" if estimate.gated else "tentative")
        if self.reason != "lost":
            self.reason = detection.reason
        return _message(t, detection, estimate) if estimate.valid else None

    def _detect_local(self, frame: np.ndarray, altitude_m: float, roi) -> Detection:
        """The local detector: in the zone of interest once a track is confirmed, else on the
        whole frame with the evidence of the searches before (flatnav/vision_evidence.py)."""
        if self.tracker.confirmed:
            self._evidence.clear()
            return detect_local(frame, altitude_m, self._vision, self._camera, self._target, roi)
        detection = detect_local(frame, altitude_m, self._vision, self._camera, self._target,
                                 None, self._evidence.score)
        if detection.reason in ("ok", "ambiguous", "no_candidate"):   # not a frame refused
            self._evidence.update(detection.ranked)
        return detection

    def _ground_check(self, frame: np.ndarray, t: float, altitude_m: float,
                      detection: Detection, estimate: TrackEstimate
                      ) -> tuple[TrackEstimate, Detection]:
        """The track's detection against the altitude's change and the ground's shift since
        the blob was first seen (module docstring): the track dropped when it slipped."""
        track, u, v = self.tracker.starts, detection.u, detection.v
        current = [a for a in self._anchors if a.track == track]
        check = True
        if current:
            a = current[0]
            a.count += 1
            check = a.count % CHECK_EVERY == 0
        else:   # a new track: a blob seen before (the nearest), or a new one
            seen = [a for a in self._anchors if t - a.last_t <= RESUME_S
                    and math.hypot(u - a.last_u, v - a.last_v) <= RESUME_PX]
            if not seen:
                self._remember(self._anchor(track, frame, u, v, t, altitude_m))
                return estimate, detection
            a = min(seen, key=lambda a: math.hypot(u - a.last_u, v - a.last_v))
            a.track = track
        a.last_u, a.last_v, a.last_t = u, v, t
        if self._climb and self._climb_slip(a, t, u, v, altitude_m) > self._climb:
            return self._drop(a, t, detection)
        if a.ground is not None and abs(altitude_m / a.h0 - 1.0) > MAX_ZOOM:
            # a zoom is no shift: the ground's reference is taken again at this altitude
            self._anchors.remove(a)
            self._remember(self._anchor(track, frame, u, v, t, altitude_m, a))
            return estimate, detection
        moved = (a.ground.where(frame, a.u0, a.v0, (u, v, self._slip))
                 if check and a.ground is not None else None)
        if moved is None:
            return estimate, detection
        self.slip = math.hypot(u - moved[0], v - moved[1])
        if self.slip > self._slip:
            return self._drop(a, t, detection)
        if math.hypot(moved[0] - a.u0, moved[1] - a.v0) > REANCHOR_PX:
            self._anchors.remove(a)
            self._remember(self._anchor(track, frame, u, v, t, altitude_m, a))
        return estimate, detection

    def _anchor(self, track: int, frame: np.ndarray, u: float, v: float, t: float,
                altitude_m: float, before: _Anchor | None = None) -> _Anchor:
        """A blob's references from this frame; ``before``'s climb reference kept."""
        return _Anchor(track, GroundShift(frame) if self._slip else None, u, v, altitude_m, t,
                       climb=before.climb if before is not None else None)

    def _climb_slip(self, a: _Anchor, t: float, u: float, v: float, altitude_m: float
                    ) -> float:
        """How far (px) the detection lies from where the altitude's change since the climb
        reference puts a point of the ground (its offset from the principal point scales as
        1 / altitude); 0 while that change moves it too little to tell. The reference is at
        most ``CLIMB_WINDOW_S`` old, as the vehicle's own drift moves the ground too."""
        u1, v1, h1, t1 = a.climb
        if t - t1 > CLIMB_WINDOW_S:
            a.climb = (u, v, altitude_m, t)
            return 0.0
        if not altitude_m > h1:   # climbing only: a descent flies onto the target, its
            return 0.0            # drift moving the ground as much as the zoom does
        k = h1 / altitude_m
        pu = self._camera.cu + (u1 - self._camera.cu) * k
        pv = self._camera.cv + (v1 - self._camera.cv) * k
        if not math.hypot(pu - u1, pv - v1) > self._climb:
            return 0.0
        self.slip = math.hypot(u - pu, v - pv)
        return self.slip

    def _drop(self, a: _Anchor, t: float, detection: Detection
              ) -> tuple[TrackEstimate, Detection]:
        """The track slipped: dropped, its place in the image refused to the next ones."""
        self.tracker.reset()
        self._anchors.remove(a)
        self.slipped_total += 1
        self.camera_fixed = [*self.camera_fixed, (a.last_u, a.last_v)][-MAX_CAMERA_FIXED:]
        return (TrackEstimate(t, True, False),
                Detection(False, candidates=detection.candidates, reason="slipping"))

    def _remember(self, anchor: _Anchor) -> None:
        self._anchors = [a for a in self._anchors
                         if anchor.last_t - a.last_t <= RESUME_S][-(MAX_ANCHORS - 1):] + [anchor]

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
