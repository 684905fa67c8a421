"""The recorder: every payload under ``<prefix>/**`` to one MCAP file.

Payloads are written byte for byte, in arrival order, with the schema of their
topic from flatnav.messages (unknown keys get a channel without a schema). The
log time of a message is its sim time, read without validating the rest
(the recorder keeps what was sent; the services validate what they use). A
payload without a readable, finite time is still recorded (the log shows what
was on the bus), at the latest sim time seen, and counted as invalid. Chunks
are closed and handed to the OS at least every ``FLUSH_EVERY_S``, so after a
SIGKILL the file reads back up to its last chunk. On SIGTERM/SIGINT the
recorder drains what has arrived until the bus has been quiet for
``DRAIN_QUIET_S``, then finishes the file.
"""

from __future__ import annotations

import logging
import time

from flatnav.config import config_to_dict
from flatnav.messages import payload_time, topic_for_key
from services.mcap_log import McapLog

log = logging.getLogger("flatnav.recorder")

FLUSH_EVERY_S = 0.5     # wall seconds between chunk flushes (SIGKILL loses at most this)
DRAIN_QUIET_S = 0.3     # on stop, keep recording until nothing arrived for this long
DRAIN_MAX_S = 5.0       # but never longer than this


class RecorderDriver:
    def __init__(self, ctx, bus, node=None):
        self.bus = bus
        self.log = McapLog(ctx.args["out"], bus.prefix, config=config_to_dict(ctx.cfg))
        self.invalid = 0
        self.unknown = 0
        self.t = 0.0
        self._last_flush = time.monotonic()
        bus.subscribe_raw(self.on_payload)

    def on_payload(self, key: str, payload: bytes) -> None:
        topic = topic_for_key(key, self.bus.prefix)
        if topic is None:
            self.unknown += 1
        else:
            t = payload_time(topic, payload)
            if t is None:
                self.invalid += 1
            else:
                self.t = max(self.t, t)
        try:
            self.log.write(key, payload, self.t)
        except Exception as exc:   # a full disk must not stop the bus: count and go on
            self.log.unrecorded += 1
            log.error("could not record a message on %s: %s", key, exc)

    def poll(self, now: float) -> float:
        if now - self._last_flush >= FLUSH_EVERY_S:
            self.log.flush()
            self._last_flush = now
        return self._last_flush + FLUSH_EVERY_S - now

    def finish(self) -> None:
        start = quiet_since = time.monotonic()
        while (time.monotonic() - quiet_since < DRAIN_QUIET_S
               and time.monotonic() - start < DRAIN_MAX_S):
            if self.bus.spin(timeout=DRAIN_QUIET_S / 3):
                quiet_since = time.monotonic()
        self.log.close()
        log.info("%s: %d messages (%d invalid, %d on unknown keys), %d not recorded",
                 self.log.path, self.log.messages, self.invalid, self.unknown, self.log.unrecorded)
