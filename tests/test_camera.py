"""Camera model of eq. 5 and the frames of docs/frames.md."""
import numpy as np

from flatnav.camera import (ground_point, normalized_to_pixel, pixel_to_normalized, project,
                            project_nadir)
from flatnav.config import CameraConfig

CAM = CameraConfig()


def test_eq5_round_trip():
    x_m, y_m = pixel_to_normalized(CAM, 280.0, 200.0)
    assert (x_m, y_m) == (0.6, 0.4)
    assert np.allclose(normalized_to_pixel(CAM, x_m, y_m), (280.0, 200.0))


def test_nadir_axes():
    # Camera x_c is the heading, y_c to the right of it, z_c down.
    p = project(CAM, [1.0, 0.0, 0.0], [0.0, 0.0, 10.0], 0.0, 0.0, 0.0)
    assert np.isclose(p.u, 160 + 20) and np.isclose(p.v, 120) and p.depth == 10.0 and p.visible
    p = project(CAM, [0.0, -1.0, 0.0], [0.0, 0.0, 10.0], 0.0, 0.0, 0.0)  # to the right
    assert np.isclose(p.u, 160) and np.isclose(p.v, 140)
    p = project(CAM, [0.0, 1.0, 0.0], [0.0, 0.0, 10.0], 0.0, 0.0, np.pi / 2)  # yawed left
    assert np.isclose(p.u, 180) and np.isclose(p.v, 120)


def test_gimbal_ignores_tilt_body_mount_does_not():
    body = CameraConfig(mount="body")
    level = project(CAM, [3.0, 2.0, 0.0], [0.0, 0.0, 15.0], 0.2, -0.1, 0.4)
    ref = project(CAM, [3.0, 2.0, 0.0], [0.0, 0.0, 15.0], 0.0, 0.0, 0.4)
    tilted = project(body, [3.0, 2.0, 0.0], [0.0, 0.0, 15.0], 0.2, -0.1, 0.4)
    assert np.isclose(level.u, ref.u) and np.isclose(level.v, ref.v)
    assert abs(tilted.u - ref.u) > 5 or abs(tilted.v - ref.v) > 5


def test_ground_point_inverts_projection():
    for mount in ("nadir", "body"):
        cam = CameraConfig(mount=mount)
        pose = ([1.0, -2.0, 12.0], 0.05, -0.08, 1.1)
        p = project(cam, [4.0, -7.0, 0.0], *pose)
        g = ground_point(cam, p.u, p.v, *pose)
        assert np.allclose(g, [4.0, -7.0, 0.0])


def test_behind_and_outside():
    assert not project(CAM, [0.0, 0.0, 20.0], [0.0, 0.0, 10.0], 0, 0, 0).visible
    assert not project(CAM, [30.0, 0.0, 0.0], [0.0, 0.0, 10.0], 0, 0, 0).visible


def test_vectorized_nadir_matches_project():
    u, v = project_nadir(CAM, (9.0, -6.0), np.array([0.0, 1.0]), np.array([0.0, -1.0]), 15.0,
                         np.array([0.0, 0.3]))
    for i, (x, y, yaw) in enumerate([(0, 0, 0), (1, -1, 0.3)]):
        p = project(CAM, [9.0, -6.0, 0.0], [x, y, 15.0], 0, 0, yaw)
        assert np.isclose(u[i], p.u) and np.isclose(v[i], p.v)
