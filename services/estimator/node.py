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
Which inputs a tick applies, when its estimate is not valid and when its checkpoint goes out
are flatnav/estimator_loop.py's rules; this node decodes, calls them and publishes. The
thrusts are the commands (``thrust_from`` control/command) or, in hardware in the loop,
what the card drives (card/output, as the sim takes them): after the radio link the
commands reach the vehicle late and on the card's own clock, and a filter driven by the
commands diverges. On the radio endpoint (``link``) there is no card output to read: the
commands are taken through the link's DAC codes (flatnav/radio_link.py
``driven_thrusts``), as the card will drive them. On the wall clock each command goes
to the filter with the flight's time of its arrival (the driver's ``flight_time``): one that
control was slow to send acts from then (``estimator.command_arrival_delay_s``). When
control does not depend on the estimator (``estimator_in_loop``: truth state, no wind
compensation) the node stays idle: it acknowledges the first state and builds no filter, so
it starts without filterpy and the scipy behind it (about 1 s of its start-up).

Inputs that do not decode (NaN, malformed) are refused by the bus, counted and logged.
The filter's checkpoint goes out on ``estimator/state`` (the manifest's ``checkpoint``): a
restarted estimator is built from the latest one and goes on from it (flatnav/estimator.py
``restored``), and control leaves its failsafe at the first valid estimate. Started
mid-flight with none (or one that is not the filter's), it says so, and every estimate it
publishes is invalid, so control levels and descends (failsafe) rather than fly on a guess.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from typing import TYPE_CHECKING, Callable

from flatnav.config import Config, estimator_in_loop
from flatnav.lockstep import Member
from flatnav.messages import (CARD_OUTPUT, CONTROL_COMMAND, ESTIMATOR_STATE, LOCKSTEP_ACK,
                              SENSORS_ALTIMETER, SENSORS_IMU, SIM_STATE, STATE_ESTIMATE,
                              VISION_TARGET, Altimeter, CardOutput, ControlCommand,
                              EstimatorState, ImuSample, VisionTarget)
from flatnav.radio_link import driven_thrusts
from flatnav.state import VehicleState
from services.bus import Bus

if TYPE_CHECKING:
    from flatnav.estimator_loop import EstimatorLoop, Tick

log = logging.getLogger("flatnav.estimator")
THRUST_SOURCES = {t.key: t for t in (CONTROL_COMMAND, CARD_OUTPUT)}
COMMAND_LAGS_KEPT = 60_000   # 10 min of commands at 100 Hz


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
        self.loop: EstimatorLoop | None = None   # idle: no filter
        if self.active:
            from flatnav.estimator_loop import EstimatorLoop   # filterpy: only for a filter
            self.loop = EstimatorLoop(cfg, mode, clock, restore)
            if self.loop.refused_checkpoint is not None:
                log.error("checkpoint refused: %s", self.loop.refused_checkpoint)
        self._said_restarted = False
        # the flight's time now (the wall clock's driver sets it once it has a time base):
        # when a command arrived
        self.flight_time: Callable[[], float | None] = lambda: None
        # arrival - time of the latest commands (wall clock; bounded on a long flight), and
        # the largest and the count over the whole flight
        self.command_lags: deque[float] = deque(maxlen=COMMAND_LAGS_KEPT)
        self.command_lag_max = -math.inf
        self.commands_timed = 0
        if clock == "sim":
            bus.subscribe(SIM_STATE, self.on_state)
        if not self.active:
            return
        bus.subscribe(SENSORS_IMU, self.on_imu, on_invalid=self.on_invalid)
        bus.subscribe(SENSORS_ALTIMETER, self.on_altimeter, on_invalid=self.on_invalid)
        bus.subscribe(THRUST_SOURCES[thrust_from], self.on_command, on_invalid=self.on_invalid)
        bus.subscribe(VISION_TARGET, self.on_target, on_invalid=self.on_invalid)

    def on_invalid(self, reason: str) -> None:
        self.loop.refused()
        n = self.loop.refused_inputs
        if n == 1 or n % 100 == 0:
            log.warning("%d inputs refused, latest: %s", n, reason)

    def on_imu(self, msg: ImuSample) -> None:
        self.loop.sample("imu", msg.t, msg)

    def on_altimeter(self, msg: Altimeter) -> None:
        self.loop.sample("altimeter", msg.t, msg)

    def on_command(self, msg: ControlCommand | CardOutput) -> None:
        thrust = driven_thrusts(self.cfg.radio, msg.thrust) if self.link else tuple(msg.thrust)
        arrived = self.flight_time()
        if arrived is not None:
            lag = arrived - msg.t
            self.command_lags.append(lag)
            self.command_lag_max = max(self.command_lag_max, lag)
            self.commands_timed += 1
        self._publish(self.loop.command(msg.t, thrust, arrived))

    def on_target(self, msg: VisionTarget) -> None:
        self.loop.target(msg, repeated=self.lockstep.acknowledged(VISION_TARGET.key, msg.t))
        self._say_restarted()
        self.bus.publish(LOCKSTEP_ACK, self.lockstep.ack(VISION_TARGET.key, msg.t, msg.t, None))

    def on_state(self, msg: VehicleState) -> None:
        if self.lockstep.state_awaited(msg.t):
            # the sim waits for every member's first state: from then on, targets only
            self.bus.publish(LOCKSTEP_ACK, self.lockstep.ack(SIM_STATE.key, msg.t, msg.t, None))
        if self.active:
            ticks = self.loop.state(msg.t)
            self._say_restarted()
            self._publish(ticks)

    def tick(self, t: float) -> None:
        """An estimate at ``t``, the wall clock's tick (services/estimator/driver.py), once
        its inputs are there."""
        self._publish(self.loop.tick(t))

    def _say_restarted(self) -> None:
        if self.loop.restarted_at is not None and not self._said_restarted:
            self._said_restarted = True
            log.error("started mid-flight (t = %.3f s): no checkpoint to go on from, every "
                      "estimate is invalid (control goes to failsafe)", self.loop.restarted_at)

    def _publish(self, ticks: list[Tick]) -> None:
        for tick in ticks:
            self.bus.publish(STATE_ESTIMATE, tick.estimate)
            if tick.checkpoint is not None:
                self.bus.publish(ESTIMATOR_STATE, tick.checkpoint)
