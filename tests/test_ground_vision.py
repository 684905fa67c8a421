"""Vision on photographed ground (flatnav/sim/ground.py, flatnav/vision_local.py), at 15 m.

Held out from the tuning (docs/vision.md, "The split"): the local detector's defaults were
tuned on grass and gravel, photographs 6 and 20 m wide, sequence seeds 0-7
(tests/ground_sequences.py). Here the seeds
(100-103: other photograph placements and rotations, target poses and headings, drift and
noise) and the photograph's width (5 m) are new, and brick was never used.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from flatnav.config import config_from_dict
from flatnav.sim.ground import PHOTOS, PhotoGround, load_ground_photo
from flatnav.sim.render import Renderer
from flatnav.state import VehicleState
from ground_sequences import run_sequence

HELD_OUT_SEEDS = (100, 101, 102, 103)
HELD_OUT_PHOTO_M = 5.0


@pytest.fixture(scope="module", params=("grass", "gravel", "brick"))   # moon: docs/vision.md
def ground_run(request):
    runs = [run_sequence(request.param, s, photo_m=HELD_OUT_PHOTO_M,
                         overrides={"confirm_frames": 2}) for s in HELD_OUT_SEEDS]
    return request.param, runs


def test_detects_95_percent_of_visible_frames(ground_run):
    ground, runs = ground_run
    visible, detected = sum(r.visible for r in runs), sum(r.detected for r in runs)
    assert visible > 200
    assert detected / visible >= 0.95, f"{ground}: {detected} of {visible}"


def test_no_detection_beyond_3_px(ground_run):
    ground, runs = ground_run
    assert max(r.max_err_px for r in runs) <= 3.0
    assert sum(r.corrupted_far for r in runs) == 0


def test_torn_frames_are_never_detections(ground_run):
    ground, runs = ground_run
    assert sum(r.torn for r in runs) >= 10
    assert sum(r.torn_detected for r in runs) == 0


def test_without_the_dark_core_and_the_depth_the_shadow_is_a_rival():
    # the check can fail: the same sequences without the core (every blob pixel counts as
    # core) and without the depth against the blob's own surround (neither gate nor score)
    # see the drone's shadow as a rival of the robot -- too close to call, or a tentative
    # track moved between them -- and lose half the detections; either alone is enough
    # (each removed alone keeps 94 % or more); the other rules still keep every detection
    # on the robot, judged frame by frame (evidence_frames 1: over frames the shadow, which
    # follows the camera and scores the same in every frame, would win outright)
    runs = [run_sequence("gravel", s, photo_m=HELD_OUT_PHOTO_M,
                         overrides={"confirm_frames": 2, "core_ratio": 1.0,
                                    "depth_weight": 0.0, "max_depth": 1.0,
                                    "evidence_frames": 1})
            for s in HELD_OUT_SEEDS[:2]]
    assert sum(r.detected for r in runs) < 0.9 * sum(r.visible for r in runs)
    assert max(r.max_err_px for r in runs) <= 3.0


def test_photographs_are_bundled_and_unknown_kinds_refused():
    for kind in PHOTOS:
        photo = load_ground_photo(kind)
        assert photo.dtype == np.uint8 and photo.ndim == 2 and photo.std() > 10
    with pytest.raises(ValueError, match="unknown ground photograph"):
        load_ground_photo("sand")


def test_pyramid_level_follows_the_pixel_footprint():
    g = PhotoGround(load_ground_photo("grass"), 6.0, 1)
    texel = 6.0 / 512
    assert g.level_for(texel / 4) == 0
    assert g.level_for(texel) == 0
    assert g.level_for(8 * texel) == 3
    assert g.level_for(1e3) == len(g.levels) - 1


def test_placement_depends_on_the_seed_and_is_repeatable():
    def frame(seed):
        cfg = config_from_dict({"sim": {"ground": "gravel", "seed": seed, "image_noise_std": 0.0}})
        r = Renderer(cfg.camera, cfg.target, cfg.sim, cfg.vehicle)
        return r.render(VehicleState.at_rest(0.0, 0.0, 0.0, 15.0), np.random.default_rng(0))
    a, b, c = frame(1), frame(1), frame(2)
    assert np.array_equal(a, b)
    assert np.abs(a.astype(int) - c.astype(int)).mean() > 5.0


def test_blur_smooths_the_frame():
    def frame(blur):
        cfg = config_from_dict({"sim": {"ground": "grass", "blur_sigma_px": blur,
                                        "image_noise_std": 0.0}})
        r = Renderer(cfg.camera, cfg.target, cfg.sim, cfg.vehicle)
        return r.render(VehicleState.at_rest(0.0, 8.0, -6.0, 15.0), np.random.default_rng(0))
    sharp, blurred = frame(0.0).astype(float), frame(1.5).astype(float)
    assert np.abs(np.diff(blurred, axis=1)).mean() < 0.7 * np.abs(np.diff(sharp, axis=1)).mean()
    assert math.isclose(blurred.mean(), sharp.mean(), rel_tol=0.02)


def test_clutter_is_seeded_and_none_leaves_the_photograph_as_it_was():
    photo = load_ground_photo("gravel")
    plain = PhotoGround(photo, 20.0, 3).levels[0]
    assert np.array_equal(PhotoGround(photo, 20.0, 3, clutter=0.0).levels[0], plain)
    a, b = (PhotoGround(photo, 20.0, 3, clutter=1.0).levels[0] for _ in range(2))
    other = PhotoGround(photo, 20.0, 4, clutter=1.0).levels[0]
    assert np.array_equal(a, b)
    assert 0.02 < np.mean(a < plain - 10.0) < 0.5   # stones, tufts, gaps, dark objects
    assert not np.array_equal(a, other)


def test_evidence_over_frames_acquires_what_single_frames_cannot_tell_apart():
    # tuning set (grass photographed 30 m wide, seed 1: docs/vision.md, "Evidence over
    # frames"): frame by frame a tuft scores within the margin of the robot and most frames
    # are ambiguous; judged by its mean over 10 searches the robot stands apart within the
    # first 10 frames (frame 0 is torn by the link and refused since the whole-frame tear
    # check: the evidence starts a frame later, and the robot is confirmed at frame 10, not 2)
    over_frames = run_sequence("grass", 1, photo_m=30.0, overrides={"confirm_frames": 3})
    frame_alone = run_sequence("grass", 1, photo_m=30.0,
                               overrides={"confirm_frames": 3, "evidence_frames": 1})
    assert over_frames.detected >= 0.85 * over_frames.visible
    assert over_frames.far == 0 and over_frames.torn_detected == 0
    assert frame_alone.detected < 0.5 * frame_alone.visible
