"""Mission phases (flatnav.mission): when the phase may change, which the lockstep relies on."""
import numpy as np
import pytest

from flatnav.altitude import climb
from flatnav.config import MissionConfig
from flatnav.mission import Mission, PlanWindow


def _no_change_before_next(m: Mission, t_from: float, t_to: float):
    """on_time never changes the phase before next_change_t; returns that instant."""
    nxt = m.next_change_t()
    for t in np.linspace(t_from, min(t_to, nxt if nxt is not None else t_to), 200)[:-1]:
        assert not m.on_time(float(t)), (m.phase, t, nxt)
    return nxt


@pytest.mark.parametrize("descent", [False, True])
def test_next_change_t_is_when_time_next_changes_the_phase(descent):
    cfg = MissionConfig()
    m = Mission(cfg)
    nxt = _no_change_before_next(m, 0.0, 100.0)
    assert nxt == cfg.search_after_s and m.on_time(nxt) and m.phase == "search"
    assert m.next_change_t() == cfg.timeout_s
    window = PlanWindow(6.0, 21.0, 25.0 if descent else 21.0)
    m.planned(True, window, "")
    nxt = _no_change_before_next(m, nxt, 100.0)
    assert nxt == 6.0 and m.on_time(nxt) and m.phase == "track"
    nxt = _no_change_before_next(m, nxt, 100.0)
    if descent:
        assert nxt == 21.0 and m.on_time(nxt) and m.phase == "descend"
        nxt = _no_change_before_next(m, nxt, 100.0)
    assert nxt == window.end + cfg.hold_s and m.on_time(nxt) and m.phase == "done"
    assert m.next_change_t() is None


def test_timeout_bounds_next_change_t():
    cfg = MissionConfig(timeout_s=3.0)
    m = Mission(cfg)
    assert m.next_change_t() == 3.0
    assert m.on_time(3.0) and m.phase == "abort" and m.next_change_t() is None


def test_altitude_derivatives_at_a_float_match_the_jet():
    profile = climb(0.0, 15.0, 4.2).then(10.0, 5.0, 1.0, 5)
    ts = np.linspace(-1.0, 16.0, 1701)
    jet = profile.jet(ts, 4).derivatives()
    scalar = np.array([profile.derivatives_at(float(t), 4) for t in ts]).T
    assert np.allclose(scalar, jet, rtol=1e-9, atol=1e-9)
    assert profile.derivatives_at(2.1, 4)[0] == pytest.approx(7.5)   # quintic midpoint
