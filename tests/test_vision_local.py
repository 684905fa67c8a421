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
import cv2
from test_vision import SUPERSAMPLING, _fill, _rectangle, scene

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


def _dark_shapes(rng, shapes, altitude=15.0, noise=3.0):
    """A frame of smooth light ground with dark rectangles ``(u, v, length_m, width_m, yaw)``
    painted as the robot is (grey 25), sides in metres on the ground."""
    h, w = CAM.height, CAM.width
    terrain = cv2.resize(rng.uniform(150, 190, (h // 10 + 3, w // 10 + 3)).astype(np.float32),
                         (w, h), interpolation=cv2.INTER_LINEAR)
    cover = np.zeros((h * SUPERSAMPLING, w * SUPERSAMPLING), np.uint8)
    px_per_m = CAM.focal_px / altitude
    for u, v, length, width, yaw in shapes:
        _fill(cover, _rectangle((u, v), length * px_per_m / 2, width * px_per_m / 2, yaw))
    coverage = cv2.resize(cover.astype(np.float32) / 255.0, (w, h), interpolation=cv2.INTER_AREA)
    image = terrain * (1 - coverage) + 25.0 * coverage + rng.normal(0, noise, (h, w))
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


ROBOT = (TARGET.length_m, TARGET.width_m)


def test_a_right_size_target_is_accepted():
    rng = np.random.default_rng(11)
    for _ in range(5):
        uv = (rng.uniform(40, CAM.width - 40), rng.uniform(40, CAM.height - 40))
        det = detect_local(_dark_shapes(rng, [(*uv, *ROBOT, rng.uniform(0, math.pi))]), 15.0,
                           LOCAL, CAM, TARGET)
        assert det.detected and det.reason == "ok"
        assert math.hypot(det.u - uv[0], det.v - uv[1]) < 0.5
        assert det.score <= LOCAL.max_score


def test_an_elongated_gap_of_the_robots_area_is_rejected():
    # a dark gap as dark as the robot and of its area, but 4 times longer than wide
    rng = np.random.default_rng(12)
    area = ROBOT[0] * ROBOT[1]
    length, width = math.sqrt(4 * area), math.sqrt(area / 4)
    # two defences, each enough alone: the sides of its minimum-area rectangle (not the
    # robot's), and the elongation limit (without the score's ceiling, which counts it too)
    only_sides = msgspec.structs.replace(LOCAL, max_elongation=50.0)
    only_limit = msgspec.structs.replace(LOCAL, side_tolerance=10.0, max_score=100.0)
    for yaw in (0.0, 0.7, 1.9):
        frame = _dark_shapes(rng, [(150.0, 110.0, length, width, yaw)])
        for cfg in (LOCAL, only_sides, only_limit):
            det = detect_local(frame, 15.0, cfg, CAM, TARGET)
            assert not det.detected and det.reason == "no_candidate"


def test_a_pair_too_close_to_call_is_ambiguous():
    # two robots: vision says it cannot tell, it does not pick one; a second dark object of
    # another size is no rival
    rng = np.random.default_rng(13)
    twin = _dark_shapes(rng, [(90.0, 80.0, *ROBOT, 0.3), (230.0, 160.0, *ROBOT, 1.2)])
    det = detect_local(twin, 15.0, LOCAL, CAM, TARGET)
    assert not det.detected and det.reason == "ambiguous" and det.candidates == 2
    big = 1.6 * np.array(ROBOT)
    other = _dark_shapes(rng, [(90.0, 80.0, *ROBOT, 0.3), (230.0, 160.0, *big, 1.2)])
    det = detect_local(other, 15.0, LOCAL, CAM, TARGET)
    assert det.detected and math.hypot(det.u - 90.0, det.v - 80.0) < 0.5


def test_a_gated_candidate_never_replaces_the_track_and_the_loss_is_reported():
    rng = np.random.default_rng(14)
    cfg = msgspec.structs.replace(LOCAL, lost_after_frames=10)
    p = _pipeline(cfg)
    k = 0
    for k in range(6):
        msg = p.process(_dark_shapes(rng, [(150.0, 100.0, *ROBOT, 0.3)]), k / 15, 15.0)
    assert msg.detected and p.tracker.confirmed
    # the robot is gone and a twin sits 25 px off: in the zone of interest, outside the gate
    jumped = []
    for k in range(6, 20):
        roi = p.tracker.roi(k / 15)
        if roi is not None:
            assert abs(175.0 - roi.u) < roi.half_u
        jumped.append((p.process(_dark_shapes(rng, [(175.0, 100.0, *ROBOT, 0.3)]), k / 15,
                                 15.0), p.reason))
    held = jumped[:cfg.lost_after_frames - 1]
    assert all(not m.detected and r == "gated" and abs(m.est_u - 150.0) < 3.0 for m, r in held)
    assert jumped[len(held)][1] == "lost" and jumped[len(held)][0].est_u is None
    assert p.lost_total == 1
    # re-acquisition by the acquisition's rules: tentative for confirm_frames, then tracked
    after = [m.detected for m, _ in jumped[len(held) + 1:]]
    assert after == [False] * (cfg.confirm_frames - 1) + [True] * (len(after) - 1)
    assert jumped[-1][0].est_u == pytest.approx(175.0, abs=1.0)


def _drifting(rng, n, fixed=(), on_ground=(), drift_px=1.0, noise=3.0, turn_deg=0.0):
    """``n`` frames of textured ground drifting ``drift_px`` to the right per frame and turning
    ``turn_deg`` per frame about the image's centre (the vehicle's yaw), with robots at
    ``fixed`` image places (fixed to the camera: a shadow) and at ``on_ground`` places of the
    first frame (they move with the ground). ``fixed`` and ``on_ground`` are (u, v, yaw)."""
    h, w = CAM.height, CAM.width
    pad = int(math.ceil(n * drift_px)) + 2 + (int(w * math.radians(n * turn_deg)) if turn_deg
                                              else 0)
    coarse = rng.uniform(120, 200, ((h + 2 * pad) // 6 + 2, (w + 2 * pad) // 6 + 2))
    terrain = cv2.resize(coarse.astype(np.float32), (w + 2 * pad, h + 2 * pad),
                         interpolation=cv2.INTER_CUBIC)
    px_per_m = CAM.focal_px / 15.0
    frames = []
    for k in range(n):
        turn = cv2.getRotationMatrix2D((w / 2, h / 2), k * turn_deg, 1.0)
        move = np.hstack([turn[:, :2], turn[:, :2] @ [[-pad], [-pad]] + turn[:, 2:]
                          + [[k * drift_px], [0.0]]])   # terrain -> this frame
        ground = cv2.warpAffine(terrain, move, (w, h), flags=cv2.INTER_LINEAR)
        cover = np.zeros((h * SUPERSAMPLING, w * SUPERSAMPLING), np.uint8)
        moved = [(*(turn[:, :2] @ [u, v] + turn[:, 2] + [k * drift_px, 0.0]),
                  yaw - math.radians(k * turn_deg)) for u, v, yaw in on_ground]
        for u, v, yaw in [*fixed, *moved]:
            _fill(cover, _rectangle((u, v), ROBOT[0] * px_per_m / 2, ROBOT[1] * px_per_m / 2,
                                    yaw))
        coverage = cv2.resize(cover.astype(np.float32) / 255.0, (w, h),
                              interpolation=cv2.INTER_AREA)
        image = ground * (1 - coverage) + 25.0 * coverage + rng.normal(0, noise, (h, w))
        frames.append(np.clip(np.round(image), 0, 255).astype(np.uint8))
    return frames


def test_a_blob_fixed_to_the_camera_is_dropped_and_its_place_refused():
    # the drone's shadow on dark ground looks like the robot but stays put in the image while
    # the ground drifts under it: dropped once it slipped max_ground_slip_px, then refused
    frames = _drifting(np.random.default_rng(15), 14, fixed=[(100.0, 70.0, 0.4)])
    p = _pipeline()
    out = [(p.process(f, k / 15, 15.0), p.reason) for k, f in enumerate(frames)]
    reasons = [r for _, r in out]
    assert "slipping" in reasons and p.slipped_total == 1
    drop = reasons.index("slipping")
    # published while it had slipped 2 px or less (1 px a frame), then never again
    assert [m.detected for m, _ in out[:drop]] == [False] + [True] * (drop - 1)
    assert drop <= 1 + LOCAL.max_ground_slip_px + LOCAL.confirm_frames
    assert all(not m.detected and r == "camera_fixed" for m, r in out[drop + 1:])
    assert p.camera_fixed and math.hypot(p.camera_fixed[0][0] - 100.0,
                                         p.camera_fixed[0][1] - 70.0) < 1.0


def test_a_target_moving_with_the_ground_is_kept():
    frames = _drifting(np.random.default_rng(16), 14, on_ground=[(100.0, 70.0, 0.4)])
    p = _pipeline()
    out = [p.process(f, k / 15, 15.0) for k, f in enumerate(frames)]
    assert [m.detected for m in out] == [False] + [True] * 13
    assert p.slipped_total == 0 and p.slip < 0.5
    assert out[-1].u == pytest.approx(113.0, abs=0.5)


def test_on_turning_ground_a_target_is_kept_and_a_blob_fixed_to_the_camera_dropped():
    # the vehicle's yaw turns the image (the unicycle turns up to 90 degrees along its path):
    # the ground's shift alone made the target slip, dropped it and refused its place
    turning = {"drift_px": 1.0, "turn_deg": 0.8}
    frames = _drifting(np.random.default_rng(18), 16, on_ground=[(90.0, 60.0, 0.4)], **turning)
    p = _pipeline()
    out = [(p.process(f, k / 15, 15.0), p.reason) for k, f in enumerate(frames)]
    assert [m.detected for m, _ in out] == [False] + [True] * 15, [r for _, r in out]
    assert p.slipped_total == 0 and p.slip < 1.0
    frames = _drifting(np.random.default_rng(19), 16, fixed=[(90.0, 60.0, 0.4)], **turning)
    p = _pipeline()
    reasons = [(p.process(f, k / 15, 15.0), p.reason)[1] for k, f in enumerate(frames)]
    assert p.slipped_total == 1 and "slipping" in reasons, reasons
    assert reasons[-1] == "camera_fixed"


def test_a_blob_found_again_keeps_its_ground_reference():
    # a camera-fixed blob seen in short runs (missed every third frame): each run is a new
    # tentative track, which alone would slip too little before it is confirmed; it continues
    # the ground reference of the run before, so the slip since the first sighting counts
    cfg = msgspec.structs.replace(LOCAL, confirm_frames=3, max_ground_slip_px=2.5)
    rng = np.random.default_rng(17)
    seen = _drifting(rng, 12, fixed=[(100.0, 70.0, 0.4)])
    bare = _drifting(np.random.default_rng(17), 12)   # the same ground without the blob
    frames = [bare[k] if k in (2, 5) else seen[k] for k in range(12)]
    p = _pipeline(cfg)
    out = [(p.process(f, k / 15, 15.0), p.reason) for k, f in enumerate(frames)]
    assert not any(m.detected for m, _ in out)
    assert p.slipped_total == 1 and [r for _, r in out][3] == "slipping"
