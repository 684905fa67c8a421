"""Step 1 end to end on the scenarios (issue: planner)."""
import numpy as np

from flatnav_app.cli import plan_from_scenario
from flatnav.feasibility import attitude_from_acceleration
from flatnav.messages import PLANNER_PLAN, decode, encode
from flatnav.planner import plan_message
from services.scenarios import load_scenario


def _plan(name):
    return plan_from_scenario(load_scenario(name)[1])


def test_paper_plan_is_feasible_and_robot_follows_the_path():
    p = _plan("paper")
    assert p.feasible
    assert np.allclose([p.image_u[0], p.image_v[0]], [280, 200])
    assert np.allclose([p.image_u[-1], p.image_v[-1]], [220, 120])
    err = np.hypot(p.robot_u - p.image_u, p.robot_v - p.image_v)
    assert err[p.t >= p.t[0] + 1.0].max() < 0.5 and err[-1] < 0.05
    assert p.x.shape[0] == 5 and p.yaw.shape[0] == 3
    # the robot turns: errata 4's yaw coupling is real on this path
    assert abs(np.degrees(p.yaw[0, -1])) > 10


def test_experiment_is_refused_with_the_three_reasons():
    p = _plan("paper-experiment")
    assert not p.feasible
    failed = {c.name: c for c in p.failed()}
    assert {"frame", "singularity", "tilt"} <= set(failed)
    assert np.isclose(failed["frame"].value, -24.0) and "-24.0" in failed["frame"].detail
    assert "singular column" in failed["singularity"].detail
    assert 0.66 < failed["singularity"].t < 2.0
    assert failed["tilt"].value > 30.0 and failed["tilt"].t is not None


def test_landing_ends_at_the_centre_with_the_holonomic_robot():
    p = _plan("landing")
    assert p.feasible and p.robot["kind"] == "holonomic"
    assert np.allclose([p.image_u[-1], p.image_v[-1]], [160, 120])
    assert np.isclose(p.z[0, -1], 1.0)
    assert next(c for c in p.checks if c.name == "descent_view").ok


def test_descent_with_the_path_warns_that_the_target_leaves_the_view():
    p = _plan("paper-descent")
    assert p.feasible  # a warning, not a refusal
    view = next(c for c in p.checks if c.name == "descent_view")
    assert not view.ok and view.level == "warning"


def test_tilt_of_eq28_against_a_forward_simulation_of_eq27():
    """Fly eq. 27 with the attitude of eq. 28 held constant: the acceleration is the one asked."""
    g = 9.81
    for ax, ay, az, psi in [(1.0, -0.5, 0.3, 0.0), (-2.0, 1.5, -0.4, 0.9), (0.3, 2.2, 0.0, -2.5)]:
        theta, phi, u1 = attitude_from_acceleration(ax, ay, az, psi, g)
        nu_z = az
        vx = vy = 0.0
        dt, T = 1e-3, 1.0
        for _ in range(int(T / dt)):  # eq. 27, first two lines
            accx = (nu_z + g) * (np.tan(theta) * np.cos(psi) + np.tan(phi) / np.cos(theta) * np.sin(psi))
            accy = (nu_z + g) * (np.tan(theta) * np.sin(psi) - np.tan(phi) / np.cos(theta) * np.cos(psi))
            vx += accx * dt
            vy += accy * dt
        assert np.isclose(vx, ax * T, rtol=1e-9) and np.isclose(vy, ay * T, rtol=1e-9)
        # eq. 15: u1 is the norm of the specific force
        assert np.isclose(u1, np.sqrt(ax**2 + ay**2 + (az + g) ** 2))


def test_plan_message_round_trips_through_its_schema():
    msg = plan_message(_plan("paper"))
    back = decode(PLANNER_PLAN, encode(msg))
    assert back.feasible is True and len(back.reference.t) == len(back.reference.x)
    assert len(back.reference.derivatives.x) == 4
    # an infeasible plan still encodes (non-finite values become null)
    bad = plan_message(_plan("paper-experiment"))
    assert decode(PLANNER_PLAN, encode(bad)).feasible is False


def _crossing(robot):
    """paper, the target first seen left of the singular column (u = 160 px): its path to
    (220, 120) px crosses it."""
    from msgspec.structs import replace

    cfg = load_scenario("paper")[1]
    cfg = replace(cfg, path=replace(cfg.path, start_px=(100.0, 200.0)),
                  planner=replace(cfg.planner, robot=robot))
    return plan_from_scenario(cfg)


def test_auto_flies_a_path_the_unicycle_cannot_on_the_holonomic_robot():
    refused = _crossing("unicycle")
    assert not refused.feasible and {"singularity", "finite"} == {c.name for c in refused.failed()}
    p = _crossing("auto")
    assert p.feasible and p.robot["kind"] == "holonomic" and p.robot["yaw_mode"] == "hold"
    switched = next(c for c in p.checks if c.name == "robot")
    assert switched.level == "warning" and "singular column" in switched.detail
    assert np.array_equal(p.x, _crossing("holonomic").x)


def test_auto_keeps_the_unicycle_where_it_can_fly_byte_for_byte():
    from msgspec.structs import replace

    cfg = load_scenario("paper")[1]
    auto = plan_from_scenario(replace(cfg, planner=replace(cfg.planner, robot="auto")))
    assert auto.robot["kind"] == "unicycle" and "robot" not in {c.name for c in auto.checks}
    assert encode(plan_message(auto)) == encode(plan_message(plan_from_scenario(cfg)))
