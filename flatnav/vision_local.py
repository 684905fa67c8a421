"""Target detector for real ground (``vision.detector = "local"``): the paper's steps of
section 5 (Fig. 9) with a local threshold instead of the global one.

The paper binarizes with one grey level, which holds on light bare soil; on a photographed
ground (grass, gravel, brick: ``flatnav.sim.ground``) the gaps and shadows of the ground are as
dark as the robot. Here:

1. local contrast: the morphological black-hat (closing minus frame) with a square of
   ``blackhat_m`` on the ground (larger than the robot's diagonal), so a pixel counts as
   target when it is at least ``contrast_min`` grey levels darker than the closing of its
   neighbourhood and at most ``dark_ratio`` times it -- the ground's own brightness and
   exposure cancel, and the shallow valleys of the ground's texture do not join the robot;
2. the paper's opening (``flatnav.vision.opening_kernel_px``) against the drone's shadow;
3. connected components and the size criterion at the known altitude (area within
   ``area_tolerance`` of length * width * (focal / altitude)^2), the elongation limit
   (``max_elongation``), and convexity: the pixel count over the count a convex shape with
   the blob's convex hull would have (Pick's theorem: hull area + half its perimeter + 1) must
   be at least ``min_convexity`` -- the robot is a rectangle, while a blob of ground gaps is
   ragged; the sides of its minimum-area rectangle (``cv2.minAreaRect``) each within
   ``side_tolerance`` of the robot's length and width at focal / altitude (a gap of the
   robot's area is longer and thinner); and a dark core: at least ``core_fraction`` of the expected area no brighter than
   ``core_ratio`` times the closing (a ratio: the ground's exposure cancels) -- the drone's
   shadow at 15 m is a 2 px body in a blurred penumbra, as large as the robot at
   ``contrast_min`` but with a core of 8-14 px against the robot's 19-39 (of 36 expected);
   then the surround: the mean of the blob's darkest core_fraction * expected pixels over
   the median of its ring (1 to ``RING_PX`` px out) at most ``max_depth`` (the robot is
   darker than its own surround, whatever the exposure), and at most ``max_ring_dark`` of
   the ring dark too (a blob that is a piece of a dark patch is refused);
4. scoring (lower is more like the robot, each term 1 at its criterion's limit):
   |ln(area / expected)| and the minimum-area rectangle's |ln(side / expected side)|, both
   sides, over ln(1 + ``area_tolerance``); the elongation and the convexity deficit over their
   limits; ``depth_weight`` times the depth over ``max_depth``; the dark ring's share over
   ``max_ring_dark``. The best score above ``max_score``: no detection. Inside a zone of
   interest, plus ``association_weight`` times the distance to the prediction in units of the
   zone's half-size (the Kalman gate in ``flatnav.tracker`` then refuses what is still too
   far, and a refused candidate never replaces the track). The best two closer than
   ``ambiguity_margin``: no detection (reason "ambiguous"): a wrong lock is worse than none.
   Temporal agreement is the pipeline's (``flatnav.vision_pipeline``): a new track is
   confirmed by ``confirm_frames`` whole-frame searches in a row that each find it, within
   the gate, with no rival too close to call; and a track must move with the ground
   (``max_ground_slip_px``): a blob fixed to the camera, the drone's shadow on dark ground,
   is dropped and its place refused;
5. a torn frame is refused (reason "torn"): the whole frame's rows must line up
   (``flatnav.tear_check``, as the paper's detector), and so must the rows across the winner
   (trimmed mean best row shift, :func:`row_stagger`, at most ``max_row_stagger_px``);
6. the centroid of the winner with the contrast pixels within ``opening_px`` restored
   (as in ``flatnav.vision``).

Cost: the black-hat is computed on the search window (plus half a kernel) only: 0.43-0.47 ms
per tracked frame with the Kalman filter (``flatnav_app/bench.py``, ``vision_local_*``),
measured before the surround and rectangle terms of steps 3-4 existed; the whole-frame tear
check adds 0.14-0.19 ms to a frame with a detection to report (``flatnav.tear_check``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import cv2
import numpy as np
from numpy.lib.stride_tricks import as_strided

from flatnav.config import CameraConfig, TargetConfig, VisionConfig
from flatnav.tear_check import is_torn
from flatnav.vision import (Detection, Roi, _elongation, _restored_centroid, check_inputs,
                            opening_kernel_px, search_window)


def blackhat_kernel_px(cfg: VisionConfig, camera_cfg: CameraConfig, altitude_m: float) -> int:
    """Odd side of the black-hat square at ``altitude_m`` (at least 3 px, at most the frame)."""
    side = max(3.0, cfg.blackhat_m * camera_cfg.focal_px / altitude_m)
    side = min(side, float(min(camera_cfg.width, camera_cfg.height)))
    return 2 * int(side // 2) + 1


def convexity(blob: np.ndarray) -> float:
    """Pixel count of a binary blob over the count of the convex digital shape of its hull."""
    pts = cv2.findNonZero(blob)
    count = float(len(pts))
    if count < 3:
        return 1.0
    hull = cv2.convexHull(pts)
    return min(1.0, count / (cv2.contourArea(hull) + 0.5 * cv2.arcLength(hull, True) + 1.0))


RING_PX = 3   # the surround a blob is compared with: 1-3 px out (0.07-0.2 m at 15 m)
STAGGER_SEARCH_PX = 3   # the link's per-line jitter is within +-3 px (flatnav/sim/link_faults.py)
STAGGER_EDGE_ROWS = 2


def row_stagger(frame: np.ndarray, left: int, top: int, width: int, height: int) -> float:
    """Mean |sideways shift| (px) that best aligns each row of a blob's box with the next,
    without the ``STAGGER_EDGE_ROWS`` largest (the rows through the robot's top and bottom
    edges jump when the edges are near horizontal).

    A rectangle's rows line up (shift 0, or 1 along edges at 45 deg): measured on rendered
    photographed ground at 15 m, at most 0.75 px; the rows of a torn frame are shifted one by
    one by the link's jitter (+-3 px each): 1.6 px median, under 0.7 px for 1 % of them."""
    s = STAGGER_SEARCH_PX
    h_img, w_img = frame.shape
    c0, c1 = left - s - 2, left + width + s + 2
    r0, r1 = max(0, top - 1), min(h_img, top + height + 1)
    if c0 < s or c1 > w_img - s or r1 - r0 < STAGGER_EDGE_ROWS + 3:
        return 0.0
    rows = frame[r0:r1].astype(np.int16)
    # shifted[r, c, k] = rows[r, c0 + c + k - s]: every candidate shift at once (a view)
    base = rows[:-1, c0 - s:]
    shifted = as_strided(base, (base.shape[0], c1 - c0, 2 * s + 1),
                         (base.strides[0], base.strides[1], base.strides[1]), writeable=False)
    cost = np.abs(rows[1:, c0:c1, None] - shifted).sum(axis=1)
    shifts = np.sort(np.abs(np.argmin(cost, axis=1) - s))
    return float(shifts[:-STAGGER_EDGE_ROWS].mean())


@dataclass(frozen=True)
class Candidate:
    """A blob that passed the hard criteria, with what it is scored on."""
    label: int
    u: float          # centroid (window coordinates, px)
    v: float
    size: float       # |ln(area / expected)|
    rect: float       # |ln(side / expected side)| of the minimum-area rectangle, both sides
    elongation: float
    convexity: float
    depth: float      # mean grey of the blob's darkest pixels over the median of its ring
    ring: float       # fraction of the ring that is dark too
    own: float        # the score without association: lower is more like the target
    level: int = 0    # index of the contrast level it was found at (0: contrast_min)


def _ring(blob_box: np.ndarray, pad: int) -> tuple[np.ndarray, np.ndarray]:
    """(blob, ring) masks on a box padded by ``pad``: the ring lies 1 to ``pad`` px out."""
    blob = cv2.copyMakeBorder(blob_box, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=0)
    near = cv2.dilate(blob, np.ones((3, 3), np.uint8))
    far = cv2.dilate(blob, np.ones((2 * pad + 1, 2 * pad + 1), np.uint8))
    return blob > 0, (far > 0) & (near == 0)


def score_candidates(grey: np.ndarray, closing: np.ndarray, dark: np.ndarray,
                     labels: np.ndarray, stats: np.ndarray, centroids: np.ndarray,
                     expected: float, sides: tuple[float, float],
                     cfg: VisionConfig) -> list[Candidate]:
    """The blobs of ``labels`` that pass the size, shape, core and isolation criteria, scored
    (module docstring, steps 3-4). ``grey``, ``closing`` and ``dark`` are of the window;
    ``sides`` the robot's expected long and short sides (px)."""
    h, w = labels.shape
    pad = RING_PX
    n_core = max(1, int(math.ceil(cfg.core_fraction * expected)))
    sized = np.flatnonzero(np.abs(stats[1:, cv2.CC_STAT_AREA] - expected)
                           <= cfg.area_tolerance * expected) + 1
    out = []
    for i in sized:
        left, top, bw, bh, area = (int(s) for s in stats[i])
        if left < pad or top < pad or left + bw > w - pad or top + bh > h - pad:
            continue  # cut by (or too close to) the frame or the zone of interest
        box = (slice(top, top + bh), slice(left, left + bw))
        blob = (labels[box] == i).view(np.uint8)
        inside = blob > 0
        values = grey[box][inside]
        core = np.count_nonzero(values <= cfg.core_ratio * closing[box][inside])
        if core < cfg.core_fraction * expected:
            continue  # no dark core: the drone's shadow (penumbra) or a shade of the ground
        elong, conv = _elongation(blob), convexity(blob)
        if elong > cfg.max_elongation or conv < cfg.min_convexity:
            continue
        big = (slice(top - pad, top + bh + pad), slice(left - pad, left + bw + pad))
        _, ring = _ring(blob, pad)
        ring_grey = float(np.median(grey[big][ring]))
        darkest = np.partition(values, min(n_core, values.size) - 1)[:n_core]
        depth = float(darkest.mean()) / max(ring_grey, 1.0)
        ring_dark = float(np.count_nonzero(dark[big][ring])) / max(np.count_nonzero(ring), 1)
        if depth > cfg.max_depth or ring_dark > cfg.max_ring_dark:
            continue  # not darker than its own surround, or part of a dark patch
        (_, _), (ra, rb), _ = cv2.minAreaRect(cv2.findNonZero(blob))
        long_px, short_px = max(ra, rb) + 1.0, min(ra, rb) + 1.0   # pixel centres -> extent
        off_long, off_short = abs(math.log(long_px / sides[0])), abs(math.log(short_px / sides[1]))
        tol = math.log(1.0 + cfg.area_tolerance)
        if max(off_long, off_short) > math.log(1.0 + cfg.side_tolerance):
            continue  # not the robot's rectangle: a gap of its area is longer and thinner
        rect = off_long + off_short
        own = (abs(math.log(area / expected)) / tol + rect / tol
               + (elong - 1.0) / (cfg.max_elongation - 1.0)
               + (1.0 - conv) / max(1.0 - cfg.min_convexity, 1e-6)
               + cfg.depth_weight * depth / cfg.max_depth
               + ring_dark / max(cfg.max_ring_dark, 1e-6))
        out.append(Candidate(int(i), float(centroids[i][0]), float(centroids[i][1]),
                             abs(math.log(area / expected)), rect, elong, conv, depth,
                             ring_dark, own))
    return out


def detect_local(frame: np.ndarray, altitude_m: float, cfg: VisionConfig,
                 camera_cfg: CameraConfig, target_cfg: TargetConfig,
                 roi: Roi | None = None,
                 evidence: Callable[[float, float, float], float] | None = None) -> Detection:
    """As :func:`flatnav.vision.detect`, with the local-contrast steps above.

    ``evidence`` (whole-frame searches only): maps a candidate's (u, v, score) to the score it
    is ranked, judged and told apart by, in place of its own -- the pipeline's mean over the
    frames the same blob was seen in (:class:`flatnav.vision_evidence.CandidateEvidence`)."""
    bad = check_inputs(frame, altitude_m, camera_cfg)
    if bad is not None:
        return bad
    searched = search_window(roi, target_cfg, camera_cfg, altitude_m, cfg.area_tolerance)
    if searched is None:
        return Detection(False, reason="no_candidate")
    (c0, r0, c1, r1), expected = searched
    kb = blackhat_kernel_px(cfg, camera_cfg, altitude_m)
    h_img, w_img = frame.shape
    pc0, pr0 = max(0, c0 - kb // 2), max(0, r0 - kb // 2)
    pc1, pr1 = min(w_img, c1 + kb // 2), min(h_img, r1 + kb // 2)
    hat = cv2.morphologyEx(frame[pr0:pr1, pc0:pc1], cv2.MORPH_BLACKHAT,
                           cv2.getStructuringElement(cv2.MORPH_RECT, (kb, kb)),
                           borderType=cv2.BORDER_REPLICATE)
    hat = hat[r0 - pr0:r1 - pr0, c0 - pc0:c1 - pc0]
    grey = frame[r0:r1, c0:c1]
    closing = cv2.add(grey, hat)   # exact: hat = closing - grey >= 0
    thin = cv2.multiply(closing, cfg.dark_ratio, dtype=cv2.CV_8U)
    k = opening_kernel_px(cfg, camera_cfg, altitude_m)
    scale = camera_cfg.focal_px / altitude_m
    sides = (max(target_cfg.length_m, target_cfg.width_m) * scale,
             min(target_cfg.length_m, target_cfg.width_m) * scale)
    found: list[Candidate] = []
    levels = []   # per contrast level: (dark, labels, stats)
    for level, contrast in enumerate((cfg.contrast_min, *cfg.contrast_more)):
        dark = (cv2.compare(hat, contrast, cv2.CMP_GE)
                & cv2.compare(grey, thin, cv2.CMP_LE)) // 255
        if level == 0 and np.count_nonzero(dark) > cfg.max_dark_fraction * dark.size:
            return Detection(False, reason="dark_frame")
        mask = cv2.morphologyEx(dark, cv2.MORPH_OPEN, np.ones((k, k), np.uint8))
        _, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
        levels.append((dark, labels, stats))
        for c in score_candidates(grey, closing, dark, labels, stats, centroids, expected,
                                  sides, cfg):
            c = replace(c, level=level)
            same = [i for i, f in enumerate(found)
                    if math.hypot(f.u - c.u, f.v - c.v) <= sides[1]]   # one object, two levels
            if not same:
                found.append(c)
            elif c.own < found[same[0]].own:
                found[same[0]] = c
    if not found:
        return Detection(False, reason="no_candidate")

    seen = tuple((c0 + c.u, r0 + c.v, c.own) for c in found)
    evidence = evidence if roi is None else None

    def judged(c: Candidate) -> float:   # what max_score is held against
        return c.own if evidence is None else evidence(c0 + c.u, r0 + c.v, c.own)

    def total(c: Candidate) -> float:    # what ranks: plus the distance in a zone of interest
        if roi is None:
            return judged(c)
        return c.own + cfg.association_weight * math.hypot(
            (c0 + c.u - roi.u) / roi.half_u, (r0 + c.v - roi.v) / roi.half_v)

    ranked = sorted(found, key=total)
    best = ranked[0]
    if judged(best) > cfg.max_score:
        return Detection(False, candidates=len(found), reason="no_candidate", ranked=seen)
    if len(ranked) > 1 and total(ranked[1]) - total(best) < cfg.ambiguity_margin:
        return Detection(False, candidates=len(found), reason="ambiguous", ranked=seen)
    dark, labels, stats = levels[best.level]
    left, top, bw, bh, _ = (int(x) for x in stats[best.label])
    if (is_torn(frame, cfg)
            or row_stagger(frame, c0 + left, r0 + top, bw, bh) > cfg.max_row_stagger_px):
        return Detection(False, candidates=len(found), reason="torn", ranked=seen)
    restore = np.ones((cfg.opening_px, cfg.opening_px), np.uint8)
    u, v, area = _restored_centroid(dark, labels, stats[best.label], best.label, restore)
    return Detection(True, c0 + u, r0 + v, area, candidates=len(found), reason="ok",
                     score=best.own, ranked=seen)
