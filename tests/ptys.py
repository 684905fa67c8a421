"""Pseudo-terminal pairs for the serial-link tests (the radio, the card, the link itself).

A :class:`PtyPair` is what the launcher makes for hardware in the loop: both sides raw, so
that no line discipline rewrites a byte; ``path`` is the slave side's device, which the
radio opens with pyserial; the master side is what the card (or a test standing for it)
reads.
"""
from __future__ import annotations

import os
import select
import tty


class PtyPair:
    def __init__(self, keep_slave: bool = True):
        """``keep_slave=False``: the slave is closed at once, so the master reads EIO while
        nobody holds it (a radio that went away)."""
        self.master, self.slave = os.openpty()
        for fd in (self.master, self.slave):
            tty.setraw(fd)
        self.path = os.ttyname(self.slave)
        if not keep_slave:
            os.close(self.slave)
            self.slave = None

    def write(self, data: bytes) -> None:
        """Into the master: what the radio reads from its port."""
        os.write(self.master, data)

    def read_raw(self, timeout_s: float) -> bytes:
        """What the master has within ``timeout_s`` (b"" if nothing)."""
        ready, _, _ = select.select([self.master], [], [], max(0.0, timeout_s))
        return os.read(self.master, 4096) if ready else b""

    def close(self) -> None:
        """Both sides; a side already closed (by a driver that owned it) is skipped."""
        for fd in (self.master, self.slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.master = self.slave = None
