"""Rendered frames against the camera model of eq. 5 (flatnav/sim/render.py)."""

import math
import time

import cv2
import numpy as np
import pytest

from flatnav.config import CameraConfig, SimConfig, TargetConfig, VehicleConfig, VisionConfig
from flatnav.sim.render import Renderer, target_truth
from flatnav.state import VehicleState

CAM, TARGET, VEHICLE = CameraConfig(), TargetConfig(), VehicleConfig()
THRESHOLD = VisionConfig().threshold
QUIET = SimConfig(image_noise_std=0.0, shadow=False)


@pytest.fixture(scope="module")
def quiet():
    return Renderer(CAM, TARGET, QUIET, VEHICLE)


@pytest.fixture(scope="module")
def shadowed():
    return Renderer(CAM, TARGET, SimConfig(image_noise_std=0.0, shadow=True), VEHICLE)


def pose(x, y, z, yaw=0.0, roll=0.0, pitch=0.0) -> VehicleState:
    return VehicleState(0.0, x, y, z, 0.0, 0.0, 0.0, roll, pitch, yaw, 0.0, 0.0, 0.0)


def looking_at_target(du, dv, z, yaw=0.0) -> VehicleState:
    """A nadir pose from which the target is seen at about (cu + du, cv + dv)."""
    # x_c = (cos psi, sin psi), y_c = (sin psi, -cos psi); target = p + z (x_m x_c + y_m y_c)
    xm, ym = du / CAM.focal_px, dv / CAM.focal_px
    c, s = math.cos(yaw), math.sin(yaw)
    tx, ty = TARGET.xy
    return pose(tx - z * (xm * c + ym * s), ty - z * (xm * s - ym * c), z, yaw)


def dark_blobs(img):
    """[(area, u, v)] of the dark components, largest first."""
    n, _, stats, cents = cv2.connectedComponentsWithStats((img < THRESHOLD).astype(np.uint8), 8)
    blobs = [(int(stats[i, cv2.CC_STAT_AREA]), cents[i][0], cents[i][1]) for i in range(1, n)]
    return sorted(blobs, reverse=True)


def expected_area(z):
    return TARGET.length_m * TARGET.width_m * (CAM.focal_px / z) ** 2


@pytest.mark.parametrize("du, dv, yaw", [(60, 40, 0.0), (-80, 55, 0.7), (100, -70, -2.0),
                                         (3.3, -2.7, 2.5)])
def test_target_centroid_and_area_at_15m(quiet, du, dv, yaw):
    s = looking_at_target(du, dv, 15.0, yaw)
    u, v, visible = target_truth(CAM, TARGET, s)
    assert visible
    assert (u, v) == pytest.approx((CAM.cu + du, CAM.cv + dv), abs=1e-9)
    blobs = dark_blobs(quiet.render(s, np.random.default_rng(0)))
    assert len(blobs) == 1
    area, bu, bv = blobs[0]
    assert math.hypot(bu - u, bv - v) < 1.0
    assert area == pytest.approx(expected_area(15.0), rel=0.15)


@pytest.mark.parametrize("z", [1.0, 3.0, 8.0])
def test_target_scales_with_altitude(quiet, z):
    s = looking_at_target(10.0, -5.0, z, 0.4)
    u, v, _ = target_truth(CAM, TARGET, s)
    area, bu, bv = dark_blobs(quiet.render(s, np.random.default_rng(0)))[0]
    assert math.hypot(bu - u, bv - v) < 1.0
    assert area == pytest.approx(expected_area(z), rel=0.05)


def test_yaw_rotates_target_image_about_principal_point(quiet):
    s0 = looking_at_target(90.0, 20.0, 15.0, 0.2)
    angles, radii = [], []
    for dyaw in (0.0, 0.5):
        s = pose(s0.x, s0.y, s0.z, s0.yaw + dyaw)
        _, bu, bv = dark_blobs(quiet.render(s, np.random.default_rng(0)))[0]
        angles.append(math.atan2(bv - CAM.cv, bu - CAM.cu))
        radii.append(math.hypot(bu - CAM.cu, bv - CAM.cv))
    # yaw about world z (up) turns the image about the optical axis (down): +dyaw in (u, v)
    assert angles[1] - angles[0] == pytest.approx(0.5, abs=0.02)
    assert radii[1] == pytest.approx(radii[0], abs=1.0)


def test_body_mounted_camera_tilt(quiet):
    cam = CameraConfig(mount="body")
    r = Renderer(cam, TARGET, QUIET, VEHICLE)
    s0 = looking_at_target(-20.0, 10.0, 12.0, 0.3)
    s = pose(s0.x, s0.y, s0.z, s0.yaw, roll=0.15, pitch=-0.2)
    u, v, visible = target_truth(cam, TARGET, s)
    assert visible and math.hypot(u - 140.0, v - 130.0) > 20.0   # the tilt moved it
    area, bu, bv = dark_blobs(r.render(s, np.random.default_rng(0)))[0]
    assert math.hypot(bu - u, bv - v) < 1.0


def test_target_out_of_view_gives_no_dark_blob(quiet):
    s = looking_at_target(400.0, 0.0, 15.0)
    assert not target_truth(CAM, TARGET, s)[2]
    img = quiet.render(s, np.random.default_rng(0))
    assert np.count_nonzero(img < THRESHOLD) == 0
    assert img.min() >= 100   # bare soil is light


def test_frame_format_and_noise():
    r = Renderer(CAM, TARGET, SimConfig(image_noise_std=4.0, shadow=False), VEHICLE)
    s = looking_at_target(400.0, 0.0, 15.0)
    clean = Renderer(CAM, TARGET, QUIET, VEHICLE).render(s, np.random.default_rng(0))
    noisy = r.render(s, np.random.default_rng(0))
    assert noisy.shape == (CAM.height, CAM.width) and noisy.dtype == np.uint8
    assert np.std(noisy.astype(float) - clean) == pytest.approx(4.0, rel=0.05)


def test_seeds():
    s = looking_at_target(0.0, 0.0, 10.0)
    a = Renderer(CAM, TARGET, SimConfig(seed=3), VEHICLE)
    b = Renderer(CAM, TARGET, SimConfig(seed=3), VEHICLE)
    c = Renderer(CAM, TARGET, SimConfig(seed=4, image_noise_std=0.0), VEHICLE)
    fa = a.render(s, np.random.default_rng(7))
    np.testing.assert_array_equal(fa, b.render(s, np.random.default_rng(7)))
    assert not np.array_equal(fa, a.render(s, np.random.default_rng(8)))   # noise follows rng
    fc = c.render(s, np.random.default_rng(7))
    terrain = fa > THRESHOLD
    assert np.mean(np.abs(fa[terrain].astype(float) - fc[terrain])) > 5.0   # another terrain


def shadow_point(s: VehicleState, sim: SimConfig):
    el, az = math.radians(sim.sun_elevation_deg), math.radians(sim.sun_azimuth_deg)
    d = s.z / math.tan(el)
    return s.x - d * math.cos(az), s.y - d * math.sin(az)


@pytest.mark.parametrize("z, yaw", [(15.0, 0.0), (5.0, 1.2), (2.0, -2.5)])
def test_shadow_is_offset_from_nadir(quiet, shadowed, z, yaw):
    s = pose(-30.0, 20.0, z, yaw)   # far from the target
    darkening = (quiet.render(s, np.random.default_rng(0)).astype(float)
                 - shadowed.render(s, np.random.default_rng(0)))
    assert darkening.min() >= -1.0 and darkening.max() > 20.0
    vv, uu = np.mgrid[0:CAM.height, 0:CAM.width]
    cu, cv = (np.sum(uu * darkening) / darkening.sum(), np.sum(vv * darkening) / darkening.sum())
    sx, sy = shadow_point(s, SimConfig())
    from flatnav.camera import project
    p = project(CAM, (sx, sy, 0.0), (s.x, s.y, s.z), s.roll, s.pitch, s.yaw)
    assert math.hypot(cu - p.u, cv - p.v) < 1.5
    assert math.hypot(p.u - CAM.cu, p.v - CAM.cv) == pytest.approx(
        CAM.focal_px / math.tan(math.radians(SimConfig().sun_elevation_deg)), rel=1e-6)


@pytest.mark.parametrize("yaw", np.linspace(-math.pi, math.pi, 9))
def test_shadow_in_view_and_dark_at_any_yaw(shadowed, yaw):
    for z in (1.0, 15.0):
        s = pose(-30.0, 20.0, z, yaw)
        img = shadowed.render(s, np.random.default_rng(0))
        blobs = dark_blobs(img)
        assert blobs, f"no dark shadow at z={z}, yaw={yaw}"
        if z == 1.0:   # as dark as the target: the vision's opening and size test must act
            assert blobs[0][0] > 0.05 * expected_area(z)


def test_fine_terrain_near_target_adds_detail_only(quiet):
    """Low over the target the fine layer is used: same large-scale soil, more grain."""
    far = Renderer(CAM, TargetConfig(xy=(60.0, 60.0)), QUIET, VEHICLE)   # same coarse terrain
    s = looking_at_target(400.0, 0.0, 1.5)
    fine, coarse = (r.render(s, np.random.default_rng(0)).astype(np.float32) for r in (quiet, far))
    blur = lambda im: cv2.GaussianBlur(im, (0, 0), 40.0)   # 30 cm: the coarse octaves
    assert np.mean(np.abs(blur(fine) - blur(coarse))) < 1.5
    grain = lambda im: np.var(cv2.Laplacian(im, cv2.CV_32F))
    assert grain(fine) > 2.5 * grain(coarse)


def test_shadow_can_be_turned_off(quiet):
    img = quiet.render(pose(-30.0, 20.0, 2.0), np.random.default_rng(0))
    assert np.count_nonzero(img < THRESHOLD) == 0


def bench_render(frames: int = 300) -> float:
    """Milliseconds per frame (defaults: 15 m, shadow and noise on). Not a test."""
    r = Renderer(CAM, TARGET, SimConfig(), VEHICLE)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for k in range(frames):
        r.render(pose(4.0 + 0.01 * k, -3.0, 15.0, 0.3 + 0.002 * k, 0.02, -0.03), rng)
    return (time.perf_counter() - t0) / frames * 1e3
