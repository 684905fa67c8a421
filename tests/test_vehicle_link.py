"""The vehicle's end of the command link (flatnav/vehicle_link.py): hold, loss, gaps."""

from __future__ import annotations

from flatnav.config import config_from_dict
from flatnav.control import failsafe_command
from flatnav.state import VehicleState
from flatnav.vehicle_link import NO_THRUST, VehicleLink

CFG = config_from_dict({"faults": {"command_gaps": [{"start_s": 2.0, "duration_s": 0.5}]}})
LOSS = CFG.sim.link_loss_s
CMD = (1.0, 1.1, 1.2, 1.3)


def _at(t: float) -> VehicleState:
    return VehicleState(t, 0.0, 0.0, 15.0, 0.2, 0.0, -0.1, 0.05, -0.03, 0.0, 0.1, 0.0, 0.0)


def _level(t: float):
    return failsafe_command(CFG.control, CFG.vehicle, _at(t)).thrust


def test_on_the_ground_until_the_first_command():
    link = VehicleLink(CFG)
    assert link.step(_at(0.0)).thrust == NO_THRUST
    assert link.step(_at(0.01), 0.01, CMD).thrust == CMD


def test_holds_the_latest_command_until_it_is_older_than_link_loss_s():
    link = VehicleLink(CFG)
    link.step(_at(1.0), 1.0, CMD)
    held = link.step(_at(1.0 + LOSS - 0.01))
    assert held.thrust == CMD and not held.lost
    lost = link.step(_at(1.0 + LOSS + 0.01))
    assert lost.lost and lost.thrust == _level(1.0 + LOSS + 0.01)
    back = link.step(_at(1.4), 1.4, (2.0,) * 4)
    assert not back.lost and back.thrust == (2.0,) * 4


def test_a_scheduled_gap_drops_every_command_computed_inside_it():
    link = VehicleLink(CFG)
    link.step(_at(1.99), 1.99, CMD)
    steps = [link.step(_at(t), t, (9.0,) * 4) for t in (2.0, 2.2, 2.49)]
    assert not any(s.received for s in steps)
    assert steps[0].thrust == CMD and steps[-1].lost   # held, then the vehicle's own rule
    after = link.step(_at(2.5), 2.5, (3.0,) * 4)
    assert after.received and after.thrust == (3.0,) * 4


def test_an_older_command_never_replaces_a_newer_one():
    link = VehicleLink(CFG)
    link.step(_at(1.0), 1.0, CMD)
    late = link.step(_at(1.01), 0.99, (5.0,) * 4)
    assert late.thrust == CMD


def test_resumed_in_flight_it_levels_until_a_command_arrives():
    link = VehicleLink(CFG)
    link.resume()
    first = link.step(_at(5.0))
    assert first.lost and first.thrust == _level(5.0)
