"""The estimator's tick rules around the filter (beyond the paper): which inputs a tick
applies, when its estimate is not valid, when its checkpoint goes out.

Which inputs a tick at t applies (the filter itself is flatnav/estimator.py):

- the IMU and altimeter samples up to t (the sim publishes them before the state);
- ``lockstep``: the commands and the targets up to the previous tick, and the tick waits
  for the command of the previous tick (the sim steps past a frame only once the estimator
  has acknowledged its target, flatnav/lockstep.py), so these are always there, whatever
  the transport's timing; a target of the current step waits for the next tick (a late
  measurement: the filter re-applies it from its history);
- ``realtime``: what has arrived; a command or target that comes later is re-applied from
  the history;
- the first tick takes no command or target: there is no previous tick (replay, which
  feeds command(0) before state(0), then gives the flight's checkpoint).

A tick's estimate is not valid when the estimator started mid-flight with no checkpoint to
go on from (:attr:`EstimatorLoop.restarted_at`: a first state after t = 0, or on the wall
clock a first target later than ``FIRST_FRAME_WITHIN_S``), or when ``REFUSED_INVALID``
inputs were refused (NaN, malformed) within the last second of ticks. Every
``estimator.checkpoint_period_s`` of ticks the filter's checkpoint goes with the estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

import msgspec

from flatnav.config import Config
from flatnav.estimator import TIME_EPS_S, Estimator, Event
from flatnav.messages import EstimatorState, StateEstimate, VisionTarget
from flatnav.mission import start_state

REFUSED_INVALID = 5   # inputs refused (NaN, malformed) within the last second: not valid
FIRST_FRAME_WITHIN_S = 2.0   # a camera's first frame comes within this of its start


@dataclass(frozen=True)
class Tick:
    estimate: StateEstimate
    checkpoint: EstimatorState | None   # the filter's, when one is due


class EstimatorLoop:
    def __init__(self, cfg: Config, mode: str = "lockstep", clock: str = "sim",
                 restore: EstimatorState | None = None):
        """``mode`` ``lockstep`` or ``realtime``, ``clock`` ``sim`` or ``wall`` (as
        services/estimator/args.py types them); ``restore``: the checkpoint of the
        estimator this one replaces; one that is not the filter's is refused
        (:attr:`refused_checkpoint` says why), as if there were none."""
        self.cfg, self.mode, self.clock = cfg, mode, clock
        self.filter = Estimator(cfg, start_state(cfg))
        self.restored_from: float | None = None   # the checkpoint's time
        self.refused_checkpoint: str | None = None
        if restore is not None:
            try:
                self.filter = Estimator.restored(cfg, restore)
                self.restored_from = restore.t
            except ValueError as exc:
                self.refused_checkpoint = str(exc)
        self.restarted_at: float | None = None   # started mid-flight, with no checkpoint
        self.first_target_t: float | None = None
        self.refused_inputs = 0
        self.period = 1.0 / cfg.control.rate_hz
        self._checkpoint_t: float | None = self.restored_from
        self._pending: list[Event] = []
        self._ticks: list[float] = []          # tick times waiting for their inputs
        self._last_tick: float | None = None
        self._commands: set[float] = set()     # times of the commands received, recent
        self._refused: list[int] = []   # inputs refused since each of the last ticks (1 s)
        self._refused_now = 0

    # -- inputs -----------------------------------------------------------------------
    def sample(self, kind: str, t: float, msg) -> None:
        """An IMU (``imu``) or altimeter (``altimeter``) sample."""
        self._pending.append(self.filter.event(kind, t, msg))

    def command(self, t: float, thrust: tuple, arrived_t: float | None = None) -> list[Tick]:
        """The thrusts commanded at ``t`` (``arrived_t``: when it arrived, on the wall clock);
        the ticks that were waiting for it."""
        self._pending.append(self.filter.command(t, thrust, arrived_t))
        self._commands.add(t)
        return self._run()

    def target(self, msg: VisionTarget, repeated: bool = False) -> None:
        """A vision target; ``repeated``: one already taken (a lockstep resend)."""
        if self.first_target_t is None:
            self.first_target_t = msg.t
            if self.clock == "wall" and msg.t > FIRST_FRAME_WITHIN_S:
                self._started_mid_flight(msg.t)
        if not repeated:
            self._pending.append(self.filter.event("vision", msg.t, msg))

    def refused(self) -> None:
        """An input that did not decode (NaN, malformed)."""
        self.refused_inputs += 1
        self._refused_now += 1

    # -- ticks ------------------------------------------------------------------------
    def state(self, t: float) -> list[Tick]:
        """The simulator's state at ``t`` (the sim clock: its time only); a tick at ``t``
        unless one was already asked for at or after it."""
        if (self._last_tick is not None and t <= self._last_tick) or t in self._ticks:
            return []
        if self._last_tick is None and not self._ticks and t > 0.0:
            self._started_mid_flight(t)
        return self.tick(t)

    def tick(self, t: float) -> list[Tick]:
        """A tick at ``t``; the ticks whose inputs are there, in order."""
        self._ticks.append(t)
        return self._run()

    def _started_mid_flight(self, t: float) -> None:
        if self.restored_from is None and self.restarted_at is None:
            self.restarted_at = t

    def _ready(self) -> bool:
        prev = self._last_tick
        return self.mode == "realtime" or prev is None or prev in self._commands

    def _run(self) -> list[Tick]:
        done = []
        while self._ticks and self._ready():
            done.append(self._step(self._ticks.pop(0)))
        return done

    def _step(self, t: float) -> Tick:
        prev = self._last_tick   # None at the first tick: no command or target yet
        take, keep = [], []
        for e in self._pending:
            bound = t if e.kind in ("imu", "altimeter") or self.mode == "realtime" else prev
            (take if bound is not None and e.t <= bound + TIME_EPS_S else keep).append(e)
        self._pending = keep
        est = self._validity(self.filter.tick(t, take))
        self._last_tick = t
        self._commands = {c for c in self._commands if c >= t - self.period - TIME_EPS_S}
        checkpoint = None
        period = self.cfg.estimator.checkpoint_period_s
        if self._checkpoint_t is None or t >= self._checkpoint_t + period - TIME_EPS_S:
            self._checkpoint_t = t
            checkpoint = self.filter.checkpoint()
        return Tick(est, checkpoint)

    def _validity(self, est: StateEstimate) -> StateEstimate:
        self._refused.append(self._refused_now)
        del self._refused[:-round(self.cfg.control.rate_hz)]   # the last second
        self._refused_now = 0
        if self.restarted_at is not None:
            return msgspec.structs.replace(est, valid=False, reason="the estimator was "
                                           "restarted mid-flight: no state to go on from")
        if sum(self._refused) >= REFUSED_INVALID:
            return msgspec.structs.replace(est, valid=False, reason=f"{sum(self._refused)} "
                                           "inputs refused in the last second")
        return est
