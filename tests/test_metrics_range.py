"""flatnav/metrics.py's max_range_m: how far from the target the vehicle ever was, measured
on the truth even when no plan was made (a flyaway in the search aborts with no tracking
error to show it)."""
import math

import pytest

from flatnav.config import Config
from flatnav.messages import SIM_STATE
from flatnav.metrics import compute_metrics
from flatnav.state import VehicleState


def test_the_farthest_the_vehicle_went_from_the_target_with_no_plan():
    cfg = Config()
    tx, ty = cfg.target.xy
    states = [VehicleState.at_rest(0.01 * k, tx + 3.0 * k, ty - 4.0 * k, 15.0) for k in range(4)]
    m = compute_metrics(cfg, {SIM_STATE.key: states}, 1.0)
    assert m["max_range_m"] == pytest.approx(math.hypot(9.0, 12.0))
    assert m["rms_xy_m"] is None   # no plan: no tracking error


def test_the_plans_target_against_the_true_one():
    """A plan made from a wrong blob: its target metres from the true one; the right one
    centimetres (tests/fixtures/planner.mcap's plan, its config's target)."""
    from msgspec.structs import replace

    from flatnav.config import config_from_dict
    from flatnav.messages import PLANNER_PLAN
    from services.mcap_log import load_messages, read_log, recorded_config
    from conftest import FIXTURES

    log = read_log(FIXTURES / "planner.mcap")
    config, prefix = recorded_config(log)
    cfg = config_from_dict(config)
    msgs = load_messages(log, prefix)
    plan = msgs[PLANNER_PLAN.key][0]
    states = [VehicleState.at_rest(plan.t, 0.0, 0.0, 15.0)]
    right = compute_metrics(cfg, {SIM_STATE.key: states, PLANNER_PLAN.key: [plan]}, 1.0)
    assert right["plan_target_m"] < 0.05
    tx, ty = plan.virtual_robot.target_xy
    wrong = replace(plan, virtual_robot=replace(plan.virtual_robot,
                                                target_xy=(tx + 1.2, ty - 1.6)))
    m = compute_metrics(cfg, {SIM_STATE.key: states, PLANNER_PLAN.key: [wrong]}, 1.0)
    assert m["plan_target_m"] == pytest.approx(math.hypot(tx + 1.2 - cfg.target.xy[0],
                                                          ty - 1.6 - cfg.target.xy[1]))
    assert m["plan_target_m"] > 1.9
    assert compute_metrics(cfg, {PLANNER_PLAN.key: [plan]}, 1.0)["plan_target_m"] is None
