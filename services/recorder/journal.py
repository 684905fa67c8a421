"""The recorder's journal: every payload it received, appended to ``<part>.journal`` as it
arrives and before the recorder acknowledges it, so a SIGKILL loses nothing it had.

The MCAP part is written later, in chunks; what a killed recorder had received but not
yet flushed into its part is in its journal (one ``write(2)`` a record: once the call
returns the bytes are the kernel's, and survive the process). The next recorder of the
flight copies the records its part lacks into its own part (services/recorder/driver.py),
then removes the journal; a recorder that finishes its part removes its own.

Record: ``<Q seq><I key length><I payload length>``, key (UTF-8), payload; ``seq`` counts
from 1 and is the MCAP message sequence of the record in the part (services/mcap_log.py),
so the part's sequences say which records it lacks. A torn last record (a disk that
filled) ends the read.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import Iterator

_HEAD = struct.Struct("<QII")
SUFFIX = ".journal"


def journal_path(part: str | Path) -> Path:
    return Path(str(part) + SUFFIX)


class Journal:
    def __init__(self, part: str | Path):
        self.path = journal_path(part)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        self.seq = 0
        self.failed: str | None = None   # why appending stopped (a full disk)

    def append(self, key: str, payload: bytes) -> int:
        """The record's sequence number; 0 when the journal cannot grow (reported in
        ``failed``: the part itself goes on)."""
        if self.failed:
            return 0
        raw = key.encode()
        try:
            os.write(self._fd, _HEAD.pack(self.seq + 1, len(raw), len(payload)) + raw + payload)
        except OSError as exc:
            self.failed = f"{type(exc).__name__}: {exc}"
            return 0
        self.seq += 1
        return self.seq

    def remove(self) -> None:
        """The part is complete: the journal is not needed."""
        os.close(self._fd)
        self.path.unlink(missing_ok=True)


def read_journal(path: str | Path) -> Iterator[tuple[int, str, bytes]]:
    """(seq, key, payload) of each whole record, in order."""
    data = Path(path).read_bytes()
    at = 0
    while at + _HEAD.size <= len(data):
        seq, nk, np_ = _HEAD.unpack_from(data, at)
        end = at + _HEAD.size + nk + np_
        if end > len(data):
            return
        key = data[at + _HEAD.size:at + _HEAD.size + nk].decode()
        yield seq, key, data[at + _HEAD.size + nk:end]
        at = end


def earlier_journals(part: str | Path) -> list[Path]:
    """The journals other recorders of this flight left (parts ``<stem>.mcap``,
    ``<stem>.partN.mcap`` beside ``part``), oldest part first."""
    part = Path(part)
    stem = part.name.split(".part")[0].removesuffix(".mcap")
    found = [p for p in part.parent.glob(f"{stem}*.mcap{SUFFIX}")
             if p != journal_path(part)]

    def part_number(p: Path) -> int:
        name = p.name.removesuffix(".mcap" + SUFFIX)
        return int(name.rsplit(".part", 1)[1]) if ".part" in name else 0
    return sorted(found, key=part_number)
