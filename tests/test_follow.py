"""services/follow.py: the one follower of a flight (launcher, flatnav watch, --inproc): the
end of a mission, the stall rule and the progress line, on a clock the test moves."""
import io

import pytest

from flatnav.config import Config
from flatnav.messages import MissionStatus
from services.follow import Follower, Progress, Stalled
from services.sim.node import ABORT_HOVER_S


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_a_flight_is_over_when_done_or_after_the_hover_that_follows_an_abort():
    follow = Follower(Config(), progress=False)
    follow.on_clock(3.0)
    assert not follow.over()
    follow.on_status(MissionStatus(t=3.0, phase="done", detail=""))
    assert follow.over()
    follow.on_status(MissionStatus(t=5.0, phase="abort", detail="target lost"))
    follow.on_clock(5.0 + ABORT_HOVER_S - 2 * follow.frame_period)
    assert not follow.over()
    follow.on_clock(5.0 + ABORT_HOVER_S - follow.frame_period)   # the last frame's slot
    assert follow.over()


def test_a_clock_that_stops_moving_for_the_stall_time_is_a_stall():
    clock = Clock()
    follow = Follower(Config(), progress=False, stall_s=5.0, source="the sim", clock=clock)
    follow.start()
    for _ in range(10):              # moving: never a stall, however long the flight
        clock.now += 4.0
        follow.on_clock(follow.sim_t + 1.0)
        follow.check()
    follow.on_status(MissionStatus(t=8.0, phase="track", detail=""))
    clock.now += 5.0
    follow.check()                   # 5 s without: not yet
    clock.now += 0.01
    with pytest.raises(Stalled, match="nothing new from the sim for 5 s: the mission stalled "
                                      "at t = 9.000 s in phase track"):
        follow.check()
    assert follow.end() == pytest.approx(45.01)


def test_progress_is_shown_once_a_second_and_at_the_end():
    out = io.StringIO()
    bar = Progress(True, out)
    for k in range(25):
        bar.show(k * 0.4, "track", k * 0.1)
    bar.show(10.0, "done", 2.5, force=True)
    lines = out.getvalue().splitlines()
    assert len(lines) == 4 and "phase done" in lines[-1] and "4.0x real time" in lines[-1]


def test_the_metrics_carry_the_phase_the_follower_saw():
    follow = Follower(Config(), progress=False)
    follow.on_status(MissionStatus(t=2.0, phase="abort", detail="no target"))
    metrics = follow.metrics(Config(), {}, 1.0)
    assert (metrics["phase"], metrics["phase_detail"]) == ("abort", "no target")
