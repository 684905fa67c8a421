"""The radio's pure logic (docs/radio-protocol.md): which command reaches the joystick card, the
radio's failsafe watchdog, and the RN42 Bluetooth module's status strings and set-up.

:class:`RadioLink` turns control commands into frames (:class:`flatnav.radio_link.Frame`;
the services encode them with :func:`flatnav.radio_link.encode_frame`):

- A command is forwarded only if its four thrusts are finite and inside the calibration's
  [thrust_min_n, thrust_max_n]; anything else is rejected (counted, its reason kept) and
  never reaches the card. A ``failsafe``-mode command is forwarded, its frame flagged.
- The latest valid command wins: one not yet sent is replaced by a newer one (counted in
  ``superseded``), never queued behind it.
- No valid command for ``command_timeout_s``: failsafe frames (neutral codes, failsafe
  flag, the armed flag as it was). Only a fresh valid command ends them, one received at
  or after the moment the failsafe began; a late one stamped before it is ``stale``.
- Armed from the first valid command on; before it, unarmed failsafe frames.
- Sequence numbers count frames (u16, wrapping). With a key, frames carry a 48-bit counter
  that starts at ``counter_base`` and increases by one per frame (the service derives the
  base from wall time, see services/radio/driver.py).
- ``latency_s``: from :meth:`RadioLink.on_command` of the last command sent to
  :meth:`RadioLink.sent` of the frame that carried it.

Times are the caller's clock in seconds (the service: monotonic).
"""

from __future__ import annotations

import math
import re

from flatnav.config import RadioConfig
from flatnav.messages import ControlCommand
from flatnav.radio_link import COUNTER_MAX, Frame, codes_for, neutral_codes

SEQ_MASK = 0xFFFF


class RadioLink:
    def __init__(self, cfg: RadioConfig, counter_base: int = 0, signed: bool = False):
        """``counter_base``: the first signed frame's counter; ``signed``: frames carry the
        counter and a MAC (the writer holds the key)."""
        if not 0 <= counter_base <= COUNTER_MAX:
            raise ValueError(f"counter_base {counter_base} is not a 48-bit counter")
        self.cfg = cfg
        self.signed = signed
        self._neutral = neutral_codes(cfg)
        self._codes = self._neutral
        self._command_failsafe = False
        self._armed = False
        self._valid_at = -math.inf       # arrival of the latest valid command
        self._not_before = -math.inf     # a command arriving earlier is stale
        self._pending_at: float | None = None   # arrival of a valid command not sent yet
        self._carried_at: float | None = None   # arrival of the command in the last frame
        self._watchdog_frame_at: float | None = None   # last neutral (watchdog) frame
        self._seq = 0
        self._counter = counter_base
        self.frames = 0                  # built
        self.frames_sent = 0             # reported written by sent()
        self.rejected = 0
        self.superseded = 0
        self.reject_reason: str | None = None
        self.latency_s: float | None = None
        self.failsafe = True             # the last frame built is a failsafe frame

    # -- commands --------------------------------------------------------------------
    def _problem(self, cmd: ControlCommand, now: float) -> str | None:
        if len(cmd.thrust) != 4:
            return f"expected 4 thrusts, got {len(cmd.thrust)}"
        lo, hi = self.cfg.thrust_min_n, self.cfg.thrust_max_n
        for i, v in enumerate(cmd.thrust):
            if not math.isfinite(v):
                return f"thrust[{i}] = {v} is not finite"
            if not lo <= v <= hi:
                return f"thrust[{i}] = {v:g} N is outside [{lo:g}, {hi:g}] N"
        if now < self._not_before:
            return "stale: received before the failsafe began or the latest command"
        return None

    def on_command(self, cmd: ControlCommand, now: float) -> bool:
        """Take a command received at ``now``; False (counted, reason kept) if refused."""
        problem = self._problem(cmd, now)
        if problem is not None:
            self.rejected += 1
            self.reject_reason = problem
            return False
        if self._pending_at is not None:
            self.superseded += 1
        self._codes = codes_for(self.cfg, cmd.thrust)
        self._command_failsafe = cmd.mode == "failsafe"
        self._armed = True
        self._valid_at = self._not_before = self._pending_at = now
        return True

    # -- frames ----------------------------------------------------------------------
    def _timeout_at(self) -> float:
        return self._valid_at + self.cfg.command_timeout_s

    def next_due(self, now: float, period_s: float) -> float:
        """When the next frame is due (``<= now``: at once): a new command at once; none
        between commands; watchdog frames every ``period_s`` once the timeout is reached."""
        if self._pending_at is not None:
            return now
        timeout_at = self._timeout_at()
        last = self._watchdog_frame_at
        if last is not None and last >= timeout_at:
            return last + period_s
        return timeout_at

    @property
    def next_counter(self) -> int:
        """The counter the next signed frame carries."""
        return self._counter

    def next_frame(self, now: float) -> Frame:
        """The frame to send at ``now``: the latest valid command, or the watchdog's
        failsafe frame when it is older than ``command_timeout_s``."""
        if now >= self._timeout_at():
            self._not_before = max(self._not_before, self._timeout_at())
            codes, failsafe, self._carried_at = self._neutral, True, None
            self._watchdog_frame_at = now
        else:
            codes, failsafe = self._codes, self._command_failsafe
            self._carried_at = self._pending_at
        self._pending_at = None
        frame = Frame(self._seq, codes, self._armed, failsafe,
                      self._counter if self.signed else None)
        self._seq = (self._seq + 1) & SEQ_MASK
        self._counter += 1
        self.frames += 1
        self.failsafe = failsafe
        return frame

    def sent(self, now: float) -> None:
        """The last frame from :meth:`next_frame` has been written at ``now``."""
        self.frames_sent += 1
        if self._carried_at is not None:
            self.latency_s = now - self._carried_at
            self._carried_at = None


# -- the RN42 (Roving Networks / Microchip Bluetooth SPP module) ---------------------------

RN42_ENTER, RN42_ENTERED = b"$$$", b"CMD"     # command mode: no line end after $$$
RN42_EXIT, RN42_EXITED = b"---\r", b"END"
RN42_OK = b"AOK"
RN42_STATUS_PREFIX = "%"
# SU,<rate>: only the first two characters of the rate's name count (RN42 user guide)
RN42_BAUD_CODES = {1200: "12", 2400: "24", 4800: "48", 9600: "96", 19200: "19", 28800: "28",
                   38400: "38", 57600: "57", 115200: "11", 230400: "23", 460800: "46",
                   921600: "92"}
_STATUS = re.compile(re.escape(RN42_STATUS_PREFIX.encode()) + rb"(DIS)?CONNECT")
_KEEP = len(RN42_STATUS_PREFIX + "DISCONNECT") - 1   # kept between reads: a string split in two


def rn42_settings(baud: int) -> list[bytes]:
    """The set-up commands (each sent with a CR, answered AOK): status strings ``%CONNECT``
    and ``%DISCONNECT`` on the local serial port (SO,%), and the UART at ``baud`` (SU) when
    the RN42 offers that rate. Stored in the module's flash; they take effect when it
    next boots."""
    commands = [f"SO,{RN42_STATUS_PREFIX}".encode()]
    if baud in RN42_BAUD_CODES:
        commands.append(f"SU,{RN42_BAUD_CODES[baud]}".encode())
    return commands


class Rn42Status:
    """Finds the RN42's ``%CONNECT`` / ``%DISCONNECT`` status strings in a byte stream."""

    def __init__(self):
        self._tail = b""

    def feed(self, data: bytes) -> bool | None:
        """The Bluetooth link's state after the last status string in ``data`` (True:
        connected), or None if it holds none."""
        buf = self._tail + data
        state, end = None, 0
        for m in _STATUS.finditer(buf):
            state, end = m.group(1) is None, m.end()
        self._tail = buf[max(end, len(buf) - _KEEP):]
        return state
