"""The radio as its own process: thrust commands to the joystick card over a serial port.

A writer thread (:class:`SerialWriter`) owns the port, so no bus callback ever waits on
it. It opens ``port`` (a pyserial URL: /dev/rfcomm0, /dev/ttyUSB0, socket://, loop://) at
``radio.baud`` 8N1 and writes one frame per valid command (a newer command replaces one
not yet written: the latest wins), or failsafe frames at the control rate once commands
stop (flatnav/radio.py). It writes a frame only when the OS holds at most one for the
port, so commands faster than the link are dropped rather than queued; a link that
drains nothing for ``command_timeout_s`` counts as lost.

The port may be missing or vanish at any time: a Bluetooth link comes and goes
(/dev/rfcomm0 exists only while it is bound, a USB adapter can be unplugged), so a port
that cannot be opened, a failed write or a stalled link is an error to count, log and
retry, never a crash: the service keeps publishing ``radio/status`` (connected = false)
and resumes as soon as the port is back. Reopening backs off exponentially from
``BACKOFF_MIN_S`` to ``radio.reconnect_max_s``; each distinct open error is logged once.

With ``radio.rn42_setup`` (a local RN42 on a USB UART), each time the port opens the
module is set up in command mode: ``$$$`` (answered ``CMD``), the settings of
:func:`flatnav.radio.rn42_settings` (each answered ``AOK``), ``---`` (``END``). Without
an answer it goes on sending frames: the card drops the stray bytes as noise.
``%CONNECT`` / ``%DISCONNECT`` arriving on the port set ``connected``.

Signed frames: the key is read at the start (services/signing.py: ``FLATNAV_RADIO_KEY`` or
``radio.key_file``, never the scenario). Their counter starts at
:func:`flatnav.radio_link.counter_start`: from wall time, and above the reserve written in
``radio.counter_file`` by the radio before (a clock set back, or before 2015, still counts
up); the writer reserves the next counters on disk before it sends a frame beyond them.

``radio/status`` goes out at ``radio.status_rate_hz``, and at once when ``connected`` or
``failsafe`` changes. A writer thread that died of anything but the port fails the
service (the launcher restarts it) rather than leave it up and silent.
"""

from __future__ import annotations

import logging
import os
import threading
import time

import serial

from flatnav.config import Config
from flatnav.messages import RADIO_STATUS
from flatnav.radio import (RN42_ENTER, RN42_ENTERED, RN42_EXIT, RN42_EXITED, RN42_OK,
                           Rn42Status, rn42_settings)
from flatnav.radio_link import MAX_WIRE_LEN, counter_start, encode_frame, next_reserve
from services.radio.node import RadioNode
from services.signing import CounterReserve, load_key

log = logging.getLogger("flatnav.radio")

BACKOFF_MIN_S = 0.05     # first wait before reopening a port that failed to open
READ_TIMEOUT_S = 0.05    # blocking reads (the RN42's answers) wait at most this long
RN42_REPLY_S = 1.0       # longest wait for an answer of the RN42
DRAIN_POLL_S = 0.002     # while the OS still holds a frame for the port
JOIN_S = 2.0             # the writer thread's time to stop


def _queued(port) -> int:
    """Bytes the OS still holds for the port (0 where pyserial cannot tell: socket://)."""
    return getattr(port, "out_waiting", 0)


class SerialWriter(threading.Thread):
    def __init__(self, cfg: Config, node: RadioNode, key: bytes | None = None,
                 reserve: CounterReserve | None = None):
        super().__init__(name="radio-writer", daemon=True)
        self.cfg, self.node = cfg.radio, node
        self.period = 1.0 / cfg.control.rate_hz
        self.key, self.reserve = key, reserve
        self.stopping = threading.Event()
        self._opened_once = False
        self._open_error: str | None = None

    def stop(self) -> None:
        self.stopping.set()
        self.node.wake()

    def run(self) -> None:
        try:
            self._reconnecting()
        except Exception:   # a bug: logged here, and RadioDriver.poll fails the service
            log.exception("the writer thread failed")
        finally:
            self.node.port_state(False)

    def _reconnecting(self) -> None:
        backoff = BACKOFF_MIN_S
        while not self.stopping.is_set():
            port = self._open()
            if port is None:
                self.stopping.wait(backoff)
                backoff = min(2 * backoff, self.cfg.reconnect_max_s)
                continue
            backoff = BACKOFF_MIN_S
            try:
                self._serve(port, Rn42Status())
            except OSError as exc:   # serial.SerialException is an OSError
                self.node.port_state(False, error=True)
                log.error("lost %s: %s (reopening)", self.node.port, exc)
            finally:
                try:
                    port.close()
                except OSError:   # a vanished device can fail its close too: nothing to free
                    pass

    def _open(self):
        url = self.node.port
        try:
            port = serial.serial_for_url(url, baudrate=self.cfg.baud, bytesize=serial.EIGHTBITS,
                                         parity=serial.PARITY_NONE, stopbits=serial.STOPBITS_ONE,
                                         timeout=READ_TIMEOUT_S,
                                         write_timeout=self.cfg.command_timeout_s)
        except (OSError, ValueError) as exc:   # ValueError: a malformed URL
            self.node.port_state(False, error=True)
            if str(exc) != self._open_error:
                log.error("cannot open %s: %s; retrying every %g s at most", url, exc,
                          self.cfg.reconnect_max_s)
                self._open_error = str(exc)
            return None
        self._open_error = None
        log.info("opened %s at %d baud 8N1", url, self.cfg.baud)
        self.node.port_state(True, reconnect=self._opened_once)
        self._opened_once = True
        return port

    def _serve(self, port, status: Rn42Status) -> None:
        if self.cfg.rn42_setup:
            self._rn42_setup(port, status)
        while True:
            self.node.wait_due(self.period, self.stopping)
            self._drain(port)
            if self.stopping.is_set():
                return
            frame = self.node.take_frame()
            if self.reserve is not None and (
                    value := next_reserve(frame.counter, self.reserve.reserved)) is not None:
                self.reserve.write(value)   # on disk before the frame goes out
            port.write(encode_frame(frame, self.key))
            self.node.sent()
            if port.in_waiting:
                self._on_input(status, port.read(port.in_waiting))

    def _drain(self, port) -> None:
        deadline = time.monotonic() + self.cfg.command_timeout_s
        while (queued := _queued(port)) > MAX_WIRE_LEN and not self.stopping.is_set():
            if time.monotonic() > deadline:
                raise serial.SerialTimeoutException(
                    f"link stalled: {queued} bytes not sent after {self.cfg.command_timeout_s} s")
            self.stopping.wait(DRAIN_POLL_S)

    def _on_input(self, status: Rn42Status, data: bytes) -> None:
        state = status.feed(data)
        if state is not None:
            log.info("RN42: Bluetooth link %s", "connected" if state else "disconnected")
            self.node.port_state(state)

    def _expect(self, port, out: bytes, reply: bytes, status: Rn42Status) -> bool:
        port.write(out)
        got, deadline = b"", time.monotonic() + RN42_REPLY_S
        while reply not in got and time.monotonic() < deadline and not self.stopping.is_set():
            data = port.read(max(1, port.in_waiting))
            self._on_input(status, data)
            got += data
        return reply in got

    def _rn42_setup(self, port, status: Rn42Status) -> None:
        if not self._expect(port, RN42_ENTER, RN42_ENTERED, status):
            log.warning("RN42: no %s after %s (no local RN42, or its config timer is over): "
                        "sending frames without set-up", RN42_ENTERED.decode(), RN42_ENTER.decode())
            return
        for command in rn42_settings(self.cfg.baud):
            if not self._expect(port, command + b"\r", RN42_OK, status):
                log.warning("RN42: %s not accepted", command.decode())
        if self._expect(port, RN42_EXIT, RN42_EXITED, status):
            log.info("RN42 set up: %s", ", ".join(c.decode() for c in rn42_settings(self.cfg.baud)))
        else:
            log.warning("RN42: no %s after %s", RN42_EXITED.decode(), RN42_EXIT.decode().strip())


class RadioDriver:
    def __init__(self, ctx, bus, node=None, wall_clock=time.time, environ=os.environ):
        cfg = ctx.cfg
        self.bus = bus
        key = load_key(cfg.radio, environ)
        reserve, start = None, 0
        if key is not None:
            reserve = CounterReserve(cfg.radio.counter_file)
            start = counter_start(wall_clock(), reserve.reserved)
            reserve.write(next_reserve(start, reserve.reserved))   # start >= reserved
            log.info("signed frames from counter %d (reserved up to %d in %s)", start,
                     reserve.reserved, reserve.path)
        self.node = RadioNode(cfg, bus, ctx.args["port"] or cfg.radio.port, start,
                              signed=key is not None)
        self.period = 1.0 / cfg.radio.status_rate_hz
        self.next_status = 0.0
        self._shown: tuple[bool, bool] | None = None
        self.writer = SerialWriter(cfg, self.node, key, reserve)
        self.writer.start()

    def poll(self, now: float) -> float:
        if not self.writer.is_alive():   # a bug, not a port problem: fail, be restarted
            raise RuntimeError("the radio's writer thread died")
        status = self.node.status()
        shown = (status.connected, status.failsafe)
        if now >= self.next_status or shown != self._shown:
            self.bus.publish(RADIO_STATUS, status)
            self._shown, self.next_status = shown, now + self.period
        return self.next_status - now

    def finish(self) -> None:
        self.writer.stop()
        self.writer.join(JOIN_S)
        if self.writer.is_alive():
            log.warning("the writer thread did not stop within %g s (blocked on the port)", JOIN_S)
        status = self.node.status()
        self.bus.publish(RADIO_STATUS, status)
        link = self.node.link
        log.info("stopped: %d frames sent of %d built, %d commands rejected (last: %s), "
                 "%d superseded, %d errors, %d reconnects", status.frames_sent, link.frames,
                 status.rejected, link.reject_reason, link.superseded, status.errors,
                 status.reconnects)
