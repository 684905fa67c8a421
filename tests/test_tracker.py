"""Kalman tracker of position and size (section 5), on synthetic detections."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from flatnav.config import CameraConfig, VisionConfig
from flatnav.tracker import TargetTracker, TrackEstimate
from flatnav.vision import Detection

VISION, CAM = VisionConfig(), CameraConfig()
DT = 1.0 / CAM.rate_hz


def truth(t):
    """Target moving at a constant image velocity, constant size."""
    return 60.0 + 40.0 * t, 200.0 - 25.0 * t, 48.0


def noisy(rng, t, sigma=1.0):
    u, v, a = truth(t)
    return Detection(True, u + rng.normal(0, sigma), v + rng.normal(0, sigma),
                     a * (1 + rng.normal(0, 0.1)))


def run(tracker, rng, times, missing=()):
    out = []
    for k, t in enumerate(times):
        out.append(tracker.step(t, None if k in missing else noisy(rng, t)))
    return out


def test_first_detection_starts_the_track_and_nothing_before():
    tracker = TargetTracker(VISION, CAM)
    assert tracker.step(0.0, None) == TrackEstimate(0.0, True, False)
    assert tracker.step(DT, Detection(False)) == TrackEstimate(DT, True, False)
    assert tracker.roi() is None
    est = tracker.step(2 * DT, Detection(True, 100.0, 80.0, 50.0))
    assert est.tracking and (est.est_u, est.est_v, est.est_area) == (100.0, 80.0, 50.0)


def test_filter_error_lower_than_the_measurements():
    rng = np.random.default_rng(1)
    tracker = TargetTracker(VISION, CAM)
    times = np.arange(120) * DT
    raw, filtered = [], []
    for t in times:
        det = noisy(rng, t)
        est = tracker.step(t, det)
        u, v, _ = truth(t)
        if t > 1.0:  # after the filter has converged
            raw.append(math.hypot(det.u - u, det.v - v))
            filtered.append(math.hypot(est.est_u - u, est.est_v - v))
    rms = lambda e: math.sqrt(np.mean(np.square(e)))  # noqa: E731
    assert rms(filtered) < 0.7 * rms(raw)


def test_bridges_missed_frames():
    rng = np.random.default_rng(2)
    tracker = TargetTracker(VISION, CAM)
    times = np.arange(60) * DT
    missing = set(range(45, 53))  # 8 consecutive frames without a detection
    for k, est in enumerate(run(tracker, rng, times, missing)):
        u, v, _ = truth(times[k])
        assert est.tracking
        if k > 15:
            assert math.hypot(est.est_u - u, est.est_v - v) < 3.0
        if k in missing:
            assert est.misses == k - 44


def test_dropped_frames_count_as_misses_and_grow_the_roi():
    rng = np.random.default_rng(3)
    tracker = TargetTracker(msgspec.structs.replace(VISION, roi_half_px=4), CAM)
    run(tracker, rng, np.arange(30) * DT)
    steady = tracker.roi()
    # the next 5 frames never arrive; the 6th has no detection
    est = tracker.step(35 * DT, None)
    assert est.misses == 6
    grown = tracker.roi()
    assert grown.half_u > steady.half_u and grown.half_v > steady.half_v
    u, v, _ = truth(36 * DT)
    assert abs(grown.u - u) < 3.0 and abs(grown.v - v) < 3.0


def test_roi_holds_a_large_target():
    tracker = TargetTracker(VISION, CAM)
    tracker.step(0.0, Detection(True, 160.0, 120.0, 120.0 * 90.0))  # 1 m altitude
    roi = tracker.roi()
    assert roi.half_u > 75.0 and roi.half_v > 75.0  # half-diagonal of 120 x 90 px
    assert tracker.roi(0.0) is None  # not after the last step


def test_outlier_is_gated_and_counted():
    rng = np.random.default_rng(4)
    tracker = TargetTracker(VISION, CAM)
    run(tracker, rng, np.arange(30) * DT)
    t = 30 * DT
    u, v, a = truth(t)
    est = tracker.step(t, Detection(True, u + 50.0, v, a))
    assert est.gated and est.misses == 1 and tracker.gated_total == 1
    assert math.hypot(est.est_u - u, est.est_v - v) < 3.0
    est = tracker.step(t + DT, noisy(rng, t + DT))
    assert not est.gated and est.misses == 0


def test_time_going_backwards_or_standing_still_is_refused():
    rng = np.random.default_rng(5)
    tracker = TargetTracker(VISION, CAM)
    run(tracker, rng, np.arange(10) * DT)
    before = tracker.step(10 * DT, noisy(rng, 10 * DT))
    for bad_t in (5 * DT, 10 * DT, math.nan, math.inf, None):
        est = tracker.step(bad_t, Detection(True, 0.0, 0.0, 48.0))
        assert not est.valid and est.tracking and est.est_u is None
    after = tracker.step(11 * DT, None)
    assert after.valid and abs(after.est_u - before.est_u) < 3.0


def test_track_is_lost_after_lost_after_frames_misses_and_restarts():
    cfg = msgspec.structs.replace(VISION, lost_after_frames=10)
    rng = np.random.default_rng(6)
    tracker = TargetTracker(cfg, CAM)
    run(tracker, rng, np.arange(20) * DT)
    ests = [tracker.step(k * DT, None) for k in range(20, 30)]
    assert all(e.tracking for e in ests[:-1]) and not ests[-1].tracking
    assert ests[-1].est_u is None and tracker.roi() is None
    est = tracker.step(30 * DT, Detection(True, 10.0, 20.0, 48.0))
    assert est.tracking and (est.est_u, est.est_v) == (10.0, 20.0)


def test_non_finite_detection_is_a_miss():
    tracker = TargetTracker(VISION, CAM)
    tracker.step(0.0, Detection(True, 100.0, 100.0, 48.0))
    est = tracker.step(DT, Detection(True, math.nan, 100.0, 48.0))
    assert est.misses == 1 and est.est_u == pytest.approx(100.0)


def test_deterministic():
    a = run(TargetTracker(VISION, CAM), np.random.default_rng(7), np.arange(40) * DT, {10, 11, 12})
    b = run(TargetTracker(VISION, CAM), np.random.default_rng(7), np.arange(40) * DT, {10, 11, 12})
    assert a == b


def test_area_follows_a_descent():
    # quintic descent from 15 m to 1 m in 15 s (section 4.2): the area grows 225 times
    tracker = TargetTracker(VISION, CAM)
    rng = np.random.default_rng(8)
    for k in range(int(15 / DT) + 1):
        t = k * DT
        s = t / 15.0
        z = 15.0 - 14.0 * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
        area = 0.27 * (200.0 / z) ** 2
        est = tracker.step(t, Detection(True, 160 + rng.normal(), 120 + rng.normal(),
                                        area * (1 + 0.05 * rng.normal())))
        assert not est.gated
    assert est.est_area == pytest.approx(area, rel=0.1)
