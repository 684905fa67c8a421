"""The Bus: one interface, two transports (in-process here, Zenoh in services/zenoh_bus.py).

Nodes publish message structs and receive them; the bus encodes and decodes them
with :mod:`flatnav.messages` exactly as on the wire, so a node cannot tell the
transports apart. A payload that does not decode (malformed JSON, wrong schema,
NaN, oversized) or whose time goes backwards on its topic is dropped and
counted, and logged at most once a second per topic; the node never sees it.
Each payload is decoded once and handed to every handler of its key, in
subscription order.
"""

from __future__ import annotations

import logging
import time
from collections import defaultdict, deque
from typing import Callable

from flatnav.messages import DEFAULT_PREFIX, DecodeError, Message, Topic, decode, encode

log = logging.getLogger("flatnav.bus")

Handler = Callable[[Message], None]
Subscription = tuple[Topic, Handler, "InvalidHandler | None"]
InvalidHandler = Callable[[str], None]   # called with the reason a payload was dropped
Tap = Callable[[str, bytes, float], None]   # full key, payload, publish (sim) time


class DropCounter:
    """Counts dropped payloads per topic; logs at most once a second per topic."""

    def __init__(self, name: str, clock=time.monotonic):
        self.name = name
        self.counts: dict[str, int] = defaultdict(int)
        self._last_log: dict[str, float] = {}
        self._clock = clock

    def drop(self, key: str, reason: str) -> None:
        self.counts[key] += 1
        now = self._clock()
        if now - self._last_log.get(key, -1e9) >= 1.0:
            self._last_log[key] = now
            log.warning("%s: dropped a message on %s (%d so far): %s", self.name, key,
                        self.counts[key], reason)

    @property
    def total(self) -> int:
        return sum(self.counts.values())


class Bus:
    """Interface shared by the transports."""
    prefix: str = DEFAULT_PREFIX
    drops: DropCounter
    _last_t: dict[str, float]   # last accepted message time per key
    _subs: dict[str, list[Subscription]]

    def publish(self, topic: Topic, msg: Message) -> None:
        self.publish_raw(topic.full_key(self.prefix), encode(msg), msg.time_s())

    def publish_raw(self, key: str, payload: bytes, t: float = 0.0) -> None:
        raise NotImplementedError

    def subscribe(self, topic: Topic, handler: Handler,
                  on_invalid: InvalidHandler | None = None) -> None:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def deliver(self, topic: Topic, msg: Message) -> None:
        """Hand a message to the handlers of ``topic`` as if it had arrived (a latched
        message fetched on start)."""
        for _, handler, _ in self._subs.get(topic.full_key(self.prefix), []):
            handler(msg)

    def _dispatch(self, key: str, payload: bytes, subs: list[Subscription]) -> None:
        """Decode once, check time order, call every handler of ``key``."""
        if not subs:
            return
        topic = subs[0][0]
        try:
            msg = decode(topic, payload)
            t = msg.time_s()
            last = self._last_t.get(key)
            if topic.ordered and last is not None and t < last:
                raise DecodeError(f"time went backwards: {t!r} after {last!r}")
        except DecodeError as exc:
            self.drops.drop(topic.key, str(exc))
            for _, _, on_invalid in subs:
                if on_invalid is not None:
                    on_invalid(str(exc))
            return
        self._last_t[key] = t
        for _, handler, _ in subs:
            handler(msg)


class InprocBus(Bus):
    """Deterministic in-process transport: publish queues, :meth:`spin` delivers in order."""

    def __init__(self, prefix: str = DEFAULT_PREFIX):
        self.prefix = prefix
        self.drops = DropCounter("inproc")
        self._last_t: dict[str, float] = {}
        self._subs: dict[str, list[Subscription]] = defaultdict(list)
        self._queue: deque[tuple[str, bytes]] = deque()
        self._taps: list[Tap] = []

    def publish_raw(self, key: str, payload: bytes, t: float = 0.0) -> None:
        """Put bytes on the bus as they are (tests inject malformed payloads this way)."""
        for tap in self._taps:
            tap(key, payload, t)
        self._queue.append((key, payload))

    def subscribe(self, topic: Topic, handler: Handler,
                  on_invalid: InvalidHandler | None = None) -> None:
        self._subs[topic.full_key(self.prefix)].append((topic, handler, on_invalid))

    def tap(self, tap: Tap) -> None:
        """Receive every payload published on the bus (the recorder)."""
        self._taps.append(tap)

    def spin(self, max_messages: int | None = None) -> int:
        """Deliver queued messages (including ones published meanwhile); returns how many."""
        n = 0
        while self._queue and (max_messages is None or n < max_messages):
            key, payload = self._queue.popleft()
            self._dispatch(key, payload, self._subs.get(key, []))
            n += 1
        return n
