"""The card emulator as its own process: the link's bytes in, ``card/output`` out.

``--port`` is a pyserial URL (``/dev/ttyUSB0``, ``socket://host:port``, ``loop://``) or
``fd:N``, a file descriptor already open in this process (the master side of the
pseudo-terminal pair the launcher made for hardware-in-the-loop; set raw, so that no line
discipline rewrites a byte): services/card/ports.py. A reader thread reads the port and
hands what it reads to the card at once (a frame drives the outputs as soon as it is read,
like the firmware's interrupt; handing it to the service's thread added up to ``POLL_S``
to every command's way to the vehicle); ``poll`` runs the card's watchdog, under the same
lock. A lost port (EIO on a pseudo-terminal whose other side is closed, end of file, a
vanished serial device) is retried every ``RETRY_S``, reopened when it is a URL; the card's
watchdog meanwhile goes to neutral. The arg ``clock`` (``sim`` when the manifest gives
none) picks the card's clock (services/card/node.py). On stop, the card's counts are
logged.
"""

from __future__ import annotations

import logging
import os
import threading
import time

from services.card.node import CardNode
from services.card.ports import RETRY_S, open_port
from services.signing import load_key

log = logging.getLogger("flatnav.card")

POLL_S = 0.002          # the card's watchdog runs this often (~ one frame's time on the wire
                        # at 115200 baud)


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
