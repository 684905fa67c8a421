"""card service: the joystick card emulator (flatnav/card.py) on the bus, and its clock.

Bytes from the link (services/card/driver.py reads them) go to the pure card; every
output it drives is published on ``card/output``, stamped with the card's clock, one of:

- ``sim`` (hardware in the loop, the default): the latest ``sim/state`` time seen. The
  simulator is the vehicle and the card lives in it: the card is off until the first
  ``sim/state`` (bytes before it are dropped and counted), then powers on. Outputs
  thus never carry a time the sim has not reached (the sim ignores those) nor go back
  when the sim starts (the bus drops those): a card on wall time before the first state
  would do both.
- ``wall`` (a card on the bench, no simulator): the wall seconds since the service
  started; ``sim/state`` is not read.
"""

from __future__ import annotations

from flatnav.card import Card
from flatnav.config import Config
from flatnav.messages import CARD_OUTPUT, SIM_STATE
from flatnav.state import VehicleState
from services.bus import Bus

CLOCKS = ("sim", "wall")
DEFAULT_CLOCK = "sim"


class CardNode:
    def __init__(self, cfg: Config, bus: Bus, clock: str = DEFAULT_CLOCK,
                 key: bytes | None = None):
        if clock not in CLOCKS:
            raise ValueError(f"card clock {clock!r} is not one of {CLOCKS}")
        self.bus, self.clock = bus, clock
        self.card = Card(cfg.radio, key)
        self.sim_t: float | None = None
        self.unpowered_bytes = 0
        if clock == "sim":
            bus.subscribe(SIM_STATE, self.on_state)

    def on_state(self, state: VehicleState) -> None:
        self.sim_t = state.t

    def now(self, wall_s: float) -> float | None:
        """The card's time, given the wall seconds since the start; None while it is off."""
        return wall_s if self.clock == "wall" else self.sim_t

    def feed(self, data: bytes, wall_s: float) -> None:
        now = self.now(wall_s)
        if now is None:
            self.unpowered_bytes += len(data)
            return
        for out in self.card.feed(data, now):
            self.bus.publish(CARD_OUTPUT, out)

    def tick(self, wall_s: float) -> None:
        now = self.now(wall_s)
        out = None if now is None else self.card.tick(now)
        if out is not None:
            self.bus.publish(CARD_OUTPUT, out)
