"""A second try at the samples zenoh.ext's advanced subscriber reported missed.

zenoh.ext recovers a gap in a publisher's sample numbers with one query to that publisher's
cache, and reports as missed whatever that query did not bring. Around a router restart
that query can come back short while the cache still holds the samples: the new router
does not yet route to every cache (measured: a query at once brought 0-1 of 10 samples
that one 0.2 s later brought all 10), or a query asked before the gap answers and its end
is taken as the gap's. zenoh.ext never asks again.

:class:`Gaps` (pure bookkeeping) keeps each reported gap and when to ask again
(:data:`RETRY_DELAYS_S` after the report, doubling); :class:`SecondTry` (the thread that
asks) queries the publisher's cache for the gap's numbers on that schedule, hands each
sample it gets to the subscriber's callback once, and reports as missed only what the last
try did not bring, or what is still wanted when the subscriber settles
(:meth:`SecondTry.settle`: the recorder, before it writes its counts). A sample recovered
this way arrives after later ones of its publisher.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Callable

import zenoh

RETRY_DELAYS_S = (0.05, 0.1, 0.2, 0.4, 0.8, 1.6)   # after the report, between tries: 3.15 s
QUERY_TIMEOUT_S = 0.5     # one try's wait for the cache's replies


@dataclass
class Gap:
    source: object            # the publisher (zenoh's EntityGlobalId)
    key: str                  # the key it puts on
    wanted: set[int]          # its sample numbers still missing
    due: float                # when to ask next (the caller's clock)
    tries: int = 0

    @property
    def first(self) -> int:
        """The first number still wanted (a try asks the cache from there on)."""
        return min(self.wanted)


class Gaps:
    """Each publisher's last delivered number and its key, and the gaps still wanted."""

    def __init__(self, delays: tuple[float, ...] = RETRY_DELAYS_S):
        self.delays = delays
        # publisher (str of its id) -> (last number delivered, the key it puts on)
        self._last: dict[str, tuple[int, str]] = {}
        self.open: list[Gap] = []

    def delivered(self, source_id: object, sn: int, key: str) -> None:
        """A sample zenoh.ext delivered, in its publisher's order."""
        self._last[str(source_id)] = (sn, key)

    def key_of(self, source_id: object) -> str:
        """The key a publisher puts on ("?": none of its samples delivered yet)."""
        return self._last.get(str(source_id), (0, "?"))[1]

    def missed(self, source_id: object, n: int, now: float) -> Gap | None:
        """zenoh.ext reports ``n`` missed after the last delivered of ``source_id``: the
        numbers just after it (it reports before it delivers the sample past the gap)."""
        last = self._last.get(str(source_id))
        if last is None or n <= 0:
            return None
        sn, key = last
        gap = Gap(source_id, key, set(range(sn + 1, sn + 1 + n)), now + self.delays[0])
        self.open.append(gap)
        return gap

    def take(self, gap: Gap, sn: int) -> bool:
        """True once for a wanted number (then it is no longer wanted)."""
        if sn in gap.wanted:
            gap.wanted.discard(sn)
            return True
        return False

    def due(self, now: float) -> list[Gap]:
        return [g for g in self.open if g.wanted and g.due <= now]

    def asked(self, gap: Gap, now: float) -> bool:
        """After a try: schedule the next one; False when that was the last (given up)."""
        gap.tries += 1
        if not gap.wanted:
            self.open.remove(gap)
            return True
        if gap.tries >= len(self.delays):
            self.open.remove(gap)
            return False
        gap.due = now + self.delays[gap.tries]
        return True

    def next_due(self) -> float | None:
        return min((g.due for g in self.open if g.wanted), default=None)

    def close_all(self) -> list[Gap]:
        """Every gap still open, with what it still wants; none is open after."""
        left, self.open = [g for g in self.open if g.wanted], []
        return left


class SecondTry:
    """Asks the publishers' caches again for what zenoh.ext reported missed, on its thread.

    ``deliver(sample)`` gets each recovered sample once, under :attr:`lock` (the
    subscriber's own deliveries take it too: a recovered one never interleaves with
    them); ``report(key, n)`` gets what could not be recovered."""

    def __init__(self, session: zenoh.Session, subscribed: str,
                 deliver: Callable[[zenoh.Sample], None], report: Callable[[str, int], None],
                 clock: Callable[[], float], delays: tuple[float, ...] = RETRY_DELAYS_S):
        self._session, self._subscribed = session, subscribed
        self._deliver, self._report, self._clock = deliver, report, clock
        self.gaps = Gaps(delays)
        self.lock = threading.RLock()
        self._wake = threading.Condition(self.lock)
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="second-try", daemon=True)
        self._thread.start()

    def delivered(self, sample: zenoh.Sample) -> None:
        info = sample.source_info
        if info is not None and info.source_id is not None:
            self.gaps.delivered(info.source_id, info.source_sn, str(sample.key_expr))

    def missed(self, source_id, n: int) -> None:
        """zenoh.ext's report of ``n`` samples of ``source_id`` missed (on its thread)."""
        with self.lock:
            if self.gaps.missed(source_id, n, self._clock()) is None:
                # nothing delivered from it before: nothing to ask
                self._report(self.gaps.key_of(source_id), n)
            self._wake.notify_all()

    def _run(self) -> None:
        with self.lock:
            while not self._closed:
                due = self.gaps.next_due()
                now = self._clock()
                if due is None or due > now:
                    self._wake.wait(None if due is None else due - now)
                    continue
                for gap in self.gaps.due(now):
                    replies = self._ask(gap)
                    if gap not in self.gaps.open:   # settled meanwhile: its counts are final
                        continue
                    for sample in replies:
                        if self.gaps.take(gap, sample.source_info.source_sn):
                            self._deliver(sample)
                    if not self.gaps.asked(gap, self._clock()):
                        self._report(gap.key, len(gap.wanted))
                self._wake.notify_all()   # a settle() waiting for the gaps to close

    def _ask(self, gap: Gap) -> list[zenoh.Sample]:
        """One query to the gap's publisher's cache, from its first missing number on; the
        numbered samples it brings (the lock is let go while waiting, so zenoh.ext's
        deliveries go on)."""
        zid, eid = gap.source.zid, gap.source.eid
        selector = zenoh.Selector(f"{self._subscribed}/@adv/*/{zid}/{eid}/**",
                                  f"_sn={gap.first}..")
        self.lock.release()
        try:
            replies = list(self._session.get(selector, timeout=QUERY_TIMEOUT_S,
                                             consolidation=zenoh.ConsolidationMode.NONE,
                                             accept_replies=zenoh.ReplyKeyExpr.ANY))
        except Exception:   # the session is closing
            replies = []
        finally:
            self.lock.acquire()
        return [r.ok for r in replies if r.ok is not None and r.ok.source_info is not None]

    def pending(self) -> bool:
        with self.lock:
            return self._pending()

    def _pending(self) -> bool:
        return any(g.wanted for g in self.gaps.open)

    def settle(self, timeout_s: float = 0.0) -> None:
        """Wait up to ``timeout_s`` for the tries still to come, then report what is still
        wanted as missed (the subscriber's counts are then final)."""
        with self.lock:
            self._wake.wait_for(lambda: not self._pending() or self._closed, timeout_s)
            for gap in self.gaps.close_all():
                self._report(gap.key, len(gap.wanted))

    def close(self) -> None:
        with self.lock:
            self._closed = True
            self._wake.notify_all()
        self._thread.join(QUERY_TIMEOUT_S + 1.0)
