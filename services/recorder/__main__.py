"""``python -m services.recorder``: every payload under ``<prefix>/**`` to one MCAP file.

Payloads are written byte for byte, in arrival order, with the schema of their
topic from flatnav.messages (unknown keys get a channel without a schema). The
log time of a message is its sim time, read without validating the schema
(the recorder keeps what was sent; the services validate what they use). A
payload without a readable, finite time is still recorded (the log shows what
was on the bus), at the latest sim time seen, and counted as invalid. Chunks
are closed and handed to the OS at least every ``FLUSH_EVERY_S``, so after a
SIGKILL the file reads back up to its last chunk. On SIGTERM/SIGINT the
recorder drains what has arrived until the bus has been quiet for
``DRAIN_QUIET_S``, then finishes the file.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time

from flatnav.config import config_to_dict
from flatnav.messages import message_time, topic_for_key
from services.mcap_log import McapLog
from services.runtime import base_parser, run_service

log = logging.getLogger("flatnav.recorder")

FLUSH_EVERY_S = 0.5     # wall seconds between chunk flushes (SIGKILL loses at most this)
DRAIN_QUIET_S = 0.3     # on stop, keep recording until nothing arrived for this long
DRAIN_MAX_S = 5.0       # but never longer than this
BATCH_S = 0.02          # record in batches: one wake-up per batch, not one per message


class RecorderDriver:
    batch_s = BATCH_S

    def __init__(self, cfg, bus, path: str):
        self.bus = bus
        self.log = McapLog(path, bus.prefix, config=config_to_dict(cfg))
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
            try:
                t = float(message_time(topic, json.loads(payload)))
            except (ValueError, KeyError, TypeError, AttributeError, OverflowError):
                t = math.nan
            if math.isfinite(t):
                self.t = max(self.t, t)
            else:
                self.invalid += 1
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


def main(argv: list[str] | None = None) -> int:
    parser: argparse.ArgumentParser = base_parser("recorder")
    parser.add_argument("--out", default="flight.mcap", help="MCAP file (default: flight.mcap)")
    return run_service("recorder", lambda cfg, bus, args: RecorderDriver(cfg, bus, args.out),
                       argv, parser)


if __name__ == "__main__":
    sys.exit(main())
