"""The local-contrast detector (flatnav/vision_local.py) and the pipeline's association rules
(gated outliers and tentative tracks go out as ``detected: false``), on the synthetic
frames of tests/test_vision.py."""
from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from flatnav.config import CameraConfig, TargetConfig, VisionConfig
from flatnav.vision_local import convexity, detect_local, row_stagger
from flatnav.vision_pipeline import VisionPipeline
from ground_sequences import tear
from test_vision import scene

CAM, TARGET = CameraConfig(), TargetConfig()
LOCAL = VisionConfig(detector="local", confirm_frames=2)


@pytest.mark.parametrize("altitude", [15.0, 8.0])
def test_centroid_within_half_pixel(altitude):
    rng = np.random.default_rng(int(altitude) + 50)
    for _ in range(10):
        uv = (rng.uniform(60, CAM.width - 60), rng.uniform(40, CAM.height - 40))
        det = detect_local(scene(rng, altitude, uv, yaw=rng.uniform(0, math.pi)), altitude,
                           LOCAL, CAM, TARGET)
        assert det.detected and math.hypot(det.u - uv[0], det.v - uv[1]) < 0.5


def test_darker_ground_does_not_matter():
    # the local contrast is relative: the paper's threshold (60) sees the whole frame dark
    rng = np.random.default_rng(7)
    frame = (scene(rng, 15.0, (150.2, 100.7)).astype(float) * 0.45).astype(np.uint8)
    assert detect_local(frame, 15.0, LOCAL, CAM, TARGET).detected


def test_bad_input_is_refused_not_raised():
    frame = scene(np.random.default_rng(1), 15.0, (150.0, 100.0))
    assert detect_local(frame[:10], 15.0, LOCAL, CAM, TARGET).reason == "bad_frame"
    assert detect_local(frame, math.nan, LOCAL, CAM, TARGET).reason == "bad_altitude"


def test_torn_target_is_refused():
    rng = np.random.default_rng(2)
    frame = scene(rng, 15.0, (150.0, 100.0), noise=2.0)
    assert row_stagger(frame, 144, 95, 12, 10) < LOCAL.max_row_stagger_px
    torn = tear(frame, np.random.default_rng(5), 80)
    det = detect_local(torn, 15.0, LOCAL, CAM, TARGET)
    assert not det.detected


def test_convexity_of_a_rectangle_and_of_a_ragged_blob():
    rect = np.zeros((12, 12), np.uint8)
    rect[3:9, 2:10] = 1
    assert convexity(rect) == pytest.approx(1.0, abs=0.02)
    ragged = rect.copy()
    ragged[4:8:2, 2:7] = 0
    assert convexity(ragged) < 0.8


def _pipeline(cfg: VisionConfig = LOCAL) -> VisionPipeline:
    return VisionPipeline(cfg, CAM, TARGET)


def test_gated_outlier_goes_out_as_not_detected():
    rng = np.random.default_rng(3)
    p = _pipeline()
    for k in range(6):
        msg = p.process(scene(rng, 15.0, (150.0 + k, 100.0)), k / 15, 15.0)
    assert msg.detected
    # the target jumps 30 px in one frame: inside the zone of interest, outside the gate
    roi = p.tracker.roi(6 / 15)
    assert roi.half_u > 30
    msg = p.process(scene(rng, 15.0, (186.0, 100.0)), 6 / 15, 15.0)
    assert not msg.detected and msg.u is None
    assert msg.est_u == pytest.approx(156.0, abs=2.0)
    assert p.tracker.gated_total == 1


def test_a_tentative_track_is_replaced_and_not_published():
    rng = np.random.default_rng(4)
    p = _pipeline()
    first = p.process(scene(rng, 15.0, (60.0, 60.0)), 0.0, 15.0)   # a wrong first blob
    assert not first.detected
    msgs = [p.process(scene(rng, 15.0, (90.0, 60.0)), k / 15, 15.0) for k in range(1, 4)]
    assert [m.detected for m in msgs] == [False, True, True]
    assert msgs[-1].est_u == pytest.approx(90.0, abs=1.0)


def test_confirm_frames_1_publishes_the_first_detection():
    rng = np.random.default_rng(4)
    p = _pipeline(msgspec.structs.replace(LOCAL, confirm_frames=1))
    assert p.process(scene(rng, 15.0, (60.0, 60.0)), 0.0, 15.0).detected
