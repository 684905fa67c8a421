"""The sim as its own process: start once every other node is alive, then step.

It waits until every other node of the manifest holds its liveliness token (so
nothing it publishes is lost), then starts (a restarted sim from the last state it
published, which the bus remembers: the recorder answers for it): in ``lockstep`` it advances on the
command and the barrier (services/sim/node.py), in ``realtime`` it steps every
control period of wall time (``control.rate_hz`` of the config). When a node comes
back after a restart (or every node, after the router's), a lockstep sim sends again
what its barrier waits on, and the flight goes on where it stopped; so does a lockstep sim
that has seen nothing new for ``STALL_RESEND_S`` (a liveliness token says a node is up, not
that its subscriptions have reached every router: across several hosts the first state
could be lost, and the flight stalled at t = 0). While a node of the
flight is not alive, a lockstep sim holds (and says so): nothing goes by that the node
should have seen or recorded.

In ``realtime`` the frames are rendered on a thread of their own (``sim-frames``), in slot
order, so that a step never waits for a render (2-3 ms, longer than a 500 Hz period: each
frame cost a late step there); the process's GIL switch interval is ``GIL_SWITCH_S`` so
that the stepping thread gets the interpreter back from the renderer within it. Lockstep
renders in the step, as the barrier needs.
"""

from __future__ import annotations

import logging
import queue
import sys
import threading
import time

from flatnav.messages import SIM_STATE

log = logging.getLogger("flatnav.sim")
GIL_SWITCH_S = 0.0005   # realtime: the longest the renderer keeps the stepping thread waiting
JOIN_S = 2.0            # the frames thread's last renders at the stop
STALL_RESEND_S = 1.0    # lockstep: nothing new this long, send again what the barrier waits on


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
        self.stall_resends = 0
        self._progress: tuple | None = None   # lockstep: what the barrier waits on, and since
        self._progress_at = 0.0
        self._frames: queue.SimpleQueue | None = None
        if self.mode == "realtime":
            self._frames = queue.SimpleQueue()
            node.frame_worker = self._frames.put
            self._renderer = threading.Thread(target=self._render, name="sim-frames",
                                              daemon=True)
            self._renderer.start()
            sys.setswitchinterval(GIL_SWITCH_S)

    def _render(self) -> None:
        while (slots := self._frames.get()) is not None:
            for slot in slots:
                self.node.publish_frame(self.node.sim.frame(slot))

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
            self._resend_when_stalled(now)
            return None
        if now >= self.next_tick:
            self.node.tick()
            self.next_tick += self.period
            if now - self.next_tick > self.period:
                # the sim itself fell behind (a stalled process): sim time slips rather than
                # running a burst of ticks on one stale command, which no vehicle would see
                self.slips += 1
                self.next_tick = now + self.period
        # from the clock after the tick, not ``now``: a tick that rendered a frame took
        # milliseconds, and waiting a whole period from before it made every frame's next
        # state that much late (a +3 ms / -3 ms pair of intervals at 15 Hz)
        return self.next_tick - time.monotonic()

    def _resend_when_stalled(self, now: float) -> None:
        progress = (self.node.state.t, tuple(self.node.barrier.waiting_on()))
        if progress != self._progress:
            self._progress, self._progress_at = progress, now
        elif now - self._progress_at >= STALL_RESEND_S and not self.node.held \
                and not self.node.finished:
            log.info("nothing new for %.1f s: sending again what the barrier waits on (%s; "
                     "state of t = %.3f s)", now - self._progress_at,
                     ", ".join(progress[1]) or "-", self.node.state.t)
            self.stall_resends += 1
            self._progress_at = now
            self.node.resend_waiting()

    def finish(self) -> None:
        if self._frames is not None:
            self._frames.put(None)
            self._renderer.join(JOIN_S)
        log.info("stopped at t = %.3f s (finished %s, stale commands %d, real time: %d steps "
                 "on an older command, %d slips, %d steps levelling on a lost link; lockstep: %d "
                 "resends after a stall)",
                 self.node.state.t, self.node.finished, self.node.stale_commands,
                 self.node.late_commands, self.slips, self.node.link_lost_steps,
                 self.stall_resends)
