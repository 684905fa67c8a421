"""The byte ports a card reads the radio link from: the card emulator's process
(services/card/driver.py) and ``flatnav phantom``, the vehicle beyond the RN42
(flatnav_app/phantom.py).

- :class:`FdPort`: a file descriptor already open in this process (the master side of a
  pseudo-terminal pair), set raw, so that no line discipline rewrites a byte; EIO while
  nobody holds the other side, which may open again.
- :class:`SerialPort`: a pyserial URL (``/dev/ttyUSB0``, ``socket://host:port``,
  ``loop://``), reopened after it is lost.

Each ``read()`` waits at most ``READ_TIMEOUT_S`` for bytes (a reader thread sees a stop
promptly); a lost port raises (OSError, EOFError): the reader calls ``lost()`` and tries
again ``RETRY_S`` later.
"""

from __future__ import annotations

import os
import select
import tty

import serial

READ_TIMEOUT_S = 0.05   # a read waits this long at most, so the thread sees a stop promptly
READ_SIZE = 4096
RETRY_S = 0.05          # between two attempts on a lost port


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
