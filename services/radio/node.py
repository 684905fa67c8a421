"""The radio service's bus side and the state it shares with its writer thread.

:meth:`RadioNode.on_command` runs on the bus's delivery and never blocks: under a lock
held only for :class:`flatnav.radio.RadioLink`'s bookkeeping it takes the command and
wakes the writer thread (services/radio/driver.py), which owns the serial port and asks
for frames with :meth:`wait_due`, :meth:`take_frame` and :meth:`sent`, and reports the
port's state with :meth:`port_state`. :meth:`status` is the ``radio/status`` message.
"""

from __future__ import annotations

import logging
import threading
import time

from flatnav.config import Config
from flatnav.messages import CONTROL_COMMAND, ControlCommand, RadioStatus
from flatnav.radio import RadioLink
from flatnav.radio_link import Frame
from services.bus import Bus

log = logging.getLogger("flatnav.radio")

REJECT_LOG_EVERY_S = 1.0


class RadioNode:
    def __init__(self, cfg: Config, bus: Bus, port: str, counter_base: int = 0,
                 signed: bool = False):
        self.port = port
        self.link = RadioLink(cfg.radio, counter_base, signed)
        self.cond = threading.Condition()
        self.t = 0.0                 # latest command's sim time
        self.connected = False
        self.errors = 0
        self.reconnects = 0
        self._reject_logged = -1e9
        bus.subscribe(CONTROL_COMMAND, self.on_command)

    def on_command(self, cmd: ControlCommand) -> None:
        with self.cond:
            now = time.monotonic()
            self.t = max(self.t, cmd.t)
            if self.link.on_command(cmd, now):
                self.cond.notify()
                return
            if now - self._reject_logged < REJECT_LOG_EVERY_S:
                return
            self._reject_logged = now
            rejected, reason = self.link.rejected, self.link.reject_reason
        log.warning("command at t = %.3f s not forwarded (%d so far): %s", cmd.t, rejected,
                    reason)

    # -- the writer thread's side ------------------------------------------------------
    def wait_due(self, period_s: float, stop: threading.Event) -> None:
        """Until a frame is due (or ``stop`` is set)."""
        with self.cond:
            while not stop.is_set():
                now = time.monotonic()
                wait = self.link.next_due(now, period_s) - now
                if wait <= 0:
                    return
                self.cond.wait(wait)

    def wake(self) -> None:
        with self.cond:
            self.cond.notify_all()

    def take_frame(self) -> Frame:
        with self.cond:
            return self.link.next_frame(time.monotonic())

    def sent(self) -> None:
        with self.cond:
            self.link.sent(time.monotonic())

    def port_state(self, connected: bool, error: bool = False, reconnect: bool = False) -> None:
        with self.cond:
            self.connected = connected
            self.errors += error
            self.reconnects += reconnect

    # -- status ----------------------------------------------------------------------
    def status(self) -> RadioStatus:
        with self.cond:
            link = self.link
            latency = None if link.latency_s is None else link.latency_s * 1e3
            return RadioStatus(t=self.t, connected=self.connected,
                               frames_sent=link.frames_sent, errors=self.errors,
                               failsafe=link.failsafe, port=self.port, latency_ms=latency,
                               rejected=link.rejected, reconnects=self.reconnects)
