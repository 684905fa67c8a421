"""MCAP recording and reading: one channel per topic, ``json`` + ``jsonschema``.

Payloads are written byte for byte as they crossed the bus; log and publish
times are the message's sim time (ns), so a recording is deterministic.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Iterator

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from flatnav.messages import DEFAULT_PREFIX, decode, topic_for_key


def _ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


class McapLog:
    """Writes payloads to ``path``; schemas come from the topics module."""

    def __init__(self, path: str | Path, prefix: str = DEFAULT_PREFIX,
                 chunk_size: int = 512 * 1024):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.prefix = prefix
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="flatnav")
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._sequence = 0
        self.messages = 0
        self.unrecorded = 0
        self.closed = False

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
        if self.closed:
            self.unrecorded += 1
            return
        self._sequence += 1
        self._writer.add_message(self._channel(key), _ns(t), payload, _ns(t), self._sequence)
        self.messages += 1

    def close(self) -> None:
        if not self.closed:
            self._writer.finish()
            self._file.close()
            self.closed = True


def iter_payloads(path: str | Path) -> Iterator[tuple[str, bytes, float, str | None]]:
    """(topic, payload, log time in s, schema name) of every message, in log-time order."""
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            yield channel.topic, message.data, message.log_time * 1e-9, schema.name if schema else None


def load_messages(path: str | Path, prefix: str = DEFAULT_PREFIX) -> dict[str, list[dict]]:
    """Decoded messages per topic key (after the prefix), in order."""
    out: dict[str, list[dict]] = defaultdict(list)
    for key, payload, _, _ in iter_payloads(path):
        topic = topic_for_key(key, prefix)
        if topic is not None:
            out[topic.key].append(decode(topic, payload))
    return out
