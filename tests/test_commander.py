"""Control's decisions (flatnav/commander.py): reference, mode, the start and end of a rejoin."""

from __future__ import annotations

import msgspec
import pytest

from flatnav.commander import Commander
from flatnav.planner import plan_message
from flatnav.rejoin import states_on_reference
from flatnav_app.cli import plan_from_scenario
from services.scenarios import load_scenario

CFG = load_scenario("paper")[1]


@pytest.fixture(scope="module")
def plan():
    return plan_message(plan_from_scenario(CFG))


def _commander(plan, rejoin: bool = True) -> Commander:
    cfg = msgspec.structs.replace(CFG, control=msgspec.structs.replace(CFG.control,
                                                                      rejoin=rejoin))
    c = Commander(cfg)
    c.on_plan(plan)
    return c


def _on(ref):
    """The vehicle exactly on ``ref``."""
    return states_on_reference([ref], CFG.vehicle.g)[0]


def _mid(c: Commander) -> float:
    return 0.5 * (c.trajectory.start + c.trajectory.end)


def test_on_the_plan_it_tracks_the_plan(plan):
    c = _commander(plan)
    t = _mid(c)
    d = c.command(_on(c.planned(t)[0]))
    assert d.mode == "track" and c.rejoin is None and d.out.valid
    assert d.ref == c.planned(t)[0]


def test_off_the_plan_it_starts_a_transition_from_the_vehicle(plan):
    c = _commander(plan)
    t = _mid(c)
    on = _on(c.planned(t)[0])
    off = msgspec.structs.replace(on, vx=on.vx - 0.5, pitch=0.0, roll=0.0)
    d = c.command(off)
    assert d.mode == "rejoin" and c.rejoins == 1
    assert (d.ref.x[0], d.ref.y[0], d.ref.z[0]) == pytest.approx((off.x, off.y, off.z), abs=1e-9)
    assert (d.ref.x[1], d.ref.y[1], d.ref.z[1]) == pytest.approx((off.vx, off.vy, off.vz), abs=1e-9)
    # once it has ended, the plan again
    end = c.rejoin.end
    later = c.command(_on(c.planned(end)[0]))
    assert later.mode == "track" and c.rejoin is None and c.rejoins == 1


def test_the_papers_law_alone_when_rejoin_is_off(plan):
    c = _commander(plan, rejoin=False)
    t = _mid(c)
    on = _on(c.planned(t)[0])
    d = c.command(msgspec.structs.replace(on, vx=on.vx - 0.5))
    assert d.mode == "track" and c.rejoin is None and d.ref == c.planned(t)[0]


def test_before_and_after_the_plan_it_hovers(plan):
    before = Commander(CFG)                       # climbing, no plan yet
    d = before.command(_on(before.planned(1.0)[0]))
    assert d.mode == "hover"
    after = _commander(plan)
    t = after.trajectory.end + 1.0
    d = after.command(_on(after.planned(t)[0]))
    assert d.mode == "hover" and d.ref == after.trajectory.sample(t)


def test_a_state_it_cannot_trust_gets_the_failsafe(plan):
    c = _commander(plan)
    s = _on(c.planned(_mid(c))[0])
    assert c.failsafe(s).mode == "failsafe"
    nan = msgspec.structs.replace(s, x=float("nan"))
    d = c.command(nan)
    assert d.mode == "failsafe" and not d.out.valid and c.rejoin is None


def test_small_growth_starts_nothing_but_refines_a_transition_until_it_ends(plan):
    """A free-response growth of ~0.14 m (a 0.1 m/s velocity error, below
    control.rejoin_growth_m) is left to the law, unless a disturbance's transition is
    under way: then it is re-planned from the vehicle, until that transition's end."""
    c = _commander(plan)
    t = _mid(c)

    def off(t, dv):
        on = _on(c.planned(t)[0])
        return msgspec.structs.replace(on, vx=on.vx - dv)

    assert c.command(off(t, 0.1)).mode == "track" and c.rejoins == 0
    assert c.command(off(t + 0.01, 0.5)).mode == "rejoin" and c.rejoins == 1
    end = c.rejoin.end
    c.command(off(t + 0.3, 0.1))
    assert c.rejoins == 2                       # refined inside the disturbance's window
    assert c.rejoin.t0 == pytest.approx(t + 0.3) and c.rejoin.end > end
    late = c.rejoin.end + 0.01
    assert c.command(off(late, 0.1)).mode == "track"
    assert c.rejoins == 2                       # past it: the law's own business
