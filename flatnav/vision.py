"""Target detector of the paper's section 5 (Fig. 9).

The target is a black robot on light bare terrain:

1. binarization: pixels darker than ``threshold`` are candidate target;
2. morphological opening (erosion then dilation, square kernel) to remove the
   quadrotor's own shadow, whose arms are thin;
3. connected components; the size criterion keeps the blobs whose area is
   within ``area_tolerance`` of the area the target should have at the current
   altitude (nadir camera, flat ground: length * width * (focal / altitude)^2);
4. the centre of gravity of the best candidate: the one closest to the
   prediction when searching a zone of interest (Fig. 10, red rectangle), else
   the one whose area is closest to the expected area.

Additions to the paper, each with its config field:

- the opening kernel grows as the drone descends (``opening_m`` on the ground,
  never less than ``opening_px``): a kernel fixed in pixels that removes the
  shadow at 15 m (arms 0.4 px, body 2 px) leaves it intact at 1 m (arms 6 px,
  body 32 px), and near the end of a descent the shadow falls on the target;
- "proportion" is also read as shape: a blob more elongated than
  ``max_elongation`` (ratio of principal axes) is rejected -- a black band of a
  corrupted frame can have the right area but not the robot's 4:3 proportion;
- a frame darker than ``max_dark_fraction`` overall is corrupted, not a scene:
  no detection;
- a blob touching the border of the frame or of the zone of interest is cut,
  its centroid biased: rejected (the target then reads as missed);
- the opening selects the blob, but its centroid and area include the dark
  pixels within ``opening_px`` of it (the opening shaves the corners of an
  8x6 px target, which costs sub-pixel accuracy);
- a torn frame (the link's line tearing) is refused, reason "torn": the whole-frame
  check of ``flatnav.tear_check`` (``tear_margin``, ``tear_clean_fraction``,
  ``tear_min_excess``), run only when a candidate would be reported.

Pixel convention (OpenCV's, as ``flatnav.sim.render`` samples the image): the
pixel of column i, row j is at (u, v) = (i, j).

Bad input (not a 2-D uint8 array of the camera's size, bad altitude) gives
``detected = False`` with a ``reason``, never an exception.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from flatnav.config import CameraConfig, TargetConfig, VisionConfig
from flatnav.tear_check import is_torn

@dataclass(frozen=True)
class Roi:
    """Zone of interest: centre = predicted target position, half-sizes in px."""
    u: float
    v: float
    half_u: float
    half_v: float


@dataclass(frozen=True)
class Detection:
    """Result of one frame. ``u``, ``v`` (px) and ``area`` (px^2) are None when not detected."""
    detected: bool
    u: float | None = None
    v: float | None = None
    area: float | None = None
    candidates: int = 0   # blobs that passed the size and shape criteria
    score: float = 0.0    # local detector: the winner's score without the distance term
    reason: str = ""      # "ok", "bad_frame", "bad_altitude", "dark_frame", "no_candidate",
    #                       "torn"
    ranked: tuple[tuple[float, float, float], ...] = ()   # local detector: every candidate's
    #                       (u, v, score without the distance term), frame px


def expected_area_px(target_cfg: TargetConfig, camera_cfg: CameraConfig, altitude_m: float) -> float:
    """Image area (px^2) of the target seen from ``altitude_m`` by a nadir camera over flat ground."""
    scale = camera_cfg.focal_px / altitude_m
    return target_cfg.length_m * target_cfg.width_m * scale * scale  # ** would raise on overflow


def opening_kernel_px(cfg: VisionConfig, camera_cfg: CameraConfig, altitude_m: float) -> int:
    """Odd side of the opening kernel at ``altitude_m`` (odd: no half-pixel shift of the blobs),
    at most the frame's smaller side."""
    side = max(float(cfg.opening_px), cfg.opening_m * camera_cfg.focal_px / altitude_m)
    side = min(side, float(min(camera_cfg.width, camera_cfg.height)))
    return 2 * int(side // 2) + 1


def _elongation(component: np.ndarray) -> float:
    """Ratio of the principal axes of a binary blob (1 for a disk or a square)."""
    m = cv2.moments(component, binaryImage=True)
    a, b, c = m["mu20"] / m["m00"], m["mu02"] / m["m00"], m["mu11"] / m["m00"]
    root = math.sqrt(((a - b) / 2.0) ** 2 + c * c)
    lam_max, lam_min = (a + b) / 2.0 + root, (a + b) / 2.0 - root
    # a one-pixel-wide line has lam_min = 0; 1/12 is the variance of one pixel's extent
    return math.sqrt((lam_max + 1.0 / 12.0) / (lam_min + 1.0 / 12.0))


def _window(roi: Roi | None, width: int, height: int) -> tuple[int, int, int, int] | None:
    """Pixel index bounds (c0, r0, c1, r1), end excluded, of the search window; None if empty."""
    if roi is None:
        return 0, 0, width, height
    values = (roi.u, roi.v, roi.half_u, roi.half_v)
    if not all(math.isfinite(x) for x in values) or roi.half_u <= 0.0 or roi.half_v <= 0.0:
        return None
    c0 = max(0, int(math.floor(roi.u - roi.half_u)))
    r0 = max(0, int(math.floor(roi.v - roi.half_v)))
    c1 = min(width, int(math.ceil(roi.u + roi.half_u)))
    r1 = min(height, int(math.ceil(roi.v + roi.half_v)))
    if c1 <= c0 or r1 <= r0:
        return None
    return c0, r0, c1, r1


def search_window(roi: Roi | None, target_cfg: TargetConfig, camera_cfg: CameraConfig,
                  altitude_m: float, area_tolerance: float
                  ) -> tuple[tuple[int, int, int, int], float] | None:
    """The search window's bounds (as :func:`_window`) and the target's expected area there,
    px; None when there is no window or the target cannot fit in it."""
    window = _window(roi, camera_cfg.width, camera_cfg.height)
    if window is None:
        return None
    c0, r0, c1, r1 = window
    expected = expected_area_px(target_cfg, camera_cfg, altitude_m)
    if not math.isfinite(expected) or (1.0 - area_tolerance) * expected > (c1 - c0) * (r1 - r0):
        return None
    return window, expected


def check_inputs(frame, altitude_m, camera_cfg: CameraConfig) -> Detection | None:
    """The refusal of a frame that is not a mono8 array of the camera's size, or of an altitude
    that is not a positive finite number; None when both are usable."""
    if (not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.ndim != 2
            or frame.shape != (camera_cfg.height, camera_cfg.width)):
        return Detection(False, reason="bad_frame")
    if (isinstance(altitude_m, bool) or not isinstance(altitude_m, numbers.Real)
            or not (math.isfinite(altitude_m) and altitude_m > 0.0)):
        return Detection(False, reason="bad_altitude")
    return None


def detect(frame: np.ndarray, altitude_m: float, cfg: VisionConfig, camera_cfg: CameraConfig,
           target_cfg: TargetConfig, roi: Roi | None = None,
           refused: Sequence[tuple[float, float]] = (), refused_px: float = 0.0) -> Detection:
    """Find the target in a grey frame (uint8, height x width of ``camera_cfg``).

    With ``roi`` only that zone is searched and the candidate closest to its
    centre wins; without, the whole frame and the area closest to the expected. A blob
    within ``refused_px`` of a ``refused`` place (u, v) is no candidate: the pipeline found
    something fixed to the camera there (flatnav/vision_pipeline.py).
    """
    bad = check_inputs(frame, altitude_m, camera_cfg)
    if bad is not None:
        return bad
    dark = (frame < cfg.threshold).view(np.uint8)
    if np.count_nonzero(dark) > cfg.max_dark_fraction * dark.size:
        return Detection(False, reason="dark_frame")

    searched = search_window(roi, target_cfg, camera_cfg, altitude_m, cfg.area_tolerance)
    if searched is None:
        return Detection(False, reason="no_candidate")
    (c0, r0, c1, r1), expected = searched
    k = opening_kernel_px(cfg, camera_cfg, altitude_m)
    kernel = np.ones((k, k), np.uint8)
    mask = cv2.morphologyEx(dark[r0:r1, c0:c1], cv2.MORPH_OPEN, kernel)
    _, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    # size criterion, vectorized: a corrupted frame can hold thousands of blobs
    sized = np.flatnonzero(np.abs(stats[1:, cv2.CC_STAT_AREA] - expected)
                           <= cfg.area_tolerance * expected) + 1  # label 0 is the background

    h, w = mask.shape
    best, best_cost, candidates = None, math.inf, 0
    for i in sized:
        left, top, bw, bh, area = (int(s) for s in stats[i])
        if left == 0 or top == 0 or left + bw == w or top + bh == h:
            continue  # cut by the frame or the zone of interest: its centroid is biased
        blob = (labels[top:top + bh, left:left + bw] == i).view(np.uint8)
        if _elongation(blob) > cfg.max_elongation:
            continue
        u, v = c0 + float(centroids[i][0]), r0 + float(centroids[i][1])
        if any(math.hypot(u - ru, v - rv) <= refused_px for ru, rv in refused):
            continue
        candidates += 1
        cost = math.hypot(u - roi.u, v - roi.v) if roi is not None else abs(area - expected)
        if cost < best_cost:
            best, best_cost = i, cost
    if best is None:
        return Detection(False, candidates=0, reason="no_candidate")
    if is_torn(frame, cfg):   # last: its cost only when a detection would go out
        return Detection(False, candidates=candidates, reason="torn")
    restore = np.ones((cfg.opening_px, cfg.opening_px), np.uint8)
    u, v, area = _restored_centroid(dark[r0:r1, c0:c1], labels, stats[best], best, restore)
    return Detection(True, c0 + u, r0 + v, area, candidates=candidates, reason="ok")


def _restored_centroid(dark: np.ndarray, labels: np.ndarray, stat: np.ndarray, label: int,
                       kernel: np.ndarray) -> tuple[float, float, float]:
    """Centroid (u, v in window coordinates) and area of the blob with the dark pixels within
    ``kernel`` of it restored: the opening shaves the target's corners (~7 % of its area at
    15 m), which quantizes the centroid of a small blob. The restoring kernel is the smallest
    opening's, not the altitude's: a wide one would give back a shadow touching the target."""
    pad = kernel.shape[0]
    left, top = max(0, int(stat[0]) - pad), max(0, int(stat[1]) - pad)
    right = min(dark.shape[1], int(stat[0] + stat[2]) + pad)
    bottom = min(dark.shape[0], int(stat[1] + stat[3]) + pad)
    near = cv2.dilate((labels[top:bottom, left:right] == label).view(np.uint8), kernel)
    m = cv2.moments(near & dark[top:bottom, left:right], binaryImage=True)
    return left + m["m10"] / m["m00"], top + m["m01"] / m["m00"], float(m["m00"])
