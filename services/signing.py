"""The radio link's secrets and state on disk: the signing key (docs/radio-protocol.md
section 4) and the reserve of frame counters (flatnav/radio_link.py ``counter_start``).

The key is read where the radio and the card start, never from the scenario (the config is
recorded with every flight): ``FLATNAV_RADIO_KEY``, else the file ``radio.key_file``, as 32
hex digits. A key file that its group or others can read or write is refused, as ssh
refuses such a private key.

The counter reserve is one decimal number in ``radio.counter_file``: every counter below it
may have been sent. The radio writes the next reserve (atomically: a temporary file
renamed over it) before it sends the first frame above the current one.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Mapping

from flatnav.config import ConfigError, RadioConfig
from flatnav.radio_link import parse_key

KEY_VARIABLE = "FLATNAV_RADIO_KEY"


class SigningError(ConfigError):
    """A key or counter file that cannot be used: the service does not start."""


def load_key(cfg: RadioConfig, environ: Mapping[str, str]) -> bytes | None:
    """The shared signing key (None: unsigned frames)."""
    if environ.get(KEY_VARIABLE):
        try:
            return parse_key(environ[KEY_VARIABLE])
        except ValueError as exc:
            raise SigningError(f"{KEY_VARIABLE}: {exc}") from None
    if not cfg.key_file:
        return None
    path = Path(cfg.key_file).expanduser()
    try:
        mode = path.stat().st_mode
        text = path.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise SigningError(f"radio.key_file {path}: {exc}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SigningError(f"radio.key_file {path}: others can read it (mode "
                           f"{stat.S_IMODE(mode):04o}): chmod 600 {path}")
    try:
        return parse_key(text)
    except ValueError as exc:
        raise SigningError(f"radio.key_file {path}: {exc}") from None


class CounterReserve:
    """The counters reserved in ``radio.counter_file``."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path).expanduser()
        self.reserved: int | None = self._read()

    def _read(self) -> int | None:
        try:
            text = self.path.read_text(encoding="ascii").strip()
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError) as exc:
            raise SigningError(f"radio.counter_file {self.path}: {exc}") from None
        if not text.isdigit():
            raise SigningError(f"radio.counter_file {self.path}: {text[:40]!r} is not a "
                               "counter (remove the file to count from the clock alone)")
        return int(text)

    def write(self, value: int) -> None:
        """Reserve the counters below ``value`` (flatnav.radio_link.next_reserve), on disk
        before return."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            with open(tmp, "w", encoding="ascii") as f:
                f.write(f"{value}\n")
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
        except OSError as exc:
            raise SigningError(f"radio.counter_file {self.path}: {exc}") from None
        self.reserved = value
