"""The whole-frame tear check (flatnav/tear_check.py) on rendered frames: clean ones pass,
the link's tearing (flatnav/sim/link_faults.py) is refused wherever it starts, a straight
edge across the frame or a blurred frame is not a tear; and both detectors refuse a torn
frame with reason "torn"."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from flatnav.config import CameraConfig, TargetConfig, VisionConfig, config_from_dict
from flatnav.sim.link_faults import LinkFaults, tear_rows
from flatnav.sim.render import Renderer
from flatnav.state import VehicleState
from flatnav.tear_check import is_torn
from flatnav.vision import detect
from flatnav.vision_local import detect_local
from test_vision import scene

CAM, TARGET, VISION = CameraConfig(), TargetConfig(), VisionConfig()
GROUNDS = ("procedural", "grass", "gravel")


def rendered(ground: str, seed: int, altitude: float = 15.0) -> np.ndarray:
    """A clean frame over ``ground`` (the renderer's noise, blur and the drone's shadow)."""
    cfg = config_from_dict({"sim": {"ground": ground, "seed": seed, "image_noise_std": 6.0,
                                    "blur_sigma_px": 0.7},
                            "target": {"xy": [0.3, -0.2], "yaw": 0.4 + seed}})
    state = VehicleState(0.0, 0.0, 0.0, altitude, 0.0, 0.0, 0.0, 0.02, -0.03, 0.1 * seed,
                         0.0, 0.0, 0.0)
    return Renderer(cfg.camera, cfg.target, cfg.sim, cfg.vehicle).render(
        state, np.random.default_rng(seed))


def torn(frame: np.ndarray, r0: int, seed: int) -> np.ndarray:
    """``frame`` torn from row ``r0`` as the link tears it (one shift, per-line jitter)."""
    rng = np.random.default_rng(seed)
    h, w = frame.shape
    img = frame.copy()
    tear_rows(img, r0, int(rng.integers(-w // 4, w // 4 + 1)), rng.integers(-3, 4, h - r0))
    return img


@pytest.mark.parametrize("ground", GROUNDS)
@pytest.mark.parametrize("altitude", [15.0, 3.0])
def test_clean_rendered_frames_pass(ground, altitude):
    for seed in range(3):
        assert not is_torn(rendered(ground, seed, altitude), VISION), (ground, seed)


# the bottom 40 rows only (r0 = 200) on the photographs; on the smooth procedural soil fewer
# pairs are seen misaligned, and a tear needs more rows (flatnav/tear_check.py)
@pytest.mark.parametrize("ground, r0", [(g, r0) for g in GROUNDS for r0 in (0, 60)]
                         + [(g, r0) for g in ("grass", "gravel") for r0 in (150, 200)])
def test_torn_frames_are_refused(ground, r0):
    for seed in range(3):
        assert is_torn(torn(rendered(ground, seed), r0, seed), VISION), (ground, r0, seed)


def test_link_corruption_that_tears_is_refused():
    # corrupt's own draws, for seeds whose corruption is the tearing alone
    frame, h = rendered("grass", 1), CAM.height
    refused = 0
    seeds = [s for s in range(200) if _tear_only(s, h)][:12]
    assert len(seeds) == 12
    for s in seeds:
        refused += is_torn(LinkFaults.corrupt(frame, np.random.default_rng(s)), VISION)
    assert refused == len(seeds)


def _tear_only(seed: int, h: int) -> bool:
    """True when ``LinkFaults.corrupt`` with this seed only tears, from above the last 40
    rows (a tear in fewer can be missed: flatnav/tear_check.py)."""
    rng = np.random.default_rng(seed)
    kinds = rng.permutation(3)[:rng.integers(1, 4)]
    return list(kinds) == [1] and int(rng.integers(0, h - 1)) < h - 40


def _edge_frame(angle_deg: float, band_px: float | None, seed: int) -> np.ndarray:
    """Light ground with one straight dark edge (or a dark band ``band_px`` wide) across
    the whole frame at ``angle_deg`` from the rows, anti-aliased, blurred and noisy."""
    h, w, ss = CAM.height, CAM.width, 8
    rng = np.random.default_rng(seed)
    ys, xs = np.mgrid[0:h * ss, 0:w * ss] / ss
    a = math.radians(angle_deg)
    dist = (xs - w / 2) * math.sin(a) - (ys - h / 2) * math.cos(a)
    dark = dist > 0 if band_px is None else np.abs(dist) < band_px / 2
    cover = cv2.resize(dark.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
    img = 180.0 - 150.0 * cover
    img = cv2.GaussianBlur(img, (0, 0), 0.7) + rng.normal(0.0, 6.0, (h, w))
    return np.clip(img, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("angle", [3.0, 9.5, 20.0, 45.0, 70.0, 90.0, 135.0, 170.0])
@pytest.mark.parametrize("band_px", [None, 4.0, 30.0])
def test_a_straight_edge_is_not_a_tear(angle, band_px):
    assert not is_torn(_edge_frame(angle, band_px, 1), VISION)


@pytest.mark.parametrize("sigma", [1.5, 3.0, 6.0])
def test_a_blurred_frame_is_not_a_tear(sigma):
    for ground in GROUNDS:
        frame = cv2.GaussianBlur(rendered(ground, 2), (0, 0), sigma)
        assert not is_torn(frame, VISION), (ground, sigma)


def test_both_detectors_refuse_a_torn_frame():
    frame = scene(np.random.default_rng(2), 15.0, (150.0, 100.0), noise=2.0)
    local = VisionConfig(detector="local")
    assert detect(frame, 15.0, VISION, CAM, TARGET).detected
    assert detect_local(frame, 15.0, local, CAM, TARGET).detected
    # torn below the target: the rows across it are whole, the frame is not
    bad = torn(frame, 160, 4)
    assert detect(bad, 15.0, VISION, CAM, TARGET).reason == "torn"
    assert detect_local(bad, 15.0, local, CAM, TARGET).reason == "torn"
