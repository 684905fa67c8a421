"""The sim as its own process: start once every other node is alive, then step.

It waits until every other node of the manifest holds its liveliness token (so
nothing it publishes is lost), then starts (a restarted sim from the last state it
published, which the bus remembers: the recorder answers for it): in ``lockstep`` it advances on the
command and the barrier (services/sim/node.py), in ``realtime`` it steps every
control period of wall time (``CONTROL_RATE_HZ`` of the config). When a node comes
back after a restart (or every node, after the router's), a lockstep sim sends again
what its barrier waits on, and the flight goes on where it stopped. While a node of the
flight is not alive, a lockstep sim holds (and says so): nothing goes by that the node
should have seen or recorded.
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
        last = bus.fetch_latest(SIM_STATE)   # a restarted sim: the bus remembers where it was
        if last is not None:
            node.resume(last)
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
        if self.mode == "lockstep" and bool(missing) != self.node.held:
            if missing:
                log.warning("%s not alive: holding the simulation at t = %.3f s (the barrier "
                            "waits for: %s) until it is back", ", ".join(sorted(missing)),
                            self.node.state.t, ", ".join(self.node.barrier.waiting_on()) or "-")
            self.node.hold(bool(missing))
        if back:
            log.info("%s back: sending what the barrier waits on again (state of t = %.3f s)",
                     ", ".join(sorted(back)), self.node.state.t)
            self.node.resend_waiting()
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
