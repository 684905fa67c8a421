"""MCAP recording and reading: one channel per topic, ``json`` + ``jsonschema``.

Payloads are written byte for byte as they crossed the bus, in arrival order;
log and publish times are the message's sim time (ns). The config the flight
ran with is stored as metadata ``flatnav.config`` (replay uses it).

Reading is sequential (file order = arrival order) and tolerates a file that
was never finished (a recorder killed with SIGKILL): every complete chunk is
read, the torn tail is reported, not raised.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import mcap.writer
import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from flatnav.messages import BY_KEY, DEFAULT_PREFIX, DecodeError, decode, topic_for_key

ZSTD_LEVEL = 1   # mcap compresses chunks at zstd's default level 3; 1 is 4x faster, 15 % larger
CONFIG_METADATA = "flatnav.config"   # {"json": the config as JSON, "prefix": the key prefix}
TOPICS_METADATA = "flatnav.topics"   # {"keys": JSON list of the topic keys flatnav had}


class _ChunkCompressor:
    """What mcap's Writer calls as ``zstandard.compress``, at ``ZSTD_LEVEL`` (same format)."""
    _context = zstandard.ZstdCompressor(level=ZSTD_LEVEL)

    @classmethod
    def compress(cls, data: bytes) -> bytes:
        return cls._context.compress(data)


mcap.writer.zstandard = _ChunkCompressor   # the recorder is CPU-bound on a small machine


def _ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


class McapLog:
    """Writes payloads to ``path``; schemas come from the topics module."""

    def __init__(self, path: str | Path, prefix: str = DEFAULT_PREFIX,
                 chunk_size: int = 512 * 1024, config: dict | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.prefix = prefix
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="flatnav")
        if config is not None:
            self._writer.add_metadata(CONFIG_METADATA, {"json": json.dumps(config),
                                                        "prefix": prefix})
        # what could have been recorded: a topic missing from the file was never published
        self._writer.add_metadata(TOPICS_METADATA, {"keys": json.dumps(list(BY_KEY))})
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._sequence = 0
        self.messages = 0
        self.unrecorded = 0
        self.closed = False
        self.failed: str | None = None   # why writing stopped (a full disk): the rest is counted

    def _channel(self, key: str) -> int:
        if key not in self._channels:
            topic = topic_for_key(key, self.prefix)
            schema_id = 0
            if topic is not None:
                if topic.schema_name not in self._schemas:
                    self._schemas[topic.schema_name] = self._writer.register_schema(
                        topic.schema_name, "jsonschema", json.dumps(topic.schema).encode())
                schema_id = self._schemas[topic.schema_name]
            self._channels[key] = self._writer.register_channel(key, "json", schema_id)
        return self._channels[key]

    def write(self, key: str, payload: bytes, t: float) -> None:
        """OSError once, when the file cannot take more (then every later message is only
        counted in ``unrecorded``: what is on disk stays readable up to its last chunk)."""
        if self.closed or self.failed:
            self.unrecorded += 1
            return
        self._sequence += 1
        self._guarded(self._writer.add_message, self._channel(key), _ns(t), payload, _ns(t),
                      self._sequence)
        self.messages += 1

    def _guarded(self, op, *args) -> None:
        try:
            op(*args)
        except OSError as exc:
            self.failed = f"{type(exc).__name__}: {exc}"
            self.unrecorded += 1
            raise

    def flush(self) -> None:
        """End the chunk in progress and hand it to the OS: it survives a SIGKILL."""
        if not (self.closed or self.failed):
            self._guarded(self._writer.flush)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            if not self.failed:
                self._guarded(self._writer.finish)
        finally:
            try:
                self._file.close()   # flushes Python's buffer: fails again on a full disk
            except OSError as exc:
                if not self.failed:
                    self.failed = f"{type(exc).__name__}: {exc}"
                    raise


@dataclass
class LogContents:
    """What a sequential read found."""
    records: list[tuple[str, bytes, float, str | None]] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    truncated: str | None = None    # why reading stopped early (a file never finished)


def read_log(path: str | Path) -> LogContents:
    """Every message as (topic, payload, log time in s, schema name), in file order."""
    out = LogContents()
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = (record.topic, record.schema_id)
                elif isinstance(record, Message):
                    topic, schema_id = channels[record.channel_id]
                    out.records.append((topic, record.data, record.log_time * 1e-9,
                                        schemas.get(schema_id)))
                elif isinstance(record, Metadata):
                    out.metadata[record.name] = dict(record.metadata)
        except (McapError, EOFError, ValueError, KeyError) as exc:
            out.truncated = f"{type(exc).__name__}: {exc}"[:200]
    return out


def iter_payloads(path: str | Path) -> Iterator[tuple[str, bytes, float, str | None]]:
    """(topic, payload, log time in s, schema name) of every message, in file order."""
    yield from read_log(path).records


def known_topics(log: LogContents) -> set[str] | None:
    """The topic keys (after the prefix) flatnav had when it made the recording; None for a
    recording older than that metadata."""
    meta = log.metadata.get(TOPICS_METADATA)
    return set(json.loads(meta["keys"])) if meta else None


def recorded_config(log: LogContents) -> tuple[dict, str] | None:
    """(config dict, key prefix) a recording was made with, if it says."""
    meta = log.metadata.get(CONFIG_METADATA)
    return (json.loads(meta["json"]), meta.get("prefix", DEFAULT_PREFIX)) if meta else None


def filter_log(src: str | Path, dst: str | Path, keys: set[str], until_s: float | None = None
               ) -> int:
    """Copy the messages of ``keys`` (full keys) with log time <= ``until_s`` to ``dst``,
    byte for byte, metadata included; returns how many."""
    log = read_log(src)
    meta = recorded_config(log)
    out = McapLog(dst, meta[1] if meta else DEFAULT_PREFIX, config=meta[0] if meta else None)
    try:
        for key, payload, t, _ in log.records:
            if key in keys and (until_s is None or t <= until_s):
                out.write(key, payload, t)
    finally:
        out.close()
    return out.messages


def load_messages(path: str | Path, prefix: str = DEFAULT_PREFIX) -> dict[str, list]:
    """Decoded messages per topic key (after the prefix), in order; invalid payloads skipped."""
    out: dict[str, list[dict]] = defaultdict(list)
    for key, payload, _, _ in iter_payloads(path):
        topic = topic_for_key(key, prefix)
        if topic is not None:
            try:
                out[topic.key].append(decode(topic, payload))
            except DecodeError:
                continue
    return out
