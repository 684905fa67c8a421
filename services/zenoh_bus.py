"""The Zenoh transport of the Bus: one session per service, joined through a router.

Where the session connects is a :class:`ZenohSettings`, read once at the entry
point from the environment (deployment overrides):

- ``ZENOH_CONFIG``: a JSON5 zenoh config file, used as it is;
- ``ZENOH_CONNECT``: comma-separated endpoints to connect to (e.g. a ``zenohd``
  on another machine, ``tcp/10.0.0.2:7447``);
- ``ZENOH_LISTEN``: comma-separated endpoints to listen on;
- ``ZENOH_TLS_ROOT_CA``, ``ZENOH_TLS_CERT``, ``ZENOH_TLS_KEY``: PEM files for ``tls/``
  endpoints (docs/deploy.md): the certificate authority both ends trust, and this
  session's certificate and private key. A router listens with its certificate; a client
  checks the router's certificate (its name or IP address) against the authority (zenoh's
  built-in web roots without one). Given both the authority and a certificate, a session
  is mutual TLS: the router asks every client for a certificate the authority signed, and
  the client presents its own.
- ``ZENOH_USER``, ``ZENOH_PASSWORD_FILE``: the service's credentials (zenoh
  ``transport/auth/usrpwd``; the router's access control, services/access.py).

Without them a service is a client of the launcher's embedded router on
loopback. Multicast scouting is always off unless a config file says otherwise, and so is
zenoh's shared memory (:data:`SHARED_MEMORY_OFF`).

Subscriber callbacks run on zenoh's receive thread (``indirect=False``: by
default zenoh-python gives each callback subscriber a thread of its own, and
messages on different keys then overtake each other, which breaks the lockstep
ordering; tests/test_zenoh.py checks the order). Two ways to deliver:

- queued (default): the callback only puts the raw payload in one inbox;
  :meth:`ZenohBus.spin` delivers the inbox on the caller's thread, in arrival
  order. For nodes that work long on a message (vision). The inbox is a ``queue.Queue``,
  not a ``SimpleQueue``: on CPython 3.11 a ``SimpleQueue.get(timeout=...)`` that a signal
  handler interrupts for longer than the timeout waits forever (its remaining timeout
  goes negative, which means no timeout). A card whose SIGTERM came during a 2 ms wait
  thus never saw its stop, once no message came any more (tests/test_zenoh.py).
- ``direct``: the callback delivers at once, under :attr:`ZenohBus.lock`
  (the service loop takes the same lock, so node code stays single-threaded).
  No thread hand-off on the lockstep round trip (sim, control, planner); an
  exception in a handler is raised again by the next :meth:`spin`. Publishers are
reliable and block on congestion: lockstep must not lose a message.

Every publisher is a zenoh.ext advanced publisher: it numbers its samples (the sample's
source info, beside the payload: the payload stays the bytes the node encoded) and keeps
its last samples for recovery (:func:`cache_depth`). The recorder's subscriber
(:meth:`ZenohBus.subscribe_raw` with ``on_miss``) is an advanced subscriber: a gap in a
publisher's numbers is recovered from that publisher's cache (at once, and by a query
every :data:`RECOVERY_PERIOD_S`); what zenoh.ext could not recover is asked for again
(services/second_try.py), and only what that cannot recover either is reported as missed.
The other nodes' subscribers are plain ones: their losses, in lockstep, are covered by the
sim's barrier and resends.
"""

from __future__ import annotations

import json
import os
import queue
import threading
import time
from collections import defaultdict, deque
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path
from typing import Callable, Iterator, Mapping

import zenoh
import zenoh.ext

from flatnav.messages import (DEFAULT_PREFIX, DecodeError, Message, Topic, all_keys, decode,
                              liveliness_key)
from services.bus import Bus, DropCounter, Handler, InvalidHandler, Subscription
from services.second_try import SecondTry

RawHandler = Callable[[str, bytes], None]   # full key, payload
MissHandler = Callable[[str, int], None]    # full key, samples missed there
CACHE_SAMPLES = 16        # samples each publisher keeps for a subscriber that missed them, at
                          # least: a lockstep sim holds at each router restart, so a restart
                          # loses at most a few per key
CACHE_BYTES = 8 << 20     # and as many more as fit in this, by its first payload's size (the
CACHE_MAX_SAMPLES = 1024  # frames: 26 x 300 kB; a state: 1024), so that a second try 3 s on
                          # (services/second_try.py) still finds a lockstep flight's
RECOVERY_PERIOD_S = 1.0   # the recorder asks every publisher's cache for what it may have missed
RECONNECT_MAX_MS = 200        # longest wait between two attempts to reach a lost router
RAW_QUEUE_CAPACITY = 100_000   # raw samples zenoh may hold before it pushes back on the router
# zenoh 1.x copies every payload over 3 KB (each camera frame) into the publisher's shared
# memory pool, and takes a buffer back from a receiver that has not confirmed it in time:
# a receiver starved of CPU (the recorder, at normal priority beside the SCHED_FIFO loop, with
# a backlog) then reads a frame that a later one overwrote (tests/test_zenoh.py). Payloads go
# by the socket instead: one copy more, and what a session holds is its own.
SHARED_MEMORY_OFF = {"enabled": False}


def cache_depth(payload_bytes: int) -> int:
    """Samples an advanced publisher caches, for payloads of about this size."""
    return max(CACHE_SAMPLES, min(CACHE_MAX_SAMPLES, CACHE_BYTES // max(payload_bytes, 1)))


class ZenohConfigError(ValueError):
    """The zenoh settings from the environment are unusable."""


def _endpoints(value: str | None) -> tuple[str, ...]:
    return tuple(e.strip() for e in (value or "").split(",") if e.strip())


@dataclass(frozen=True)
class ZenohSettings:
    mode: str = "client"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: str | None = None
    tls_root_ca: str | None = None
    tls_cert: str | None = None
    tls_key: str | None = None
    user: str | None = None
    password_file: str | None = None

    @classmethod
    def from_env(cls, env: Mapping[str, str], mode: str = "client") -> "ZenohSettings":
        return cls(mode=mode, connect=_endpoints(env.get("ZENOH_CONNECT")),
                   listen=_endpoints(env.get("ZENOH_LISTEN")),
                   config_file=env.get("ZENOH_CONFIG") or None,
                   tls_root_ca=env.get("ZENOH_TLS_ROOT_CA") or None,
                   tls_cert=env.get("ZENOH_TLS_CERT") or None,
                   tls_key=env.get("ZENOH_TLS_KEY") or None,
                   user=env.get("ZENOH_USER") or None,
                   password_file=env.get("ZENOH_PASSWORD_FILE") or None)

    def _auth_json5(self) -> str:
        if not self.password_file:
            raise ZenohConfigError(f"ZENOH_USER {self.user} needs ZENOH_PASSWORD_FILE")
        try:
            password = Path(self.password_file).read_text().strip()
        except OSError as exc:
            raise ZenohConfigError(f"ZENOH_PASSWORD_FILE: {exc}") from None
        return json.dumps({"user": self.user, "password": password})

    def to_config(self) -> zenoh.Config:
        if self.config_file:
            try:
                return zenoh.Config.from_file(self.config_file)
            except Exception as exc:  # zenoh raises its own ZError for any bad file
                raise ZenohConfigError(f"ZENOH_CONFIG {self.config_file}: {exc}") from None
        if self.mode == "client" and not self.connect:
            raise ZenohConfigError("no router to connect to: set ZENOH_CONNECT "
                                   "(e.g. tcp/127.0.0.1:7447) or ZENOH_CONFIG")
        conf = zenoh.Config()
        conf.insert_json5("mode", f'"{self.mode}"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("transport/shared_memory", json.dumps(SHARED_MEMORY_OFF))
        conf.insert_json5("connect/endpoints", _json_list(self.connect))
        # a restarted router is found again within RECONNECT_MAX_MS, not zenoh's 1-4 s
        conf.insert_json5("connect/retry", '{"period_init_ms": 50, "period_max_ms": %d, '
                          '"period_increase_factor": 2}' % RECONNECT_MAX_MS)
        conf.insert_json5("listen/endpoints", _json_list(self.listen))
        self._insert_tls(conf)
        if self.user:
            conf.insert_json5("transport/auth/usrpwd", self._auth_json5())
        return conf

    def _insert_tls(self, conf: zenoh.Config) -> None:
        """``transport/link/tls`` from the TLS files (zenoh uses it for ``tls/`` endpoints)."""
        if (self.tls_cert is None) != (self.tls_key is None):
            raise ZenohConfigError("ZENOH_TLS_CERT and ZENOH_TLS_KEY go together")
        if any(e.startswith("tls/") for e in self.listen) and self.tls_cert is None:
            raise ZenohConfigError("listening on a tls/ endpoint needs ZENOH_TLS_CERT and "
                                   "ZENOH_TLS_KEY")
        for name in ("tls_root_ca", "tls_cert", "tls_key"):
            path = getattr(self, name)
            if path is not None and not os.path.isfile(path):
                raise ZenohConfigError(f"ZENOH_{name.upper()} {path}: no such file")
        tls = {}
        if self.tls_root_ca:
            tls["root_ca_certificate"] = self.tls_root_ca
        if self.tls_cert:   # a site's router may both listen and connect (docs/deploy.md)
            for side, endpoints in (("listen", self.listen), ("connect", self.connect)):
                if endpoints:
                    tls[f"{side}_certificate"] = self.tls_cert
                    tls[f"{side}_private_key"] = self.tls_key
            if self.tls_root_ca:   # mutual: both ends show a certificate of the authority
                tls["enable_mtls"] = True
        if tls:
            conf.insert_json5("transport/link/tls", json.dumps(tls))


def _on_zenoh_thread(fn) -> zenoh.handlers.Callback:
    """A callback run in order on zenoh's receive thread (it must be short)."""
    return zenoh.handlers.Callback(fn, indirect=False)


def _json_list(items) -> str:
    return "[" + ",".join(f'"{i}"' for i in items) + "]"


def open_session(settings: ZenohSettings) -> zenoh.Session:
    try:
        return zenoh.open(settings.to_config())
    except ZenohConfigError:
        raise
    except Exception as exc:
        raise ZenohConfigError(f"cannot open a zenoh session ({settings}): {exc}") from None


def open_router(config_file: str) -> zenoh.Session:
    """The embedded router: a router-mode session from its config file (services/access.py
    writes it: endpoint, credentials, access control)."""
    return open_session(ZenohSettings(mode="router", config_file=config_file))


class ZenohBus(Bus):
    def __init__(self, session: zenoh.Session, prefix: str = DEFAULT_PREFIX, name: str = "zenoh",
                 direct: bool = False):
        self.prefix = prefix
        self.direct = direct
        self.lock = threading.Lock()
        self._error: BaseException | None = None
        self._error_set = threading.Event()
        self.drops = DropCounter(name)
        self._last_t: dict[str, float] = {}
        self._session = session
        self._inbox: queue.Queue = queue.Queue()
        self._subs: dict[str, list[Subscription]] = defaultdict(list)
        self._raw: list[RawHandler] = []
        self._raw_sub: zenoh.Subscriber | None = None
        self._arrived: deque | None = None   # raw samples, with on_arrival
        # what this bus publishes, to its own advanced raw subscriber (see subscribe_raw)
        self._to_self: RawHandler | None = None
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._served: dict[str, bytes | None] = {}   # key -> latest payload, for serve_latest
        self._declared: list = []   # subscribers and tokens, undeclared on close
        self._closed = False
        self._held: list[tuple[str, bytes]] | None = None   # direct delivery on hold
        self._second_try: SecondTry | None = None   # the raw subscriber's, with on_miss
        self.alive_changed = threading.Event()   # watch_alive's set changed

    # -- publishing -----------------------------------------------------------------
    def publish_raw(self, key: str, payload: bytes, t: float = 0.0) -> None:
        if key in self._served:
            self._served[key] = payload
        pub = self._publishers.get(key)
        if pub is None:
            local = {} if self._to_self is None else {"allowed_destination":
                                                      zenoh.Locality.REMOTE}
            pub = zenoh.ext.declare_advanced_publisher(
                self._session, key, congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
                cache=zenoh.ext.CacheConfig(cache_depth(len(payload))),
                sample_miss_detection=zenoh.ext.MissDetectionConfig(), **local)
            self._publishers[key] = pub
        pub.put(payload)
        if self._to_self is not None:
            self._to_self(key, payload)

    # -- subscribing ----------------------------------------------------------------
    def subscribe(self, topic: Topic, handler: Handler,
                  on_invalid: InvalidHandler | None = None) -> None:
        key = topic.full_key(self.prefix)
        if key not in self._subs:
            if self.direct:
                def on_sample(sample, k=key):
                    self._deliver_now(k, sample.payload.to_bytes())
            else:
                def on_sample(sample, k=key, inbox=self._inbox):
                    inbox.put((k, sample.payload.to_bytes()))
            self._declared.append(
                self._session.declare_subscriber(key, _on_zenoh_thread(on_sample)))
        self._subs[key].append((topic, handler, on_invalid))

    def _deliver_now(self, key: str, payload: bytes) -> None:
        """Direct delivery, on zenoh's thread (kept for later while the bus is held)."""
        with self.lock:
            if self._held is not None:
                self._held.append((key, payload))
            else:
                self._dispatch_direct(key, payload)

    def _dispatch_direct(self, key: str, payload: bytes) -> None:
        if self._closed or self._error is not None:
            return
        try:
            self._dispatch(key, payload, self._subs.get(key, []))
        except BaseException as exc:   # raised again on the service's thread by spin()
            self._error = exc
            self._error_set.set()

    def hold(self) -> None:
        """Direct delivery: keep what arrives, in order, until :meth:`release` (a starting
        service catches up first: a restarted control must not command a state before it
        has the plan). A queued bus delivers only in :meth:`spin` anyway."""
        with self.lock:
            if self._held is None:
                self._held = []

    def release(self) -> None:
        """Deliver what was kept, in arrival order, then deliver as it comes."""
        with self.lock:
            held, self._held = self._held or [], None
            for key, payload in held:
                self._dispatch_direct(key, payload)

    def subscribe_raw(self, handler: RawHandler, on_arrival: RawHandler | None = None,
                      on_miss: MissHandler | None = None) -> None:
        """Every payload under the prefix, undecoded (the recorder), handed to ``handler`` by
        :meth:`spin`, in arrival order; one subscriber per bus.

        Queued by zenoh itself (a FIFO channel, no Python callback per sample), or, with
        ``on_arrival``, by a callback in order on zenoh's receive thread that first calls
        ``on_arrival(key, payload)`` (the recorder's journal, before it acknowledges); then
        ``handler`` gets a third argument, what ``on_arrival`` returned for that payload.

        ``on_miss`` (with ``on_arrival``): an advanced subscriber (zenoh.ext) that recovers
        the samples it missed from their publishers' caches (delivered in order, per
        publisher), and calls ``on_miss(key, n)`` for ``n`` it could not recover.
        """
        if self._raw_sub is not None:
            raise RuntimeError("one raw subscriber per bus")
        self._raw.append(handler)
        if on_arrival is None:
            self._raw_sub = self._session.declare_subscriber(
                all_keys(self.prefix), zenoh.handlers.FifoChannel(RAW_QUEUE_CAPACITY))
        else:
            arrived = self._arrived = deque()

            def arrive(key: str, payload: bytes) -> None:
                arrived.append((key, payload, on_arrival(key, payload)))

            def on_sample(sample):
                arrive(str(sample.key_expr), sample.payload.to_bytes())
            if on_miss is None:
                self._raw_sub = self._session.declare_subscriber(all_keys(self.prefix),
                                                                 _on_zenoh_thread(on_sample))
            else:
                if self._publishers:
                    raise RuntimeError("subscribe_raw(on_miss=...) must come before this bus "
                                       "publishes")
                # zenoh.ext's subscriber holds its lock while it calls back, and zenoh hands
                # a session's own put to its subscribers inside the put: an ack published
                # from the callback (the recorder's) would wait on that lock forever. This
                # bus's publishers send to the others only, and it hands its own puts to
                # the callback itself, at the same point: inside the put.
                self._to_self = arrive
                self._raw_sub = self._advanced_subscriber(on_sample, on_miss)
        self._declared.append(self._raw_sub)

    def _advanced_subscriber(self, on_sample, on_miss: MissHandler):
        """``<prefix>/**`` with recovery; a miss is reported on the key its publisher puts
        (learnt from the samples' source info: a gap is seen after a sample of it), once a
        second try at it has failed too (services/second_try.py)."""
        second = self._second_try = SecondTry(self._session, all_keys(self.prefix), on_sample,
                                              on_miss, time.monotonic)

        def on_numbered(sample):
            with second.lock:   # a sample a second try brings never interleaves with these
                second.delivered(sample)
                on_sample(sample)

        sub = zenoh.ext.declare_advanced_subscriber(
            self._session, all_keys(self.prefix), _on_zenoh_thread(on_numbered),
            recovery=zenoh.ext.RecoveryConfig(
                periodic_queries=timedelta(seconds=RECOVERY_PERIOD_S)))
        self._declared.append(sub.sample_miss_listener(_on_zenoh_thread(
            lambda miss: second.missed(miss.source, miss.nb))))
        return sub

    def settle_misses(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for the second tries at missed samples, then report what
        they still want as missed: the raw subscriber's ``on_miss`` counts are then final."""
        if self._second_try is not None:
            self._second_try.settle(timeout_s)

    def _raw_samples(self) -> Iterator[tuple]:
        if self._arrived is not None:
            while self._arrived:
                yield self._arrived.popleft()
            return
        while (sample := self._raw_sub.try_recv()) is not None:
            yield str(sample.key_expr), sample.payload.to_bytes()

    def _spin_raw(self) -> int:
        n = 0
        for item in self._raw_samples():
            for handler in self._raw:
                handler(*item)
            n += 1
        return n

    def spin(self, timeout: float = 0.0) -> int:
        """Deliver what has arrived, waiting up to ``timeout`` s for the first message.

        Direct delivery: wait up to ``timeout`` s; raise a handler's exception, if any.
        """
        if self.direct:
            self._error_set.wait(timeout)
            if self._error is not None:
                raise self._error
            return 0
        n = self._spin_raw() if self._raw_sub is not None else 0
        if n and timeout > 0:
            timeout = 0.0
        try:
            item = self._inbox.get(timeout=timeout) if timeout > 0 else self._inbox.get_nowait()
            while True:
                self._dispatch(item[0], item[1], self._subs.get(item[0], []))
                n += 1
                item = self._inbox.get_nowait()
        except queue.Empty:
            pass
        return n

    # -- the latest message, on request (a restarted service catches up) -------------
    def serve_latest(self, topic: Topic) -> None:
        """Answer queries on ``topic`` with the last message this bus published on it."""
        key = topic.full_key(self.prefix)
        self._served[key] = None

        def on_query(query: zenoh.Query) -> None:
            payload = self._served.get(key)
            if payload is not None:
                query.reply(key, payload)

        self._declared.append(self._session.declare_queryable(key, _on_zenoh_thread(on_query)))

    def serve_store(self, latest: Mapping[str, bytes]) -> None:
        """Answer queries on any key under the prefix with ``latest[key]`` (the recorder's
        memory of the last payload of every key: a restarted node catches up from it even
        when the node that published it is the one that died)."""
        def on_query(query: zenoh.Query) -> None:
            key = str(query.key_expr)
            payload = latest.get(key)
            if payload is not None:
                query.reply(key, payload)

        self._declared.append(self._session.declare_queryable(all_keys(self.prefix),
                                                              _on_zenoh_thread(on_query)))

    def fetch_latest(self, topic: Topic, timeout_s: float = 2.0) -> Message | None:
        """The latest message any ``serve_latest`` or ``serve_store`` peer holds for ``topic``
        (the one with the greatest time; None: none, or none valid)."""
        return max(self.fetch_each(topic, timeout_s), key=lambda m: m.time_s(), default=None)

    def fetch_each(self, topic: Topic, timeout_s: float = 2.0) -> list[Message]:
        """Every valid message the ``serve_latest`` and ``serve_store`` peers hold for
        ``topic`` (one per peer that answers)."""
        out = []
        for reply in self._session.get(topic.full_key(self.prefix), timeout=timeout_s,
                                       target=zenoh.QueryTarget.ALL,
                                       consolidation=zenoh.ConsolidationMode.NONE):
            if reply.ok is None:
                continue
            try:
                out.append(decode(topic, reply.ok.payload.to_bytes()))
            except DecodeError as exc:
                self.drops.drop(topic.key, str(exc))
        return out

    # -- liveliness -----------------------------------------------------------------
    def declare_alive(self, service: str) -> None:
        self._declared.append(
            self._session.liveliness().declare_token(liveliness_key(service, self.prefix)))

    def watch_alive(self) -> set[str]:
        """A set of the services holding a liveliness token, kept up to date by zenoh;
        ``alive_changed`` is set at each change (a waiter wakes at once)."""
        base = liveliness_key("", self.prefix)
        alive: set[str] = set()

        def on_token(sample: zenoh.Sample) -> None:
            name = str(sample.key_expr)[len(base):]
            if sample.kind == zenoh.SampleKind.PUT:
                alive.add(name)
            else:
                alive.discard(name)
            self.alive_changed.set()

        self._declared.append(self._session.liveliness().declare_subscriber(
            base + "*", _on_zenoh_thread(on_token), history=True))
        return alive

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._second_try is not None:
            self._second_try.close()
        for entity in self._declared + list(self._publishers.values()):
            try:
                entity.undeclare()
            except Exception:  # already gone with a broken session: nothing left to free
                pass
        self._session.close()
