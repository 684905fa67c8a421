"""Detector of section 5 and the per-frame pipeline, on synthetic frames.

A frame: light textured terrain (100-210 grey) with sensor noise, the black
robot drawn as an anti-aliased rotated rectangle of its true size at the given
altitude, and optionally the quadrotor's shadow: a thin-armed "X" with a
rotor disk at each end, whose total area is within the size criterion of the
robot's, so only the opening (which cuts the arms) makes it four small blobs.
"""

from __future__ import annotations

import math

import cv2
import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from flatnav.config import CameraConfig, TargetConfig, VisionConfig
from flatnav.vision import Detection, Roi, detect, expected_area_px, opening_kernel_px
from flatnav.messages import VisionTarget
from flatnav.vision_pipeline import VisionPipeline

CAM, TARGET, VISION = CameraConfig(), TargetConfig(), VisionConfig()
SUPERSAMPLING = 8


def _fill(cover: np.ndarray, points) -> None:
    """Fill a polygon given in pixel coordinates (pixel i is centred on i, as in flatnav.sim.render)."""
    p = np.round(((np.asarray(points, float) + 0.5) * SUPERSAMPLING - 0.5) * 16).astype(np.int32)
    cv2.fillPoly(cover, [p], 255, lineType=cv2.LINE_8, shift=4)


def _rectangle(centre, half_a, half_b, angle):
    c, s = math.cos(angle), math.sin(angle)
    return [(centre[0] + c * a - s * b, centre[1] + s * a + c * b)
            for a, b in ((half_a, half_b), (-half_a, half_b), (-half_a, -half_b), (half_a, -half_b))]


def scene(rng, altitude_m, target_uv=None, yaw=0.3, shadow_uv=None, noise=3.0):
    h, w = CAM.height, CAM.width
    coarse = rng.uniform(100, 210, size=(h // 10 + 3, w // 10 + 3)).astype(np.float32)
    terrain = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_LINEAR)
    cover = np.zeros((h * SUPERSAMPLING, w * SUPERSAMPLING), np.uint8)
    px_per_m = CAM.focal_px / altitude_m
    if target_uv is not None:
        _fill(cover, _rectangle(target_uv, TARGET.length_m * px_per_m / 2,
                                TARGET.width_m * px_per_m / 2, yaw))
    if shadow_uv is not None:
        arm, half_width, radius = 0.3 * px_per_m, 0.01 * px_per_m, 0.12 * px_per_m
        for angle in (math.pi / 4, 3 * math.pi / 4):
            _fill(cover, _rectangle(shadow_uv, arm, half_width, angle))
        for angle in (math.pi / 4, 3 * math.pi / 4, 5 * math.pi / 4, 7 * math.pi / 4):
            cu, cv = shadow_uv[0] + arm * math.cos(angle), shadow_uv[1] + arm * math.sin(angle)
            _fill(cover, [(cu + radius * math.cos(a), cv + radius * math.sin(a))
                          for a in np.linspace(0, 2 * math.pi, 64, endpoint=False)])
    coverage = cv2.resize(cover.astype(np.float32) / 255.0, (w, h), interpolation=cv2.INTER_AREA)
    image = terrain * (1 - coverage) + 25.0 * coverage + rng.normal(0, noise, (h, w))
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


def test_expected_area():
    assert expected_area_px(TARGET, CAM, 15.0) == pytest.approx(48.0)
    assert expected_area_px(TARGET, CAM, 1.0) == pytest.approx(120 * 90)


def test_opening_kernel_grows_at_low_altitude_and_is_odd():
    assert opening_kernel_px(VISION, CAM, 15.0) == 3
    low = opening_kernel_px(VISION, CAM, 1.0)
    assert low >= 0.02 * CAM.focal_px * 2 and low % 2 == 1  # wider than the 4 px shadow arms


@pytest.mark.parametrize("altitude", [15.0, 8.0, 4.0, 1.0])
def test_centroid_within_half_pixel(altitude):
    rng = np.random.default_rng(int(altitude))
    span = 60 if altitude < 3 else 20   # keep the whole target in the frame
    for _ in range(20):
        uv = (rng.uniform(span + 40, CAM.width - span - 40),
              rng.uniform(span + 20, CAM.height - span - 20))
        frame = scene(rng, altitude, uv, yaw=rng.uniform(0, math.pi))
        det = detect(frame, altitude, VISION, CAM, TARGET)
        assert det.detected
        assert math.hypot(det.u - uv[0], det.v - uv[1]) < 0.5
        assert det.area == pytest.approx(expected_area_px(TARGET, CAM, altitude), rel=0.2)


@pytest.mark.parametrize("altitude", [15.0, 1.0])
def test_shadow_alone_is_not_detected(altitude):
    frame = scene(np.random.default_rng(3), altitude, None, shadow_uv=(170, 125))
    assert not detect(frame, altitude, VISION, CAM, TARGET).detected


def test_without_the_opening_the_shadow_passes_the_size_criterion():
    # the test above is meaningful: the opening is what rejects the shadow at 1 m
    frame = scene(np.random.default_rng(3), 1.0, None, shadow_uv=(170, 125))
    no_opening = msgspec.structs.replace(VISION, opening_px=1, opening_m=0.0)
    assert detect(frame, 1.0, no_opening, CAM, TARGET).detected


@pytest.mark.parametrize("altitude, target_uv, shadow_uv",
                         [(15.0, (100.3, 80.6), (200.0, 150.0)), (1.0, (85.2, 80.7), (240.0, 170.0))])
def test_target_found_next_to_the_shadow(altitude, target_uv, shadow_uv):
    frame = scene(np.random.default_rng(4), altitude, target_uv, shadow_uv=shadow_uv)
    det = detect(frame, altitude, VISION, CAM, TARGET)
    assert det.detected and det.candidates == 1
    assert math.hypot(det.u - target_uv[0], det.v - target_uv[1]) < 0.5


@pytest.mark.parametrize("frame, reason", [
    (np.zeros((240, 320), np.uint8), "dark_frame"),                # all black
    (np.full((240, 320), 255, np.uint8), "no_candidate"),          # all white
    (np.zeros((0, 0), np.uint8), "bad_frame"),                     # empty
    (np.zeros((240, 0), np.uint8), "bad_frame"),
    (np.full((240, 320), 150, np.uint16), "bad_frame"),            # wrong dtype
    (np.full((240, 320), np.nan), "bad_frame"),                    # NaN, float
    (np.full((240, 320, 3), 150, np.uint8), "bad_frame"),          # colour
    (np.full((120, 160), 150, np.uint8), "bad_frame"),             # wrong size
    (None, "bad_frame"),
    ([[1, 2], [3, 4]], "bad_frame"),
])
def test_bad_frames_are_not_detected(frame, reason):
    assert detect(frame, 15.0, VISION, CAM, TARGET) == Detection(False, reason=reason)


def test_nearly_all_dark_corrupted_frame_is_not_a_detection():
    rng = np.random.default_rng(5)
    frame = rng.integers(0, 50, (240, 320)).astype(np.uint8)
    frame[100:140, 150:170] = 180  # a light patch leaves a dark "hole" pattern around it
    frame[rng.random((240, 320)) < 0.1] = 200
    assert detect(frame, 15.0, VISION, CAM, TARGET).reason == "dark_frame"


def test_black_band_of_the_right_area_is_rejected_by_its_proportion():
    # a corrupted frame: one black band with the area of the robot at 1 m (320 x 34 px)
    frame = scene(np.random.default_rng(6), 1.0, None)
    frame[20:54, :] = 10
    assert not detect(frame, 1.0, VISION, CAM, TARGET).detected


@pytest.mark.parametrize("altitude", [0.0, -3.0, math.nan, math.inf, None, "15"])
def test_bad_altitude_is_not_detected(altitude):
    frame = scene(np.random.default_rng(7), 15.0, (100.0, 100.0))
    assert detect(frame, altitude, VISION, CAM, TARGET).reason == "bad_altitude"


def test_roi_restricts_the_search():
    rng = np.random.default_rng(8)
    frame = scene(rng, 15.0, (80.0, 60.0))
    frame = np.minimum(frame, scene(rng, 15.0, (250.0, 180.0), yaw=1.0))  # a second target
    assert detect(frame, 15.0, VISION, CAM, TARGET).candidates == 2
    near_second = detect(frame, 15.0, VISION, CAM, TARGET, Roi(245.0, 175.0, 40.0, 40.0))
    assert near_second.candidates == 1
    assert math.hypot(near_second.u - 250.0, near_second.v - 180.0) < 0.5
    assert not detect(frame, 15.0, VISION, CAM, TARGET, Roi(160.0, 120.0, 40.0, 40.0)).detected


def test_roi_picks_the_candidate_closest_to_the_prediction():
    rng = np.random.default_rng(9)
    frame = np.minimum(scene(rng, 15.0, (150.0, 120.0)), scene(rng, 15.0, (180.0, 120.0)))
    det = detect(frame, 15.0, VISION, CAM, TARGET, Roi(176.0, 121.0, 60.0, 60.0))
    assert det.candidates == 2 and abs(det.u - 180.0) < 0.5


def test_blob_cut_by_the_roi_is_rejected():
    frame = scene(np.random.default_rng(10), 1.0, (160.0, 120.0))
    assert detect(frame, 1.0, VISION, CAM, TARGET).detected
    assert not detect(frame, 1.0, VISION, CAM, TARGET, Roi(160.0, 120.0, 40.0, 40.0)).detected


@pytest.mark.parametrize("target_uv", [(3.0, 120.0), (160.0, 237.0)])
def test_target_cut_by_the_frame_edge_is_not_detected(target_uv):
    frame = scene(np.random.default_rng(13), 15.0, target_uv)
    assert not detect(frame, 15.0, VISION, CAM, TARGET).detected
    inside = scene(np.random.default_rng(13), 15.0, (10.0, 120.0))
    assert detect(inside, 15.0, VISION, CAM, TARGET).detected


@pytest.mark.parametrize("roi", [Roi(math.nan, 120.0, 40.0, 40.0), Roi(1000.0, 1000.0, 40.0, 40.0),
                                 Roi(160.0, 120.0, 0.0, 40.0), Roi(160.0, 120.0, math.inf, 40.0)])
def test_degenerate_roi_is_not_detected(roi):
    frame = scene(np.random.default_rng(11), 15.0, (160.0, 120.0))
    assert not detect(frame, 15.0, VISION, CAM, TARGET, roi).detected


@settings(max_examples=2 * settings().max_examples, deadline=None)   # twice the profile's
@given(data=st.data(), height=st.integers(0, 260), width=st.integers(0, 340),
       altitude=st.floats(allow_nan=True, allow_infinity=True), matching_camera=st.booleans())
def test_detect_never_raises(data, height, width, altitude, matching_camera):
    frame = data.draw(arrays(np.uint8, (height, width)))
    camera = CameraConfig(width=max(width, 1), height=max(height, 1)) if matching_camera else CAM
    det = detect(frame, altitude, VISION, camera, TARGET)
    assert isinstance(det, Detection)
    assert det.detected == (det.u is not None)


def test_pipeline_tracks_and_searches_the_roi():
    rng = np.random.default_rng(12)
    pipeline = VisionPipeline(VISION, CAM, TARGET)
    first = pipeline.process(scene(rng, 15.0, (100.0, 100.0)), 0.0, 15.0)
    assert first.detected and first.est_u == pytest.approx(first.u)
    assert isinstance(first, VisionTarget)
    # a second target far away is outside the zone of interest: the track stays on the first
    frame = np.minimum(scene(rng, 15.0, (101.0, 100.0)), scene(rng, 15.0, (250.0, 50.0)))
    msg = pipeline.process(frame, 1 / 15, 15.0)
    assert msg.detected and abs(msg.u - 101.0) < 0.5
    lost = pipeline.process(np.full((240, 320), 150, np.uint8), 2 / 15, 15.0)
    assert not lost.detected and lost.u is None and lost.est_u is not None
    assert pipeline.predict_only(3 / 15).est_u is not None
    assert pipeline.process(frame, 1 / 15, 15.0) is None  # out of order: ignored


def test_pipeline_before_any_detection_has_no_estimate():
    pipeline = VisionPipeline(VISION, CAM, TARGET)
    msg = pipeline.process(np.full((240, 320), 150, np.uint8), 0.0, 15.0)
    assert msg == VisionTarget(t=0.0, detected=False, u=None, v=None, area=None,
                               est_u=None, est_v=None, est_area=None)
    assert pipeline.process(np.zeros((0, 0), np.uint8), math.nan, 15.0) is None
