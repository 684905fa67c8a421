"""The sim as its own process: start once every other node is alive, then step.

It waits until every other node of the manifest holds its liveliness token (so
nothing it publishes is lost), then starts: in ``lockstep`` it advances on the
command and the barrier (services/sim/node.py), in ``realtime`` it steps every
control period of wall time (``CONTROL_RATE_HZ`` of the config). When a node that
consumes ``sim/state`` comes back after a restart, a lockstep sim sends it the
state still waiting for a command, and the flight goes on where it stopped.
"""

from __future__ import annotations

import logging

from flatnav.messages import SIM_STATE

log = logging.getLogger("flatnav.sim")


class SimDriver:
    def __init__(self, ctx, bus, node):
        self.node = node
        self.mode = node.mode
        self.period = 1.0 / ctx.cfg.control.rate_hz
        self.alive = bus.watch_alive()
        self.wait_for = ctx.manifest.others(ctx.name)
        self.state_consumers = ctx.manifest.consumers(SIM_STATE.key)
        self.started = False
        self.next_tick = 0.0
        self._missing: set[str] = set()   # nodes whose token went away after the start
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
        if back & self.state_consumers:
            log.info("%s back: sending the state at t = %.3f s again",
                     ", ".join(sorted(back & self.state_consumers)), self.node.state.t)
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
                 "on an older command, %d slips, %d steps levelling on a lost link)",
                 self.node.state.t, self.node.finished, self.node.stale_commands,
                 self.node.late_commands, self.slips, self.node.link_lost_steps)
