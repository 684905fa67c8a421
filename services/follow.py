"""Following a flight as it flies: what the launcher (``flatnav run``), ``flatnav watch`` and
``flatnav run --inproc`` each know of it. One :class:`Follower` holds the mission's phase, the
clock's time and the wall time it last moved; says when the flight is over, and when it has
stalled; shows the progress line; and finishes the metrics from what it followed.

Over, on a simulated clock: the mission done, or the sim having hovered ``ABORT_HOVER_S``
after an abort, the time it keeps flying so that the log shows the hover
(services/sim/node.py).
"""

from __future__ import annotations

import math
import sys
import time
from typing import Callable, Mapping

from flatnav.config import Config
from flatnav.messages import MissionStatus
from flatnav.metrics import compute_metrics
from services.sim.node import ABORT_HOVER_S

PROGRESS_EVERY_S = 1.0     # wall seconds between progress lines


class Stalled(RuntimeError):
    """Nothing new from the flight's clock for the stall time."""


class Progress:
    def __init__(self, enabled: bool, stream=sys.stderr):
        self.enabled, self.stream = enabled, stream
        self._last = -1e9
        self._tty = enabled and stream.isatty()

    def show(self, t: float, phase: str, wall: float, force: bool = False) -> None:
        if not self.enabled or (wall - self._last < PROGRESS_EVERY_S and not force):
            return
        self._last = wall
        rate = f"{t / wall:5.1f}x real time" if wall > 0 else ""
        line = f"  t = {t:6.2f} s  phase {phase:<8} {rate}"
        self.stream.write(("\r" + line) if self._tty else line + "\n")
        if self._tty and force:
            self.stream.write("\n")
        self.stream.flush()


def mission_over(status: MissionStatus, sim_t: float, frame_period: float) -> bool:
    """``sim_t`` from the clock's progress topic, which comes once a frame period."""
    return status.phase == "done" or (status.phase == "abort" and sim_t + frame_period
                                      >= status.t + ABORT_HOVER_S)


class Follower:
    """One flight followed: feed it :meth:`on_status` and :meth:`on_clock`, call
    :meth:`start` when the flight starts, :meth:`check` in the loop, :meth:`end` after it."""

    def __init__(self, cfg: Config, progress: bool = True, stall_s: float = math.inf,
                 source: str = "the sim", clock: Callable[[], float] = time.monotonic):
        self.frame_period = 1.0 / cfg.camera.rate_hz
        self.status = MissionStatus(t=0.0, phase="climb", detail="")
        self.sim_t = -1.0
        self.stall_s, self.source = stall_s, source
        self._clock = clock
        self._bar = Progress(progress)
        self.wall0 = self.last_moved = clock()

    def on_status(self, msg: MissionStatus) -> None:
        self.status = msg

    def on_clock(self, t: float) -> None:
        """The clock's progress topic: the flight's time moved to ``t``."""
        self.sim_t = t
        self.last_moved = self._clock()

    def start(self) -> None:
        self.wall0 = self.last_moved = self._clock()

    def over(self) -> bool:
        return mission_over(self.status, self.sim_t, self.frame_period)

    def check(self) -> None:
        """Raise :class:`Stalled` when the clock has not moved for the stall time; else
        show progress."""
        now = self._clock()
        if now - self.last_moved > self.stall_s:
            raise Stalled(f"nothing new from {self.source} for {self.stall_s:g} s: the "
                          f"mission stalled at t = {self.sim_t:.3f} s in phase "
                          f"{self.status.phase}")
        self._bar.show(max(self.sim_t, 0.0), self.status.phase, now - self.wall0)

    def end(self) -> float:
        """The wall time since :meth:`start`, with a last progress line."""
        wall = self._clock() - self.wall0
        self._bar.show(max(self.sim_t, 0.0), self.status.phase, wall, force=True)
        return wall

    def metrics(self, cfg: Config, msgs: Mapping[str, list], wall: float) -> dict:
        """flatnav/metrics.py's figures of ``msgs``, the phase the follower saw last."""
        out = compute_metrics(cfg, msgs, wall)
        out["phase"], out["phase_detail"] = self.status.phase, self.status.detail
        return out
