"""When a flight on a simulated clock is over, as its followers see it (the launcher,
``flatnav watch``): the mission done, or the sim having hovered ``ABORT_HOVER_S`` after an
abort, the time it keeps flying so that the log shows the hover (services/sim/node.py)."""

from __future__ import annotations

from flatnav.messages import MissionStatus
from services.sim.node import ABORT_HOVER_S


def mission_over(status: MissionStatus, sim_t: float, frame_period: float) -> bool:
    """``sim_t`` from the clock's progress topic, which comes once a frame period."""
    return status.phase == "done" or (status.phase == "abort" and sim_t + frame_period
                                      >= status.t + ABORT_HOVER_S)
