"""The recorder: every payload under ``<prefix>/**`` to one MCAP file.

Payloads are written byte for byte, in arrival order, with the schema of their
topic from flatnav.messages (unknown keys get a channel without a schema). The
log time of a message is its sim time, read without validating the rest
(the recorder keeps what was sent; the services validate what they use). A
payload without a readable, finite time is still recorded (the log shows what
was on the bus), at the latest sim time seen, and counted as invalid. Chunks
are closed and handed to the OS every ``FLUSH_EVERY_MESSAGES`` messages and at least every
``FLUSH_EVERY_S``, so after a SIGKILL the file reads back up to its last chunk: what
the recorder had written and lost is bounded by messages, whatever the flight's speed
(lockstep at 8x made 0.5 s of wall time 4 s of flight). On SIGTERM/SIGINT the
recorder drains what has arrived until the bus has been quiet for
``DRAIN_QUIET_S``, then finishes the file.

A message sent again is recorded once: a payload equal, byte for byte (by digest), to one of
its key with the same time in the last ``RESEND_WINDOW_S`` of sim time (the state, frames and
acks a lockstep sim or planner sends again after a restart of a node or of the router; or a
lost sample that a second try recovered after its resend had come) is counted in ``resent``,
not written. The replay then feeds it once, as the service handled it once.

Every payload goes to the part's journal as it arrives, on zenoh's thread
(services/recorder/journal.py: one write(2) each, the kernel's once it returns), before
anything else is done with it. In lockstep the recorder is a member of the sim's barrier
(services/dataflow.yml): it acknowledges each ``sim/state`` and ``vision/target`` right
after journaling it, so the sim never steps past a state the recorder does not hold. A
state lost on its way (the router killed with it in its queue, or sent before the
recorder's subscription reached a restarted router) is sent again by the sim until the
recorder has it, as for any member.

A restarted recorder writes the next part. It starts with what the dead recorders'
journals hold and their parts do not (by MCAP sequence, oldest part first; those journals
are then removed; what arrives meanwhile waits, so that a state the sim sends again, already
in a dead one's part, is known as such), then the latest message the bus's memory holds on
every key (the plan, the mission status, and what went out while no recorder was alive: a
target published as the recorder died with its node), each taken as if it had just arrived
(acknowledged in lockstep; one it already holds is recorded once). A recorder that finishes
its part removes its journal. So a killed recorder loses nothing it had received.

It counts, per topic, the samples it detected as missed: its subscriber is a zenoh.ext
advanced subscriber (services/zenoh_bus.py), which sees a gap in a publisher's sample numbers,
recovers what it can from that publisher's cache, asks again for the rest
(services/second_try.py) and reports what it still lacks. A sample recovered late is recorded
where it arrived, and does not replace a newer one in the bus's memory. On stop the recorder
waits for those second tries (``SETTLE_MAX_S``); the counts then go into the part's metadata
(``flatnav.missed``, at its end) and the log; ``flatnav run`` sums the parts' into
``metrics.json`` (``missed_samples``).

The recorder is also the flight's memory: it answers a query on any key with the last
payload it recorded there, so a restarted node (the sim, the planner) catches up from the
bus even when the one that published it is the one that died.

A file that cannot grow (a full disk, a file-size limit: CPython ignores SIGXFSZ, so
the write fails with EFBIG instead of killing the process) is reported once in the log; every
later message is counted as not recorded, the file stays readable up to its last
chunk, and the flight goes on.
"""

from __future__ import annotations

import hashlib
import json
import logging
import threading
import time
from pathlib import Path

from flatnav.config import config_to_dict
from flatnav.lockstep import Member
from flatnav.messages import (BY_KEY, LOCKSTEP_ACK, SIM_STATE, VISION_TARGET, Topic,
                              payload_time, topic_for_key)
from services.foxglove.convert import FoxgloveView
from services.mcap_log import MISSED_METADATA, McapLog, sequences
from services.recorder.journal import Journal, earlier_journals, read_journal
from services.runtime import latest_payloads

log = logging.getLogger("flatnav.recorder")

FLUSH_EVERY_S = 0.5     # wall seconds between chunk flushes, for slow traffic
FLUSH_EVERY_MESSAGES = 50   # messages per chunk at most (a SIGKILL loses at most these from
                            # the file): 0.18 s of the paper flight (6736 messages in 23.8 s),
                            # whose recording is then 4 % larger than in 512 kB chunks
DRAIN_QUIET_S = 0.3     # on stop, keep recording until nothing arrived for this long
DRAIN_MAX_S = 5.0       # but never longer than this
SETTLE_MAX_S = 4.0      # on stop, wait this long at most for second tries at missed samples
SENT_AGAIN = -1         # on_arrival's record for a payload it holds already (not journaled)
RESEND_WINDOW_S = 60.0  # sim seconds of each key's payload digests kept, to recognise one sent
                        # again or recovered late (a second try, 3 s on, at 13x real time)


class RecorderDriver:
    def __init__(self, ctx, bus, node=None):
        self.bus = bus
        self.log = McapLog(ctx.args["out"], bus.prefix, config=config_to_dict(ctx.cfg),
                           view=FoxgloveView(ctx.cfg))
        self.invalid = 0
        self.unknown = 0
        self.resent = 0
        self.recovered = 0   # messages taken from the dead recorders' journals
        self.missed: dict[str, int] = {}   # topic key (after the prefix) -> samples missed
        self._recent: dict[str, dict[float, bytes]] = {}   # key -> {time: digest}, arrival order
        self._recent_lock = threading.Lock()
        # set once it knows what the dead recorders' parts hold: until then what arrives
        # cannot be told from a resend of it (a state already in the last part)
        self._taken_over = threading.Event()
        self.t = 0.0
        self._last_flush = time.monotonic()
        self._unflushed = 0
        self.latest: dict[str, bytes] = {}   # the newest payload of every key, for catching up
        self._latest_t: dict[str, float] = {}   # its time
        bus.serve_store(self.latest)
        self.journal = Journal(ctx.args["out"])
        self.member: Member | None = None
        self._acked: dict[str, Topic] = {}   # key -> the topic of what it acknowledges
        if ctx.entry.lockstep == "member" and ctx.args.get("mode") == "lockstep":
            self.member = Member(ctx.name)
            self._state_t = 0.0   # the latest state it has
            self._acked = {SIM_STATE.full_key(bus.prefix): SIM_STATE,
                           VISION_TARGET.full_key(bus.prefix): VISION_TARGET}
        bus.subscribe_raw(self.on_payload, on_arrival=self.on_arrival, on_miss=self.on_miss)
        # a restarted recorder (a new part) starts with what the dead ones had received
        # and not written, then with what the nodes latch: the plan
        try:
            for old in earlier_journals(ctx.args["out"]):
                self._recover(old)
            self._flush(time.monotonic())
            for old in earlier_journals(ctx.args["out"]):
                old.unlink()
        finally:
            self._taken_over.set()
        for key, payload in latest_payloads(bus, (BY_KEY[k] for k in sorted(BY_KEY))).items():
            self.on_payload(key, payload, self.on_arrival(key, payload))

    def _recover(self, journal: Path) -> None:
        """Write what a dead recorder journaled and its part does not hold (by sequence: the
        part's order is not the journal's, as the recorder's own acks come back to it from
        inside the callback of the state they acknowledge); what its part holds is only
        remembered, so that a resend of it is recorded once."""
        part = journal.with_suffix("")
        held, before = sequences(part), self.log.messages
        for seq, key, payload in read_journal(journal):
            if seq not in held:
                self.on_payload(key, payload)
            elif (topic := topic_for_key(key, self.bus.prefix)) is not None \
                    and (t := payload_time(topic, payload)) is not None:
                self._sent_again(key, t, payload)
        self.recovered += self.log.messages - before
        log.info("%s: %d messages its recorder had received and not written into %s",
                 journal.name, self.log.messages - before, part.name)

    def on_arrival(self, key: str, payload: bytes) -> int:
        """On zenoh's thread, in arrival order: journal it unless it was sent again (so the
        next recorder never writes a second copy from the journal), then acknowledge a state
        or a target, resent ones too (the sim does not wait for the part's writes); its
        journal record, or SENT_AGAIN. Waits until the dead recorders' parts are known: a
        state the sim sends again as this one starts is in one of them."""
        self._taken_over.wait()
        topic = topic_for_key(key, self.bus.prefix)
        t = None if topic is None else payload_time(topic, payload)
        seq = (SENT_AGAIN if t is not None and self._sent_again(key, t, payload)
               else self.journal.append(key, payload))
        if key in self._acked and t is not None:
            self._ack(topic.key, t)
        return seq

    def on_miss(self, key: str, n: int) -> None:
        """``n`` samples of ``key`` (full key) the subscriber saw were sent and could not get."""
        short = key.removeprefix(self.bus.prefix + "/")
        self.missed[short] = self.missed.get(short, 0) + n
        log.warning("missed %d samples on %s (%d so far)", n, short, self.missed[short])

    def on_payload(self, key: str, payload: bytes, sequence: int | None = None) -> None:
        """``sequence``: what :meth:`on_arrival` returned (its journal record, 0 when the
        journal cannot grow, SENT_AGAIN); None: taken over from a dead recorder's journal,
        not journaled by this one, recorded with sequence 0."""
        topic = topic_for_key(key, self.bus.prefix)
        t = None if topic is None else payload_time(topic, payload)
        if t is None or t >= self._latest_t.get(key, t):   # not one recovered late
            self.latest[key] = payload
            if t is not None:
                self._latest_t[key] = t
        if sequence == SENT_AGAIN:
            return
        if topic is None:
            self.unknown += 1
        else:
            if t is None:
                self.invalid += 1
            else:
                if sequence is None and self._sent_again(key, t, payload):
                    return
                self.t = max(self.t, t)
        try:
            self.log.write(key, payload, self.t, sequence or 0)
        except OSError:   # a full disk must not stop the bus: report once, count the rest
            self._report_failure()
        self._unflushed += 1
        if self._unflushed >= FLUSH_EVERY_MESSAGES:
            self._flush(time.monotonic())

    def _ack(self, key: str, t: float) -> None:
        """Every state (and target) it has, resent ones too; awaited for every later state."""
        if key == SIM_STATE.key:
            self._state_t = max(self._state_t, t)
        self.bus.publish(LOCKSTEP_ACK, self.member.ack(key, t, t, self._state_t))

    def _sent_again(self, key: str, t: float, payload: bytes) -> bool:
        """On zenoh's thread for what arrives, on the service's for what a restarted recorder
        takes over: under a lock, so that either order records a message once."""
        digest = hashlib.blake2b(payload, digest_size=16).digest()
        with self._recent_lock:
            recent = self._recent.setdefault(key, {})
            if recent.get(t) == digest:
                self.resent += 1
                return True
            recent[t] = digest
            while (oldest := next(iter(recent))) < t - RESEND_WINDOW_S:
                del recent[oldest]
            return False

    def _report_failure(self) -> None:
        log.error("%s cannot grow (%s): recording stopped at t = %.3f s, the file reads back "
                  "up to its last chunk; the flight goes on", self.log.path, self.log.failed,
                  self.t)

    def _flush(self, now: float) -> None:
        try:
            self.log.flush()
        except OSError:
            self._report_failure()
        self._last_flush, self._unflushed = now, 0

    def poll(self, now: float) -> float:
        if now - self._last_flush >= FLUSH_EVERY_S:
            self._flush(now)
        return self._last_flush + FLUSH_EVERY_S - now

    def finish(self) -> None:
        start = quiet_since = time.monotonic()
        while (time.monotonic() - quiet_since < DRAIN_QUIET_S
               and time.monotonic() - start < DRAIN_MAX_S):
            if self.bus.spin(timeout=DRAIN_QUIET_S / 3):
                quiet_since = time.monotonic()
        self.bus.settle_misses(SETTLE_MAX_S)
        self.bus.spin()   # what the second tries brought
        try:
            self.log.add_metadata(MISSED_METADATA, {"counts": json.dumps(dict(sorted(
                self.missed.items())))})
            self.log.close()
        except OSError:
            self._report_failure()
        if not self.log.failed:
            self.journal.remove()   # the part is whole
        log.info("%s: %d messages (%d invalid, %d on unknown keys, %d from the journals of "
                 "killed recorders), %d not recorded, %d sent again (recorded once), missed %s",
                 self.log.path, self.log.messages, self.invalid, self.unknown, self.recovered,
                 self.log.unrecorded, self.resent, sum(self.missed.values()))
