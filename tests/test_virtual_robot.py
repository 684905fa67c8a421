"""Virtual robots of section 3.1 (eqs. 3, 9-14) and errata 1 (docs/errata.md)."""
import numpy as np

from flatnav.camera import pixel_to_normalized, project
from flatnav.config import CameraConfig
from flatnav.image_path import ImagePath, line_curve, paper_curve
from flatnav.virtual_robot import (RobotStart, auxiliary_inputs, interaction_matrix,
                                   plan_virtual_robot, unicycle_law)

CAM = CameraConfig()
Z = 15.0


def normalized(u, v):
    return tuple(float(a) for a in pixel_to_normalized(CAM, u, v))


def test_eq11_inverts_eq9():
    rng = np.random.default_rng(3)
    for _ in range(50):
        x_m, y_m = rng.uniform(0.05, 0.8) * rng.choice([-1, 1]), rng.uniform(-0.6, 0.6)
        z = rng.uniform(1, 30)
        theta = rng.normal(size=2)
        numeric = np.linalg.solve(interaction_matrix(x_m, y_m, z), theta)
        assert np.allclose(unicycle_law(x_m, y_m, z, *theta), numeric)


def _paper_path():
    return ImagePath(paper_curve(normalized(280, 200), normalized(220, 120)), 0.0, 15.0)


def test_forward_simulation_of_eq3_with_eqs13_14_matches_the_reference():
    """Integrate the unicycle (eq. 3) driven by eq. 13 with eq. 14, the image point measured
    by projecting the target through the camera model; compare with the planned reference."""
    path = _paper_path()
    start = RobotStart(0.0, 0.0, 0.0, *normalized(280, 200))
    t = np.linspace(0.0, 15.0, 1501)
    ref = plan_virtual_robot("unicycle", "hold", 10.0, 10.0, Z, path, start, t)
    target = np.array([*ref.target_xy, 0.0])

    def f(ti, s):
        x, y, psi = s
        p = project(CAM, target, [x, y, Z], 0.0, 0.0, psi)
        x_m, y_m = normalized(p.u, p.v)
        xs, ys = path.jets(np.array([ti]), 1)
        th_x = auxiliary_inputs(xs.value[0], xs.derivative(1)[0], x_m, 10.0)
        th_y = auxiliary_inputs(ys.value[0], ys.derivative(1)[0], y_m, 10.0)
        v_r, omega_r = unicycle_law(x_m, y_m, Z, th_x, th_y)
        # eq. 3, with omega_r = -psi' because the optical axis points down (docs/frames.md)
        return np.array([v_r * np.cos(psi), v_r * np.sin(psi), -omega_r])

    s = np.array([0.0, 0.0, 0.0])
    h = t[1] - t[0]
    worst = 0.0
    for i in range(len(t) - 1):
        k1 = f(t[i], s)
        k2 = f(t[i] + h / 2, s + h / 2 * k1)
        k3 = f(t[i] + h / 2, s + h / 2 * k2)
        k4 = f(t[i] + h, s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        worst = max(worst, np.hypot(s[0] - ref.x.value[i + 1], s[1] - ref.y.value[i + 1]))
    assert worst < 1e-3
    assert abs(s[2] - ref.yaw.value[-1]) < 1e-4


def test_robot_converges_from_an_offset_start():
    path = _paper_path()
    start = RobotStart(0.0, 0.0, 0.0, *normalized(290, 190))  # 14 px off the path start
    t = np.linspace(0.0, 15.0, 3001)
    ref = plan_virtual_robot("unicycle", "hold", 10.0, 10.0, Z, path, start, t)
    xs, ys = path.jets(t, 0)
    err_px = np.hypot(ref.m_x.value - xs.value, ref.m_y.value - ys.value) * CAM.focal_px
    assert err_px[0] > 10
    assert err_px[t >= 1.0].max() < 0.5
    assert err_px[-1] < 0.05


def test_heading_follows_velocity_eq4():
    path = _paper_path()
    start = RobotStart(1.0, 2.0, 0.4, *normalized(280, 200))
    t = np.linspace(0.0, 15.0, 1501)
    ref = plan_virtual_robot("unicycle", "hold", 10.0, 10.0, Z, path, start, t)
    vx, vy = ref.x.derivative(1), ref.y.derivative(1)
    moving = np.hypot(vx, vy) > 1e-3
    lateral = -vx * np.sin(ref.yaw.value) + vy * np.cos(ref.yaw.value)
    assert np.abs(lateral[moving]).max() < 1e-9  # a unicycle never slides sideways


def test_holonomic_crosses_the_singular_column():
    path = ImagePath(line_curve(normalized(250, 150), normalized(60, 100)), 0.0, 10.0)
    start = RobotStart(0.0, 0.0, 0.0, *normalized(250, 150))
    t = np.linspace(0.0, 10.0, 1001)
    ref = plan_virtual_robot("holonomic", "hold", 10.0, 10.0, Z, path, start, t)
    assert np.all(np.isfinite(ref.x.derivatives())) and np.all(np.isfinite(ref.y.derivatives()))
    assert np.abs(ref.x.derivative(1)).max() < 5.0
    assert np.all(ref.yaw.value == 0.0)
    uni = plan_virtual_robot("unicycle", "hold", 10.0, 10.0, Z, path, start, t)
    with np.errstate(all="ignore"):
        assert np.nanmax(np.abs(uni.yaw.derivative(1))) > 50  # the unicycle explodes there


def test_holonomic_path_yaw_turns_with_the_tangent():
    path = _paper_path()
    start = RobotStart(0.0, 0.0, 0.2, *normalized(280, 200))
    t = np.linspace(0.0, 15.0, 1501)
    ref = plan_virtual_robot("holonomic", "path", 10.0, 10.0, Z, path, start, t)
    assert np.isclose(ref.yaw.value[0], 0.2)
    assert abs(ref.yaw.value[-1] - 0.2) > 1.0
    # yaw' is the derivative of the yaw values (jets are consistent)
    assert np.allclose(np.gradient(ref.yaw.value, t), ref.yaw.derivative(1), atol=2e-3)
