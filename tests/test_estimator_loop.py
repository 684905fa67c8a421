"""The estimator's tick rules (flatnav/estimator_loop.py), on the core alone: which inputs a
tick applies, when its estimate is not valid, when its checkpoint goes out."""
import msgspec
import numpy as np
import pytest

from flatnav.camera import project
from flatnav.config import Config
from flatnav.estimator import Estimator
from flatnav.estimator_loop import FIRST_FRAME_WITHIN_S, REFUSED_INVALID, EstimatorLoop
from flatnav.messages import Altimeter, VisionTarget
from flatnav.mission import start_state
from flatnav.state import VehicleState

CFG = Config()
DT = 1.0 / CFG.control.rate_hz
HOVER = (CFG.vehicle.m * CFG.vehicle.g / 4,) * 4


def _target(t: float, u: float = 40.0, v: float = -20.0) -> VisionTarget:
    return VisionTarget(t=t, detected=True, u=u, v=v, area=None, est_u=None, est_v=None,
                        est_area=None)


def _aloft(mode: str) -> EstimatorLoop:
    """A loop restored at t = 0 hovering 5 m above the target's side, where vision corrects."""
    aloft = Estimator(CFG, VehicleState.at_rest(0.0, 1.0, -0.5, 5.0)).checkpoint()
    return EstimatorLoop(CFG, mode=mode, restore=aloft)


def _seen(t: float) -> VisionTarget:
    """The target as seen from 5 px off where the loop of :func:`_aloft` expects it."""
    p = project(CFG.camera, np.array([*CFG.target.xy, 0.0]), [1.0, -0.5, 5.0], 0.0, 0.0, 0.0)
    return _target(t, p.u + 5.0, p.v)


def _times(ticks) -> list[float]:
    return [round(k.estimate.t, 6) for k in ticks]


def test_a_lockstep_tick_waits_for_the_command_of_the_tick_before():
    loop = EstimatorLoop(CFG)
    assert _times(loop.state(0.0)) == [0.0]          # the first: nothing to wait for
    assert loop.state(DT) == [] and loop.state(2 * DT) == []
    assert _times(loop.command(0.0, HOVER)) == [DT]   # t = 2 DT waits for the command of DT
    assert _times(loop.command(DT, HOVER)) == [2 * DT]


def test_a_realtime_tick_takes_what_has_arrived():
    loop = EstimatorLoop(CFG, mode="realtime")
    assert _times(loop.state(0.0) + loop.state(DT) + loop.state(2 * DT)) == [0.0, DT, 2 * DT]


def test_a_state_at_or_before_the_last_tick_is_no_new_tick():
    loop = EstimatorLoop(CFG, mode="realtime")
    loop.state(0.0)
    loop.state(DT)
    assert loop.state(DT) == [] and loop.state(0.0) == []


def test_the_first_tick_takes_no_command_or_target():
    """Replay feeds command(0) before state(0): the first estimate and checkpoint are the
    flight's, which had neither."""
    fed, bare = EstimatorLoop(CFG), EstimatorLoop(CFG)
    fed.command(0.0, tuple(1.2 * f for f in HOVER))
    fed.target(_target(0.0))
    a, b = fed.state(0.0)[0], bare.state(0.0)[0]
    assert a.estimate == b.estimate and a.checkpoint == b.checkpoint


def test_lockstep_takes_a_target_of_the_current_step_at_the_next_tick():
    """A target stamped at the tick's own time, arrived before the tick, is applied by the
    next tick, as when it arrives after: the same estimates either way, so the transport's
    timing never changes a lockstep flight; in real time it is applied at once."""
    def fly(mode: str, when: str | None) -> list:
        """``when``: the target arrives before the tick at its time, after it, or never."""
        loop = _aloft(mode)
        out = loop.state(0.0) + loop.command(0.0, HOVER)
        if when == "before":
            loop.target(_seen(DT))
        out += loop.state(DT)
        if when == "after":
            loop.target(_seen(DT))
        out += loop.command(DT, HOVER) + loop.state(2 * DT)
        return [k.estimate for k in out]

    before, after, never = (fly("lockstep", w) for w in ("before", "after", None))
    assert before == after and before[1] == never[1] and before[2] != never[2]
    before, after = fly("realtime", "before"), fly("realtime", "after")
    assert before[0] == after[0] and before[1] != after[1]


def test_a_repeated_target_is_not_applied_twice():
    once, twice, none = _aloft("realtime"), _aloft("realtime"), _aloft("realtime")
    for loop in (once, twice, none):
        loop.state(0.0)
    once.target(_seen(0.005))
    twice.target(_seen(0.005))
    twice.target(_seen(0.005), repeated=True)
    a, b, c = (loop.state(DT)[0].estimate for loop in (once, twice, none))
    assert a == b and a != c


def test_a_first_state_after_the_start_means_restarted_unless_restored():
    loop = EstimatorLoop(CFG)
    est = loop.state(7.5)[0].estimate
    assert loop.restarted_at == 7.5 and not est.valid and "restarted mid-flight" in est.reason
    cp = msgspec.structs.replace(Estimator(CFG, start_state(CFG)).checkpoint(), t=7.49)
    restored = EstimatorLoop(CFG, restore=cp)
    assert restored.state(7.5)[0].estimate.valid and restored.restarted_at is None
    assert restored.restored_from == 7.49


def test_a_checkpoint_that_is_not_the_filters_is_as_none():
    cp = msgspec.structs.replace(Estimator(CFG, start_state(CFG)).checkpoint(), x=[0.0] * 12)
    loop = EstimatorLoop(CFG, restore=cp)
    assert "x (12,)" in loop.refused_checkpoint and loop.restored_from is None
    assert not loop.state(7.5)[0].estimate.valid and loop.restarted_at == 7.5


@pytest.mark.parametrize("first_t, restarted", [(FIRST_FRAME_WITHIN_S - 0.1, False),
                                                (FIRST_FRAME_WITHIN_S + 0.1, True)])
def test_on_the_wall_clock_a_late_first_target_means_restarted(first_t, restarted):
    loop = EstimatorLoop(CFG, mode="realtime", clock="wall")
    loop.target(_target(first_t))
    loop.target(_target(first_t + 5.0))   # only the first counts
    est = loop.tick(first_t + DT)[0].estimate
    assert (loop.restarted_at is not None) == restarted and est.valid == (not restarted)


def test_refused_inputs_invalidate_the_estimates_for_a_second_of_ticks():
    loop = EstimatorLoop(CFG, mode="realtime")
    for _ in range(REFUSED_INVALID - 1):
        loop.refused()
    assert loop.state(0.0)[0].estimate.valid                  # one short of the count
    loop.refused()
    est = loop.state(DT)[0].estimate
    assert not est.valid and f"{REFUSED_INVALID} inputs refused" in est.reason
    n = round(CFG.control.rate_hz)
    valid = [k.estimate.valid for i in range(2, n + 2) for k in loop.state(i * DT)]
    assert valid == [False] * (n - 2) + [True] * 2             # out of the last second
    assert loop.refused_inputs == REFUSED_INVALID


def test_a_checkpoint_goes_out_every_period_of_ticks():
    loop = EstimatorLoop(CFG, mode="realtime")
    ticks = [k for i in range(26) for k in loop.state(i * DT)]
    period = CFG.estimator.checkpoint_period_s
    assert [round(k.estimate.t, 6) for k in ticks if k.checkpoint is not None] == \
        pytest.approx([0.0, period, 2 * period])
    assert all(k.checkpoint.t == k.estimate.t for k in ticks if k.checkpoint is not None)


def test_samples_up_to_the_tick_are_taken_by_it():
    """An altimeter sample at the tick's time is applied by that tick, in lockstep too."""
    with_sample, without = EstimatorLoop(CFG), EstimatorLoop(CFG)
    for loop in (with_sample, without):
        loop.state(0.0)
        loop.command(0.0, HOVER)
    with_sample.sample("altimeter", DT, Altimeter(t=DT, z=0.3))
    assert with_sample.state(DT)[0].estimate != without.state(DT)[0].estimate
