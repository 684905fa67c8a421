"""MCAP recording and reading: one channel per topic, ``json`` + ``jsonschema``.

Payloads are written byte for byte as they crossed the bus, in arrival order;
log and publish times are the message's sim time (ns). The config the flight
ran with is stored as metadata ``flatnav.config`` (replay uses it). Two additions,
both in the official foxglove-sdk schemas (``protobuf`` channels):

- camera frames (``foxglove.RawImage`` topics) are stored as ``foxglove.CompressedImage``
  PNGs, lossless: reading gives back the RawImage payload, byte for byte, at half the
  size on disk (a frame PNG cannot hold, such as an empty one, is kept as sent);
- with a :class:`~services.foxglove.convert.FoxgloveView`, the Foxglove views of the
  flight (``view/*``: pose, scene, camera annotations and calibration) beside it.

Reading is sequential (file order = arrival order) and tolerates a file that
was never finished (a recorder killed with SIGKILL): every complete chunk is
read, the torn tail is reported, not raised.
"""

from __future__ import annotations

import json
import struct
import threading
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

from flatnav.messages import (BY_KEY, COMPRESSED_IMAGE, DEFAULT_PREFIX, DecodeError, RawImage,
                              decode, encode, topic_for_key)
from services.foxglove.convert import FoxgloveView, compress_image, restore_raw_image
from services.foxglove.protobuf import message_class

ZSTD_LEVEL = 1   # mcap compresses chunks at zstd's default level 3; 1 is 4x faster, 15 % larger
CONFIG_METADATA = "flatnav.config"   # {"json": the config as JSON, "prefix": the key prefix}
TOPICS_METADATA = "flatnav.topics"   # {"keys": JSON list of the topic keys flatnav had}
MISSED_METADATA = "flatnav.missed"   # {"counts": JSON {key after the prefix: samples the
                                     # recorder detected as missed and could not recover}}


class _ChunkCompressor:
    """What mcap's Writer calls as ``zstandard.compress``, at ``ZSTD_LEVEL`` (same format).
    One context per thread: a context compressing two chunks at once corrupts both (two logs
    written on two threads, as services/log_writer.py's beside another)."""
    _local = threading.local()

    @classmethod
    def compress(cls, data: bytes) -> bytes:
        context = getattr(cls._local, "context", None)
        if context is None:
            context = cls._local.context = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
        return context.compress(data)


mcap.writer.zstandard = _ChunkCompressor   # the recorder is CPU-bound on a small machine


def _ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


class McapLog:
    """Writes payloads to ``path``; schemas come from the topics module."""

    def __init__(self, path: str | Path, prefix: str = DEFAULT_PREFIX,
                 chunk_size: int = 512 * 1024, config: dict | None = None,
                 view: FoxgloveView | None = None):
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
        self._channels: dict[tuple[str, str], int] = {}   # (key, message encoding) -> id
        self._schemas: dict[str, int] = {}
        self._sequence = 0
        self._view = view
        self.messages = 0
        self.view_messages = 0
        self.unrecorded = 0
        self.closed = False
        self.failed: str | None = None   # why writing stopped (a full disk): the rest is counted

    def _channel(self, key: str) -> int:
        if (key, "json") not in self._channels:
            topic = topic_for_key(key, self.prefix)
            schema_id = 0
            if topic is not None:
                if topic.schema_name not in self._schemas:
                    self._schemas[topic.schema_name] = self._writer.register_schema(
                        topic.schema_name, "jsonschema", json.dumps(topic.schema).encode())
                schema_id = self._schemas[topic.schema_name]
            self._channels[(key, "json")] = self._writer.register_channel(key, "json", schema_id)
        return self._channels[(key, "json")]

    def _protobuf_channel(self, key: str, msg) -> int:
        if (key, "protobuf") not in self._channels:
            schema = type(msg).get_schema()
            if schema.name not in self._schemas:
                self._schemas[schema.name] = self._writer.register_schema(
                    schema.name, schema.encoding, schema.data)
            self._channels[(key, "protobuf")] = self._writer.register_channel(
                key, "protobuf", self._schemas[schema.name])
        return self._channels[(key, "protobuf")]

    def write(self, key: str, payload: bytes, t: float, sequence: int | None = None) -> None:
        """OSError once, when the file cannot take more (then every later message is only
        counted in ``unrecorded``: what is on disk stays readable up to its last chunk).
        ``sequence``: the message's MCAP sequence (the recorder's journal record; its views
        get 0); None: the next of this file's own count."""
        if self.closed or self.failed:
            self.unrecorded += 1
            return
        topic = topic_for_key(key, self.prefix)
        msg = None
        if topic is not None and (topic.type is RawImage or self._view is not None):
            try:
                msg = decode(topic, payload)
            except DecodeError:
                pass   # recorded as it came
        png = compress_image(msg) if isinstance(msg, RawImage) else None
        if png is not None:
            self._add(self._protobuf_channel(key, png), t, png.encode(), sequence)
        else:
            self._add(self._channel(key), t, payload, sequence)
        self.messages += 1
        if self._view is not None and msg is not None:
            for view_key, view_msg, view_t in self._view.feed(topic.key, msg):
                full = f"{self.prefix}/{view_key}"
                self._add(self._protobuf_channel(full, view_msg), view_t, view_msg.encode(),
                          None if sequence is None else 0)
                self.view_messages += 1

    def _add(self, channel: int, t: float, data: bytes, sequence: int | None) -> None:
        if sequence is None:
            self._sequence += 1
            sequence = self._sequence
        self._guarded(self._writer.add_message, channel, _ns(t), data, _ns(t), sequence)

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

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        """A metadata record (the recorder's missed-sample counts, at the end)."""
        if not (self.closed or self.failed):
            self._guarded(self._writer.add_metadata, name, values)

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
    """Every message as (topic, payload, log time in s, schema name), in file order; a
    camera frame stored as PNG comes back as the RawImage JSON payload it was."""
    out = LogContents()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    channel = channels[record.channel_id]
                    schema = schemas.get(channel.schema_id)
                    name = schema.name if schema is not None else None
                    data = record.data
                    if name == COMPRESSED_IMAGE:   # only camera topics are stored so
                        data, name = _raw_image_payload(schema, data), "foxglove.RawImage"
                    out.records.append((channel.topic, data, record.log_time * 1e-9, name))
                elif isinstance(record, Metadata):
                    out.metadata[record.name] = dict(record.metadata)
        except (McapError, EOFError, ValueError, KeyError, struct.error) as exc:
            # a file cut anywhere (a killed recorder, a full disk): what was whole reads
            # back; struct.error is the reader's cut inside a record's fixed fields
            out.truncated = f"{type(exc).__name__}: {exc}"[:200]
    return out


def sequences(path: str | Path) -> set[int]:
    """The message sequences a file holds in its whole chunks (none: no file)."""
    held: set[int] = set()
    try:
        with open(path, "rb") as f:
            for record in StreamReader(f).records:
                if isinstance(record, Message):
                    held.add(record.sequence)
    except FileNotFoundError:
        pass
    except (McapError, EOFError, ValueError, KeyError, struct.error):
        pass   # cut: what was whole counts
    return held


def _raw_image_payload(schema: Schema, data: bytes) -> bytes:
    png = message_class(schema.name, schema.data).FromString(data)
    return encode(restore_raw_image(png.timestamp.seconds, png.timestamp.nanos, png.frame_id,
                                    png.data))


def iter_payloads(path: str | Path) -> Iterator[tuple[str, bytes, float, str | None]]:
    """(topic, payload, log time in s, schema name) of every message, in file order."""
    yield from read_log(path).records


def known_topics(log: LogContents) -> set[str] | None:
    """The topic keys (after the prefix) flatnav had when it made the recording; None for a
    recording older than that metadata."""
    meta = log.metadata.get(TOPICS_METADATA)
    return set(json.loads(meta["keys"])) if meta else None


def recorded_missed(log: LogContents) -> dict[str, int] | None:
    """Samples the recorder detected as missed, per topic key (after the prefix); None: the
    file does not say (a recorder killed before its end, or an older recording)."""
    meta = log.metadata.get(MISSED_METADATA)
    return json.loads(meta["counts"]) if meta else None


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


def load_messages(source: str | Path | LogContents, prefix: str = DEFAULT_PREFIX
                  ) -> dict[str, list]:
    """Decoded messages per topic key (after the prefix), in order; invalid payloads skipped.
    ``source``: a recording's path, or what :func:`read_log` already read of it (a caller that
    also wants its metadata reads the file, and decodes its frames, once)."""
    records = source.records if isinstance(source, LogContents) else read_log(source).records
    out: dict[str, list[dict]] = defaultdict(list)
    for key, payload, _, _ in records:
        topic = topic_for_key(key, prefix)
        if topic is not None:
            try:
                out[topic.key].append(decode(topic, payload))
            except DecodeError:
                continue
    return out
