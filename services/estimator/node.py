"""estimator service: sensors, commands and targets in, ``state/estimate`` out
(flatnav/estimator.py).

The loop's clock (``clock``): ``sim``, ``sim/state``'s time only (its values are never read):
one estimate per control tick, at the tick's time, so that control's command carries the
state's time as the lockstep sim expects; or ``wall`` (the real Phantom: no simulator, the
``hardware`` profile), ticks at ``control.rate_hz`` of wall time that the service's driver
reads and hands to :meth:`EstimatorNode.tick` (services/estimator/driver.py). On the wall
clock the flight's time is the camera's: seconds since the camera service's start
(services/camera/driver.py); the driver places the camera's t = 0 on its own clock from the
first targets' arrivals (services/estimator/driver.py; the least latency of them, 2-3 ms on
the loopback, is the clocks' offset; a target that comes ahead of the tick waits for it).
An estimator whose first target is later than ``FIRST_FRAME_WITHIN_S`` joined a flight
under way: restarted, as below. Which inputs a tick at t applies:

- the IMU and altimeter samples up to t (the sim publishes them before the state);
- the commands and the targets up to the previous tick: in ``lockstep`` the tick waits for
  the command of the previous tick, and the sim steps past a frame only once the estimator
  has acknowledged its target (``lockstep/ack``; flatnav/lockstep.py), so these are always
  there, whatever the transport's timing; a target of the current step waits for the next
  tick (a late measurement: the filter re-applies it from its history).

In ``realtime`` (hardware in the loop) a tick uses what has arrived; a command or target
that comes later is re-applied from the history. The thrusts are the commands
(``thrust_from`` control/command) or, in hardware in the loop, what the card drives
(card/output, as the sim takes them): after the radio link the commands reach the vehicle
late and on the card's own clock, and a filter driven by the commands diverges. On the
radio endpoint (``link``) there is no card output to read: the commands are taken through
the link's DAC codes (flatnav/radio_link.py ``driven_thrusts``), as the card will drive
them. When control
does not depend on the estimator (``estimator_in_loop``: truth state, no wind compensation)
the node stays idle.

Inputs that do not decode (NaN, malformed) are refused by the bus and counted;
``REFUSED_INVALID`` of them within a second and the estimates are not ``valid``.

Every ``estimator.checkpoint_period_s`` of ticks the filter's checkpoint goes out on
``estimator/state`` (the manifest's ``checkpoint``): a restarted estimator is built from the
latest one and goes on from it (flatnav/estimator.py ``restored``), and control leaves its
failsafe at the first valid estimate. Started mid-flight with none (or one that is not the
filter's), it says so, and every estimate it publishes is invalid, so control levels and
descends (failsafe) rather than fly on a guess.
"""

from __future__ import annotations

import logging

import msgspec

from flatnav.config import Config
from flatnav.estimator import Estimator, Event, estimator_in_loop
from flatnav.lockstep import Member
from flatnav.messages import (CARD_OUTPUT, CONTROL_COMMAND, ESTIMATOR_STATE, LOCKSTEP_ACK,
                              SENSORS_ALTIMETER, SENSORS_IMU, SIM_STATE, STATE_ESTIMATE,
                              VISION_TARGET, Altimeter, CardOutput, ControlCommand,
                              EstimatorState, ImuSample, VisionTarget)
from flatnav.radio_link import driven_thrusts
from flatnav.simulation import start_state
from flatnav.state import VehicleState
from services.bus import Bus

log = logging.getLogger("flatnav.estimator")
REFUSED_INVALID = 5   # inputs refused (NaN, malformed) within the last second: not valid
FIRST_FRAME_WITHIN_S = 2.0   # a camera's first frame comes within this of its start
THRUST_SOURCES = {t.key: t for t in (CONTROL_COMMAND, CARD_OUTPUT)}
_TIME_EPS = 1e-9


class EstimatorNode:
    def __init__(self, cfg: Config, bus: Bus, mode: str = "lockstep",
                 thrust_from: str = CONTROL_COMMAND.key, service: str = "estimator",
                 clock: str = "sim", link: bool = False,
                 restore: EstimatorState | None = None):
        """Args as services/estimator/args.py types them (checked there: the manifest's
        and the command line's); ``service``: its name as a lockstep member; ``restore``:
        the checkpoint of the estimator this one replaces."""
        self.cfg, self.bus, self.mode, self.clock = cfg, bus, mode, clock
        self.link = link   # the commands reach the vehicle through the radio link's codes
        # without a simulator control flies on the estimate: the estimator is always needed
        self.active = estimator_in_loop(cfg) or clock == "wall"
        self.lockstep = Member(service)
        self.filter = Estimator(cfg, start_state(cfg))
        self.restored_from: float | None = None   # the checkpoint's time
        if restore is not None:
            try:
                self.filter = Estimator.restored(cfg, restore)
                self.restored_from = restore.t
            except ValueError as exc:
                log.error("checkpoint refused: %s", exc)
        self._checkpoint_t: float | None = self.restored_from
        self.period = 1.0 / cfg.control.rate_hz
        self.invalid_inputs = 0
        self._pending: list[Event] = []
        self._ticks: list[float] = []          # state times waiting for their inputs
        self._last_tick: float | None = None
        self._commands: set[float] = set()     # times of the commands received, recent
        self.restarted = False   # started mid-flight with no checkpoint to go on from
        self._refused: list[int] = []   # inputs refused since each of the last ticks (1 s)
        self._refused_now = 0
        # the first target's time (clock wall: one later than FIRST_FRAME_WITHIN_S means restarted)
        self.first_target_t: float | None = None
        if clock == "sim":
            bus.subscribe(SIM_STATE, self.on_state)
        if not self.active:
            return
        bus.subscribe(SENSORS_IMU, self.on_imu, on_invalid=self.on_invalid)
        bus.subscribe(SENSORS_ALTIMETER, self.on_altimeter, on_invalid=self.on_invalid)
        bus.subscribe(THRUST_SOURCES[thrust_from], self.on_command, on_invalid=self.on_invalid)
        bus.subscribe(VISION_TARGET, self.on_target, on_invalid=self.on_invalid)

    def on_invalid(self, reason: str) -> None:
        self.invalid_inputs += 1
        self._refused_now += 1
        if self.invalid_inputs == 1 or self.invalid_inputs % 100 == 0:
            log.warning("%d inputs refused, latest: %s", self.invalid_inputs, reason)

    def _add(self, kind: str, t: float, data) -> None:
        self._pending.append(self.filter.event(kind, t, data))

    def on_imu(self, msg: ImuSample) -> None:
        self._add("imu", msg.t, msg)

    def on_altimeter(self, msg: Altimeter) -> None:
        self._add("altimeter", msg.t, msg)

    def on_command(self, msg: ControlCommand | CardOutput) -> None:
        thrust = driven_thrusts(self.cfg.radio, msg.thrust) if self.link else tuple(msg.thrust)
        self._pending.append(self.filter.command(msg.t, thrust))
        self._commands.add(msg.t)
        self._run()

    def on_target(self, msg: VisionTarget) -> None:
        if self.first_target_t is None:
            self.first_target_t = msg.t
            if self.clock == "wall" and msg.t > FIRST_FRAME_WITHIN_S \
                    and self.restored_from is None:
                self._restarted(msg.t)
        if not self.lockstep.acknowledged(VISION_TARGET.key, msg.t):
            self._add("vision", msg.t, msg)
        self.bus.publish(LOCKSTEP_ACK, self.lockstep.ack(VISION_TARGET.key, msg.t, msg.t, None))

    def on_state(self, msg: VehicleState) -> None:
        if self.lockstep.state_awaited(msg.t):
            # the sim waits for every member's first state: from then on, targets only
            self.bus.publish(LOCKSTEP_ACK, self.lockstep.ack(SIM_STATE.key, msg.t, msg.t, None))
        if not self.active or (self._last_tick is not None and msg.t <= self._last_tick) \
                or msg.t in self._ticks:
            return
        if self._last_tick is None and not self._ticks and msg.t > 0.0 \
                and self.restored_from is None:
            self._restarted(msg.t)
        self.tick(msg.t)

    def _restarted(self, t: float) -> None:
        self.restarted = True
        log.error("started mid-flight (t = %.3f s): no checkpoint to go on from, every "
                  "estimate is invalid (control goes to failsafe)", t)

    def tick(self, t: float) -> None:
        """An estimate at ``t`` (a state's time, or the wall clock's tick), once its inputs
        are there (see the module docstring)."""
        self._ticks.append(t)
        self._run()

    def _ready(self, t: float) -> bool:
        prev = self._last_tick
        return (self.mode == "realtime" or prev is None or prev in self._commands)

    def _run(self) -> None:
        while self._ticks and self._ready(self._ticks[0]):
            t = self._ticks.pop(0)
            prev = self._last_tick   # None at the first tick: no command or target yet
            take, keep = [], []
            for e in self._pending:
                bound = t if e.kind in ("imu", "altimeter") or self.mode == "realtime" else prev
                (take if bound is not None and e.t <= bound + _TIME_EPS else keep).append(e)
            self._pending = keep
            est = self.filter.tick(t, take)
            self._refused.append(self._refused_now)
            del self._refused[:-round(self.cfg.control.rate_hz)]   # the last second
            self._refused_now = 0
            if self.restarted:
                est = msgspec.structs.replace(est, valid=False, reason="the estimator was "
                                              "restarted mid-flight: no state to go on from")
            elif sum(self._refused) >= REFUSED_INVALID:
                est = msgspec.structs.replace(est, valid=False, reason=f"{sum(self._refused)} "
                                              "inputs refused in the last second")
            self._last_tick = t
            self._commands = {c for c in self._commands if c >= t - self.period - _TIME_EPS}
            self.bus.publish(STATE_ESTIMATE, est)
            period = self.cfg.estimator.checkpoint_period_s
            if self._checkpoint_t is None or t >= self._checkpoint_t + period - _TIME_EPS:
                self._checkpoint_t = t
                self.bus.publish(ESTIMATOR_STATE, self.filter.checkpoint())
