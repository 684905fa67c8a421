"""``python -m services.sim``: the simulator as its own process on Zenoh.

It waits until the services named by ``--wait-for`` hold their liveliness
tokens (so nothing it publishes is lost), then starts: in ``lockstep`` it
advances on the command and the planner's acknowledgements, in ``realtime``
it steps every control period of wall time (``CONTROL_RATE_HZ`` of the config).
When control comes back after a restart, a lockstep sim sends it the state
still waiting for a command, and the flight goes on where it stopped.
"""

from __future__ import annotations

import logging
import sys

from flatnav.messages import SERVICES
from services.runtime import base_parser, run_service
from services.sim.node import MODES, SimNode

log = logging.getLogger("flatnav.sim")


class SimDriver:

    def __init__(self, cfg, bus, mode: str, wait_for: set[str]):
        self.node = SimNode(cfg, bus, mode)
        self.mode = mode
        self.period = 1.0 / cfg.control.rate_hz
        self.alive = bus.watch_alive()
        self.wait_for = wait_for
        self.started = False
        self.next_tick = 0.0
        self._missing: set[str] = set()   # services whose token went away after the start
        self.slips = 0

    def poll(self, now: float) -> float | None:
        if not self.started:
            if not self.wait_for <= self.alive:
                return None
            log.info("all of %s alive: starting in %s", sorted(self.wait_for), self.mode)
            self.started, self.next_tick = True, now + self.period
            self.node.start()
        missing = self.wait_for - self.alive
        back, self._missing = self._missing - missing, missing
        if "control" in back:
            log.info("control is back: sending it the state at t = %.3f s again",
                     self.node.state.t)
            self.node.republish_state()
        if self.mode != "realtime":
            return None
        if now >= self.next_tick:
            self.node.tick()
            self.next_tick += self.period
            if now - self.next_tick > self.period:
                # the sim itself fell behind (a stalled process): sim time slips rather than
                # running a burst of ticks on one stale command, which no vehicle would see
                self.slips += 1
                self.next_tick = now + self.period
        return self.next_tick - now

    def finish(self) -> None:
        log.info("stopped at t = %.3f s (finished %s, stale commands %d, real time: %d steps "
                 "on an older command, %d slips)", self.node.state.t, self.node.finished,
                 self.node.stale_commands, self.node.late_commands, self.slips)


def main(argv: list[str] | None = None) -> int:
    parser = base_parser("sim")
    parser.add_argument("--mode", choices=MODES, default="lockstep", help="default: lockstep")
    parser.add_argument("--wait-for", default=",".join(s for s in SERVICES if s != "sim"),
                        help="comma-separated services to wait for before starting "
                             "(default: all the others)")
    return run_service("sim", lambda cfg, bus, args: SimDriver(
        cfg, bus, args.mode, {s for s in args.wait_for.split(",") if s}), argv, parser,
        direct=True)   # on the lockstep round trip: no thread hand-off


if __name__ == "__main__":
    sys.exit(main())
