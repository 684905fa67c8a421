"""Evidence over frames while the target is acquired (flatnav/vision_evidence.py) and the
local detector's use of it (flatnav/vision_local.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flatnav.config import CameraConfig, TargetConfig, VisionConfig
from flatnav.vision_evidence import ASSOCIATE_PX, CandidateEvidence
from flatnav.vision_local import detect_local


def test_a_blob_seen_before_is_judged_by_its_mean():
    ev = CandidateEvidence(frames=3, missing_score=4.0)
    assert ev.score(10.0, 10.0, 2.0) == 2.0            # nothing seen yet: its own score
    ev.update(((10.0, 10.0, 2.0), (50.0, 50.0, 3.0)))
    ev.update(((11.0, 10.0, 1.0), (50.0, 51.0, 3.0)))
    assert ev.score(11.5, 10.0, 3.0) == pytest.approx((2.0 + 1.0 + 3.0) / 3)
    assert ev.score(50.0, 51.0, 0.0) == pytest.approx((3.0 + 3.0 + 0.0) / 3)
    ev.update(((11.0, 10.0, 1.0),))                     # the second blob not found
    assert ev.score(11.0, 10.0, 1.0) == pytest.approx(1.0)      # the last 3 searches
    assert ev.score(50.0, 51.0, 3.0) == pytest.approx((3.0 + 4.0 + 3.0) / 3)
    assert ev.score(11.0 + 2 * ASSOCIATE_PX, 10.0, 2.5) == 2.5   # too far: another blob


def test_blobs_are_matched_one_to_one_and_forgotten_when_unseen():
    ev = CandidateEvidence(frames=2, missing_score=4.0)
    ev.update(((10.0, 10.0, 1.0),))
    ev.update(((10.5, 10.0, 3.0), (11.0, 10.0, 2.0)))   # two near one blob: the nearer joins
    assert ev.score(10.5, 10.0, 1.0) == pytest.approx(2.0)
    assert ev.score(11.0 + 1.2 * ASSOCIATE_PX, 10.0, 2.0) == 2.0
    ev.update(())
    ev.update(())                                       # 2 searches without: forgotten
    assert ev.score(10.5, 10.0, 1.0) == 1.0
    ev.update(((10.0, 10.0, 1.0),))
    ev.clear()
    assert ev.score(10.0, 10.0, 3.0) == 3.0


def _frame_with_two_robots() -> np.ndarray:
    frame = np.full((240, 320), 150, np.uint8)
    frame[100:106, 60:67] = 20      # two dark 0.5 x 0.4 m robots at 15 m (7 x 5 px)
    frame[100:106, 240:247] = 20
    return frame


def test_the_evidence_ranks_and_tells_apart_a_whole_frame_search():
    cfg, cam, tgt = VisionConfig(detector="local"), CameraConfig(), TargetConfig()
    frame = _frame_with_two_robots()
    alone = detect_local(frame, 15.0, cfg, cam, tgt)
    assert not alone.detected and alone.reason == "ambiguous" and len(alone.ranked) == 2

    def left_seen_better(u, v, own):   # the left one found with a better mean before
        return own - 2.0 if u < 160 else own

    det = detect_local(frame, 15.0, cfg, cam, tgt, evidence=left_seen_better)
    assert det.detected and math.isclose(det.u, 63.0, abs_tol=1.0)
    assert det.score == pytest.approx(min(s for _, _, s in det.ranked))   # its own score

    def both_poor(u, v, own):
        return cfg.max_score + 1.0
    assert detect_local(frame, 15.0, cfg, cam, tgt, evidence=both_poor).reason == "no_candidate"
