"""The climb check (flatnav/vision_pipeline.py): in a climb a point of the ground moves
toward the principal point as 1 / altitude, a blob fixed to the camera (the drone's shadow)
does not. Frames of a synthetic climb: textured ground zoomed about the principal point,
robots on the ground and a robot-sized blob fixed in the image, each sized as 1 / altitude.
"""
from __future__ import annotations

import math

import cv2
import msgspec
import numpy as np
import pytest

from flatnav.config import VisionConfig, config_from_dict
from flatnav.sim.render import Renderer, target_truth
from flatnav.state import VehicleState
from flatnav.vision_pipeline import VisionPipeline
from test_vision import CAM, SUPERSAMPLING, TARGET, _fill, _rectangle

TEXTURE_PX_PER_M = 10.0
TEXTURE_M = 60.0
PAPER = VisionConfig()
LOCAL = VisionConfig(detector="local", confirm_frames=2)
SHADOW = (72.0, 152.0)   # where the renderer's shadow sits in every campaign flight


def _ground(rng) -> np.ndarray:
    n = int(TEXTURE_M * TEXTURE_PX_PER_M)
    coarse = rng.uniform(130, 210, (n // 8, n // 8)).astype(np.float32)
    return cv2.resize(coarse, (n, n), interpolation=cv2.INTER_CUBIC)


def _frame(rng, ground, h, on_ground=(), fixed=(), noise=2.0) -> np.ndarray:
    """The camera at altitude ``h`` (m) above the texture's centre, level: robots at ground
    points ``on_ground`` (x, y m from the nadir) and at image places ``fixed`` (u, v px)."""
    scale = h / CAM.focal_px * TEXTURE_PX_PER_M   # texture px per image px
    centre = TEXTURE_M * TEXTURE_PX_PER_M / 2
    m = np.float32([[scale, 0, centre - CAM.cu * scale], [0, scale, centre - CAM.cv * scale]])
    image = cv2.warpAffine(ground, m, (CAM.width, CAM.height),
                           flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    px_per_m = CAM.focal_px / h
    cover = np.zeros((CAM.height * SUPERSAMPLING, CAM.width * SUPERSAMPLING), np.uint8)
    places = [(CAM.cu + x * px_per_m, CAM.cv + y * px_per_m) for x, y in on_ground]
    for uv in [*places, *fixed]:
        _fill(cover, _rectangle(uv, TARGET.length_m * px_per_m / 2,
                                TARGET.width_m * px_per_m / 2, 0.3))
    coverage = cv2.resize(cover.astype(np.float32) / 255.0, (CAM.width, CAM.height),
                          interpolation=cv2.INTER_AREA)
    image = image * (1 - coverage) + 25.0 * coverage + rng.normal(0, noise, image.shape)
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


def _fly(cfg, altitudes, on_ground=(), fixed=(), seed=0):
    """(message, reason) for each frame, 15 frames a second, and the pipeline."""
    rng = np.random.default_rng(seed)
    ground = _ground(rng)
    p = VisionPipeline(cfg, CAM, TARGET)
    out = [(p.process(_frame(rng, ground, h, on_ground, fixed), k / 15, h), p.reason)
           for k, h in enumerate(altitudes)]
    return out, p


# the end of the climb, 7 -> 15 m in 2 s as a quintic (the mission's climb reference is one),
# then a hover: 45 frames
CLIMB = [float(7.0 + 8.0 * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5))
         for s in np.linspace(0.0, 1.0, 30)] + [15.0] * 15


@pytest.mark.parametrize("cfg", [PAPER, LOCAL], ids=["paper", "local"])
def test_a_blob_fixed_to_the_camera_in_a_climb_is_dropped_and_the_target_taken(cfg):
    # the shadow alone in view as the climb starts, the robot coming into view a little later
    out, p = _fly(cfg, CLIMB, fixed=[SHADOW])
    reasons = [r for _, r in out]
    assert "slipping" in reasons and p.slipped_total >= 1
    drop = reasons.index("slipping")
    # as soon as the zoom since 7 m moves a ground point 93 px off the centre 5 px: 7.4 m
    assert CLIMB[drop] <= 7.6
    assert math.hypot(p.camera_fixed[0][0] - SHADOW[0], p.camera_fixed[0][1] - SHADOW[1]) < 1.0
    assert not any(m is not None and m.detected for m, _ in out[drop:])   # never again
    # with the robot on the ground too: never the blob once dropped; the paper's detector then
    # takes the robot
    # (the local one finds two blobs this alike too close to call: a real shadow is not one)
    out, p = _fly(cfg, CLIMB, on_ground=[(4.0, 3.0)], fixed=[SHADOW], seed=1)
    reasons = [r for _, r in out]
    drop = reasons.index("slipping") if "slipping" in reasons else 0
    published = [m for m, _ in out[drop:] if m is not None and m.detected]
    assert all(math.hypot(m.u - SHADOW[0], m.v - SHADOW[1]) > 20.0 for m in published)
    if cfg.detector == "paper":
        robot = (CAM.cu + 4.0 * CAM.focal_px / 15.0, CAM.cv + 3.0 * CAM.focal_px / 15.0)
        last = out[-1][0]
        assert last.detected and math.hypot(last.u - robot[0], last.v - robot[1]) < 1.0


@pytest.mark.parametrize("cfg", [PAPER, LOCAL], ids=["paper", "local"])
def test_a_target_on_the_ground_is_kept_through_the_climb(cfg):
    # 93 px off the centre at 15 m, as the shadow; it moves 100 px toward the centre
    out, p = _fly(cfg, CLIMB, on_ground=[(-6.6, 2.4)])
    assert p.slipped_total == 0 and p.camera_fixed == []
    first = next(k for k, (m, _) in enumerate(out) if m is not None and m.detected)
    assert first <= 12   # in view from 8.5 m on (the frame's edge): confirmed in the climb
    assert all(m.detected for m, _ in out[first:])
    assert out[-1][0].u == pytest.approx(CAM.cu - 6.6 * CAM.focal_px / 15.0, abs=1.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_ground_shift_is_not_measured_across_a_zoom(seed):
    # phase correlation measures a shift, and the climb's zoom is none: measured across it,
    # the robot on photographed gravel slipped 2 px within a few frames and was dropped, its
    # place refused where the vehicle then hovered (ground-gravel's mission timed out in the
    # search). The renderer's climb over gravel, the climb check off, no shadow.
    cfg = config_from_dict({
        "sim": {"ground": "gravel", "ground_photo_m": 6.0, "seed": seed, "shadow": False,
                "image_noise_std": 6.0, "blur_sigma_px": 0.7},
        "target": {"xy": [4.0, 3.0], "length_m": 0.5, "width_m": 0.4},
        "vision": {"detector": "local", "confirm_frames": 2, "max_climb_slip_px": 0.0}})
    renderer = Renderer(cfg.camera, cfg.target, cfg.sim, cfg.vehicle)
    p = VisionPipeline(cfg.vision, cfg.camera, cfg.target)
    out = []
    for k, h in enumerate(CLIMB):
        state = VehicleState.at_rest(k / 15, 0.0, 0.0, h)
        img = renderer.render(state, np.random.default_rng([seed, k]))
        out.append(p.process(img, k / 15, h))
    assert p.slipped_total == 0 and p.camera_fixed == []
    u, v, _ = target_truth(cfg.camera, cfg.target, VehicleState.at_rest(3.0, 0.0, 0.0, 15.0))
    assert out[-1].detected and math.hypot(out[-1].u - u, out[-1].v - v) < 1.0


def test_a_descent_is_not_judged():
    # in a descent the vehicle flies onto the target: its drift moves the ground as much as
    # the zoom does, so the check does not judge it; a fixed blob stays tracked
    out, p = _fly(PAPER, CLIMB[::-1][:30], fixed=[SHADOW])
    assert p.slipped_total == 0 and out[-1][0].detected
