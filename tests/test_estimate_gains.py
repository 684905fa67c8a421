"""The lateral gains flown on the estimate (flatnav.control.pole_gains, for_state;
control.estimate_pole_rad_s, docs/errata.md #7): Table 1 on the truth, (s + a)^4 on the
estimate, and what a velocity error in the state does to the vehicle under each."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from flatnav.config import Config, ControlConfig, VehicleConfig
from flatnav.control import compute_command, for_state, pole_gains, reference_time
from flatnav.dynamics import step
from flatnav.state import ReferenceSample, VehicleState
from services.bus import InprocBus
from services.control.node import ControlNode

TABLE1 = (4.0, 6.0, 4.0, 1.0)
VEHICLE = VehicleConfig()


def test_pole_gains_place_four_poles_and_give_table1_at_one():
    assert pole_gains(1.0) == TABLE1
    for a in (0.7, 1.5, 2.0):
        roots = np.roots([1.0, *pole_gains(a)])
        assert np.allclose(roots, -a, atol=1e-3 * a)


def test_truth_keeps_the_configured_gains_and_the_estimate_gets_its_poles():
    cfg = ControlConfig()
    assert cfg.k2 == cfg.k3 == TABLE1
    assert for_state(cfg, "truth") is cfg
    est = for_state(cfg, "estimate")
    assert est.k2 == est.k3 == pole_gains(cfg.estimate_pole_rad_s)
    assert msgspec.structs.replace(est, k2=cfg.k2, k3=cfg.k3) == cfg   # nothing else moves
    table1 = msgspec.structs.replace(cfg, estimate_pole_rad_s=None)
    assert for_state(table1, "estimate") is table1


def test_the_pole_is_bounded_in_the_config():
    with pytest.raises(msgspec.ValidationError):
        msgspec.convert({"estimate_pole_rad_s": 20.0}, ControlConfig)
    with pytest.raises(msgspec.ValidationError):
        msgspec.convert({"estimate_pole_rad_s": 0.0}, ControlConfig)


@pytest.mark.parametrize("state, gains", [("truth", TABLE1),
                                          ("estimate", (6.0, 13.5, 13.5, 5.0625))])
def test_the_control_node_flies_the_gains_of_its_state(state, gains):
    node = ControlNode(Config(), InprocBus(f"gains-{state}"), state=state)
    assert node.commander.cfg.control.k2 == node.commander.cfg.control.k3 == gains


def _offset_under_velocity_error(cfg: ControlConfig, dv: float, duration_s: float) -> float:
    """Hover at the origin on a state whose vx reads ``dv`` too high (a biased estimate):
    the vehicle's x at the end, eq. 1 at 1 kHz under the command held for 1/rate_hz."""
    hold = round(1.0 / (cfg.rate_hz * 0.001))
    s = (0.0, 0.0, 15.0) + (0.0,) * 9
    for k in range(round(duration_s / 0.001)):
        t = k * 0.001
        if k % hold == 0:
            truth = VehicleState.from_vector(t, s)
            seen = msgspec.structs.replace(truth, vx=truth.vx + dv)
            rt = reference_time(cfg, t)
            ref = ReferenceSample(rt, (0.0,) * 5, (0.0,) * 5, (15.0, 0.0, 0.0, 0.0, 0.0),
                                  (0.0, 0.0, 0.0))
            out = compute_command(cfg, VEHICLE, seen, ref)
            assert out.valid, out.reason
        s = step(VEHICLE, s, out.thrust, 0.001)
    return s[0]


@pytest.mark.parametrize("a, ratio", [(None, 4.0), (1.5, 4.0 / 1.5)])
def test_a_steady_velocity_error_holds_the_vehicle_k3_over_k4_times_it_off(a, ratio):
    """x settles where k3 (0 - (v + dv)) + k4 (0 - x) = 0: x = -(k3 / k4) dv, 4 dv with
    Table 1 (2 cm for 5 mm/s, docs/flying.md) and 4 dv / a with the estimate's poles."""
    cfg = for_state(msgspec.structs.replace(ControlConfig(), estimate_pole_rad_s=a), "estimate")
    dv = 0.005
    x = _offset_under_velocity_error(cfg, dv, duration_s=20.0 if a else 30.0)
    assert math.isclose(x, -ratio * dv, rel_tol=0.02)
