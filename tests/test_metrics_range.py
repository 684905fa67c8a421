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
