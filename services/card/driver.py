"""The card emulator as its own process: the link's bytes in, ``card/output`` out.

``--port`` is a pyserial URL (``/dev/ttyUSB0``, ``socket://host:port``, ``loop://``) or
``fd:N``, a file descriptor already open in this process (the master side of the
pseudo-terminal pair the launcher made for hardware-in-the-loop; it is set raw, so
that no line discipline rewrites a byte). A reader thread reads the port and hands what it
reads to the card at once (a frame drives the outputs as soon as it is read, like the
firmware's interrupt; handing it to the service's thread added up to ``POLL_S`` to every
command's way to the vehicle); ``poll`` runs the card's watchdog, under the same lock. A lost port (EIO on a pseudo-terminal whose other side is closed,
end of file, a vanished serial device) is retried every ``RETRY_S``, reopened when it
is a URL; the card's watchdog meanwhile goes to neutral. The arg ``clock`` (``sim``
when the manifest gives none) picks the card's clock (services/card/node.py). On stop,
the card's counts are logged.
"""

from __future__ import annotations

import logging
import os
import select
import threading
import time
import tty

import serial

from services.card.node import CardNode
from services.signing import load_key

log = logging.getLogger("flatnav.card")

READ_TIMEOUT_S = 0.05   # a read waits this long at most, so the thread sees a stop promptly
READ_SIZE = 4096
RETRY_S = 0.05          # between two attempts on a lost port
POLL_S = 0.002          # the card's watchdog runs this often (~ one frame's time on the wire
                        # at 115200 baud)


class FdPort:
    """An open file descriptor, read with select and os.read."""

    def __init__(self, fd: int):
        self.fd = fd
        if os.isatty(fd):
            tty.setraw(fd)

    def read(self) -> bytes:
        ready, _, _ = select.select([self.fd], [], [], READ_TIMEOUT_S)
        if not ready:
            return b""
        data = os.read(self.fd, READ_SIZE)   # EIO while nobody holds the other side
        if not data:
            raise EOFError("end of file")
        return data

    def lost(self) -> None:
        """The descriptor stays: the other side may open again."""

    def close(self) -> None:
        os.close(self.fd)


class SerialPort:
    """A pyserial URL, reopened after it is lost."""

    def __init__(self, url: str, baud: int):
        self.url, self.baud = url, baud
        self.ser = self._open()

    def _open(self) -> serial.SerialBase:
        return serial.serial_for_url(self.url, baudrate=self.baud, timeout=READ_TIMEOUT_S)

    def read(self) -> bytes:
        if self.ser is None:
            self.ser = self._open()
        return self.ser.read(max(1, self.ser.in_waiting))

    def lost(self) -> None:
        if self.ser is not None:
            self.ser.close()
            self.ser = None

    def close(self) -> None:
        self.lost()


def open_port(spec: str, baud: int) -> FdPort | SerialPort:
    if spec.startswith("fd:"):
        return FdPort(int(spec[3:]))
    return SerialPort(spec, baud)


class CardDriver:
    def __init__(self, ctx, bus, node=None, environ=os.environ):
        # the entry has no node: built here, with its clock and the key in its "flash"
        self.node = CardNode(ctx.cfg, bus, ctx.args["clock"], load_key(ctx.cfg.radio, environ))
        self.port = open_port(ctx.args["port"], ctx.cfg.radio.baud)
        self.port_name = ctx.args["port"]
        self.start = time.monotonic()
        self._card = threading.Lock()   # the reader's frames and poll's watchdog, one at a time
        self.port_errors = 0
        self.bytes_read = 0
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read_loop, name="card-reader", daemon=True)
        self._reader.start()
        log.info("reading %s, on the %s clock", self.port_name, self.node.clock)

    def _read_loop(self) -> None:
        down = False
        while not self._stop.is_set():
            try:
                data = self.port.read()
            except (OSError, EOFError) as exc:   # serial.SerialException is an OSError
                self.port_errors += 1
                if not down:
                    log.warning("%s lost (%s): retrying every %g s", self.port_name, exc, RETRY_S)
                down = True
                self.port.lost()
                self._stop.wait(RETRY_S)
                continue
            if data:
                if down:
                    log.info("%s back", self.port_name)
                down = False
                with self._card:
                    self.bytes_read += len(data)
                    self.node.feed(data, time.monotonic() - self.start)

    def poll(self, now: float) -> float:
        with self._card:
            self.node.tick(now - self.start)
        return POLL_S

    def finish(self) -> None:
        self._stop.set()
        self._reader.join(timeout=1.0)
        self.port.close()
        log.info("%s: %d bytes read (%d before the card was on), %d port errors; card %s",
                 self.port_name, self.bytes_read, self.node.unpowered_bytes, self.port_errors,
                 self.node.card.summary())
