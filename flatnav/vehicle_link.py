"""The vehicle's end of the command link: which thrusts a control period applies.

The rule of a lost link (beyond the paper, as the Phantom's autopilot and every flight
stack do: PX4 after ``COM_OF_LOSS_T``, the Crazyflie after 500 ms): the vehicle holds the
latest command it received (zero-order hold) until that command is older than
``sim.link_loss_s``; from then on it levels and descends on its own
(flatnav.control.failsafe_command on its own state) until a fresh command arrives.

A command is received unless a scheduled ``faults.command_gaps`` window covers the state
it was computed for: the same rule in lockstep (where a gap is a schedule, so the flight
is deterministic) and in real time (where a gap is also whatever the link loses). Before
the first command the vehicle sits on the ground, thrusts off; resumed in flight (a
restarted simulator) it levels until a command arrives.
"""

from __future__ import annotations

from dataclasses import dataclass

from flatnav.config import Config
from flatnav.control import failsafe_command
from flatnav.state import VehicleState

NO_THRUST = (0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class LinkStep:
    thrust: tuple[float, float, float, float]
    lost: bool          # the link-loss rule is flying the vehicle
    received: bool      # this period's command reached the vehicle


def in_command_gap(cfg: Config, t: float) -> bool:
    """Whether a scheduled ``faults.command_gaps`` window covers a command computed for ``t``."""
    return any(g.start_s <= t < g.start_s + g.duration_s for g in cfg.faults.command_gaps)


def link_lost(cfg: Config, t: float, last_t: float | None) -> bool:
    """The rule: at ``t``, the latest command received (at ``last_t``) is too old to fly."""
    return last_t is None or t - last_t > cfg.sim.link_loss_s


class VehicleLink:
    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.last_t: float | None = None      # time of the latest command received
        self._thrust = NO_THRUST
        self._airborne = False

    def resume(self) -> None:
        """Resumed in flight: no command received yet, but not on the ground."""
        self._airborne = True

    def step(self, state: VehicleState, cmd_t: float | None = None,
             thrust=NO_THRUST) -> LinkStep:
        """The thrusts for the period starting at ``state``; ``cmd_t``/``thrust``: the
        latest command that arrived (None: none), computed for the state at ``cmd_t``."""
        received = cmd_t is not None and not in_command_gap(self.cfg, cmd_t)
        if received and (self.last_t is None or cmd_t >= self.last_t):
            self.last_t, self._thrust = cmd_t, tuple(thrust)
        if self.last_t is None and not self._airborne:
            return LinkStep(NO_THRUST, False, received)   # on the ground, not armed yet
        if link_lost(self.cfg, state.t, self.last_t):
            out = failsafe_command(self.cfg.control, self.cfg.vehicle, state)
            return LinkStep(out.thrust, True, received)
        return LinkStep(self._thrust, False, received)
