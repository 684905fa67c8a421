"""Whole-frame tear check (docs/vision.md, torn frames), used by both detectors (``flatnav.vision``,
``flatnav.vision_local``) before a detection is reported.

The analogue video link tears frames (``flatnav.sim.link_faults``, corruption kind 1): every
row from some r0 down to the bottom is shifted sideways by one shift plus a per-line jitter of
-3..3 px. Below r0 each row is then misaligned with its neighbour by the difference of their
jitters (-6..6 px; 0 for one pair in 7); above it, and in a clean frame, a row lines up best
with the next at shift 0 (the ground is seen through a lens and blurred: neighbouring rows
are nearly the same signal).

The check, on sampled row pairs (r, r + 1), r = 0, ``ROW_STEP``, ..., over the columns
``SEARCH_PX`` in from either side:

1. for each sideways shift -``SEARCH_PX``..``SEARCH_PX``, the mean absolute difference of
   the two rows, each pixel's difference clipped at ``CLIP`` grey levels (one strong edge,
   a diagonal line of the ground or the robot's side, moves a few columns only and cannot
   outweigh the rest of the row);
2. a pair is misaligned when its best shift is not 0 and beats shift 0 by more than
   ``VisionConfig.tear_margin`` grey levels (flat, textureless rows are never misaligned:
   noise alone gives every shift nearly the same cost), each row first box-filtered along
   itself over ``SMOOTH_PX``;
3. the frame is torn when, from some sampled pair down to the bottom, the pairs misaligned
   to the left and those misaligned to the right each exceed ``tear_clean_fraction`` of the
   pairs by at least ``tear_min_excess`` (one-sided CUSUMs from the bottom up: one or two
   stray pairs do not make a tear, a long torn run with only a third of its pairs seen
   misaligned does). Both ways, because the jitters' differences are as often negative as
   positive, while a straight edge lines up at one shift, the same sign on every row it
   crosses.

Measured on rendered frames at 2-15 m (docs/vision.md, "Torn frames"): no clean pair of
grass, gravel or the paper's procedural soil misaligned at these settings; below a tear
75-85 % of the pairs on the photographs, 30-45 % on the smooth procedural soil, so a tear of
the last 20-40 rows can be missed (more often on smooth ground), and a tear whose rows all
keep the same jitter is not seen. Not handled: a periodic oriented texture (brick
photographed 4 m wide) matches at the slope's shift and at the same one period away, of the
other sign, and passes for jitter (13 false refusals in 16 928 held-out frames).

Cost: 120 row pairs x 13 shifts x 308 columns, one OpenCV pass per shift: 0.14-0.19 ms per
320 x 240 frame on a loaded 2-core machine (tests/tear_check_cost.py).
"""

from __future__ import annotations

import cv2
import numpy as np

from flatnav.config import VisionConfig

SEARCH_PX = 6   # two adjacent rows' jitters (-3..3 px each) differ by up to 6 px
ROW_STEP = 2    # pairs (0, 1), (2, 3), ...: every row once, half the pairs
CLIP = 32       # grey levels: a pixel's difference counts at most this much
SMOOTH_PX = 3   # each row box-filtered over 3 px first: the noise's share of a shift's cost
#                 drops, a smooth ground's (the paper's bare soil) stays


def row_shifts(frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sampled row pair (r, r + 1), r = 0, ROW_STEP, ...: the sideways shift (px) that
    best aligns row r + 1 with row r, and by how much (grey levels, mean over the columns)
    it beats shift 0."""
    s = SEARCH_PX
    h, w = frame.shape
    n_cols = w - 2 * s
    upper, lower = frame[0:h - 1:ROW_STEP], frame[1:h:ROW_STEP]
    n = min(len(upper), len(lower))
    upper, lower = upper[:n], lower[:n]
    if SMOOTH_PX > 1:   # along the rows only: the sensor's noise, not the ground's shift
        upper = cv2.blur(upper, (SMOOTH_PX, 1), borderType=cv2.BORDER_REPLICATE)
        lower = cv2.blur(lower, (SMOOTH_PX, 1), borderType=cv2.BORDER_REPLICATE)
    lower = lower[:, s:s + n_cols]
    cost = np.empty((n, 2 * s + 1), np.int32)
    for j in range(2 * s + 1):   # one shift at a time, on 2-D views: no 3-D temporary
        diff = cv2.min(cv2.absdiff(upper[:, j:j + n_cols], lower), CLIP)
        cost[:, j] = cv2.reduce(diff, 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S)[:, 0]
    best = np.argmin(cost, axis=1)
    gain = (cost[:, s] - cost[np.arange(n), best]) / float(n_cols)
    return best - s, gain


def is_torn(frame: np.ndarray, cfg: VisionConfig) -> bool:
    """True when the rows of ``frame`` (mono8), from some row down to the bottom, are
    misaligned with their neighbours both ways (module docstring)."""
    shift, gain = row_shifts(frame)
    misaligned = gain > cfg.tear_margin   # gain > 0 only where the best shift is not 0
    # one-sided CUSUMs from the bottom up, one per direction: each run's pairs misaligned that
    # way beyond the clean share; a tear needs both from one row down
    left = np.cumsum((misaligned & (shift < 0))[::-1] - cfg.tear_clean_fraction)
    right = np.cumsum((misaligned & (shift > 0))[::-1] - cfg.tear_clean_fraction)
    return bool(np.minimum(left, right).max() >= cfg.tear_min_excess)
