"""The recorder's missed samples (services/zenoh_bus.py, services/recorder/driver.py): every
publisher numbers its samples and caches its last ones (zenoh.ext, cache_depth); the
recorder's advanced subscriber recovers a gap from that cache, through the router's access
control (services/access.py), asks again for what zenoh.ext could not recover
(services/second_try.py), and counts what it still lacks, per topic."""
import os
import threading
import time
from collections import defaultdict

import pytest

from conftest import hover_state, unique_prefix, wait_matched, wait_until
from flatnav.messages import SIM_STATE, encode
from services.processes import Harness, clean_env
from services.second_try import SecondTry
from services.zenoh_bus import ZenohBus, ZenohSettings, cache_depth, open_session

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

DEPTH = cache_depth(len(encode(hover_state(0.0))))   # states each publisher caches
LOST = 3 * DEPTH   # states published while the router is down: more than a cache


def _bus(harness, user):
    """A session as the manifest's ``user``, with its credentials (the router's ACL)."""
    env = {**harness.env, **harness.credentials.env(user)}
    return ZenohBus(open_session(ZenohSettings.from_env(env)), harness.bus_prefix, user)


@pytest.fixture
def flight(tmp_path):
    """(prefix, harness, the sim's bus, the recorder's bus) on a router with access control;
    all closed at the end."""
    prefix = unique_prefix()
    harness = Harness({**clean_env(os.environ), "FLATNAV_PREFIX": prefix}, prefix, "test",
                      tmp_path / "router.log", router_process=True)
    buses = []
    try:
        buses += [_bus(harness, "sim"), _bus(harness, "recorder")]
        yield prefix, harness, *buses
    finally:
        for bus in buses:
            bus.close()
        harness.close()


def test_a_gap_is_recovered_from_the_cache_and_the_rest_counted_as_missed(flight):
    prefix, harness, sim, rec = flight
    got, missed, lock = [], defaultdict(int), threading.Lock()

    def on_miss(key, n):
        with lock:
            missed[key] += n
    rec.subscribe_raw(lambda *_: None, on_arrival=lambda k, p: got.append(p),
                      on_miss=on_miss)
    assert wait_matched(sim, SIM_STATE)
    sent = [encode(hover_state(0.01 * i)) for i in range(10)]
    for payload in sent:
        sim.publish_raw(SIM_STATE.full_key(prefix), payload)
    assert wait_until(lambda: len(got) == 10, 5.0)
    harness.router_proc.kill()
    harness.router_proc.wait(5)
    for i in range(10, 10 + LOST):   # nowhere to go: only the publisher's cache has them
        sent.append(encode(hover_state(0.01 * i)))
        sim.publish_raw(SIM_STATE.full_key(prefix), sent[-1])
    harness.restart_router()
    # one more at a time until one arrives: the gap before it is then seen
    while not wait_until(lambda: sent[-1] in got, 0.2):
        assert len(sent) < 10 + LOST + 200, "the router never came back"
        sent.append(encode(hover_state(0.01 * len(sent))))
        sim.publish_raw(SIM_STATE.full_key(prefix), sent[-1])
    key = SIM_STATE.full_key(prefix)
    rec.settle_misses(10.0)   # the second tries: ended, or given up and counted
    assert wait_until(lambda: len(got) + missed[key] == len(sent), 5.0), \
        (len(sent), len(got), dict(missed))
    recovered = [p for p in got if p in sent[10:10 + LOST]]
    print(f"sent {len(sent)}, received {len(got)} ({len(recovered)} of the {LOST} sent "
          f"while the router was down, from the cache), missed {dict(missed)}")
    assert len(set(got)) == len(got) and set(got) <= set(sent)   # each once
    assert recovered                            # the cache answered through the ACL
    assert missed[key] >= LOST - DEPTH          # older than the cache: counted
    assert set(missed) == {key}


def test_a_second_try_brings_what_zenoh_ext_reported_missed_and_counts_what_is_gone(flight):
    """A gap zenoh.ext gave up on (around a router restart its one query can come back short
    while the cache still holds the samples) is asked for again: each wanted sample is
    delivered once, nothing is reported; a gap older than the cache is reported whole."""
    prefix, _, sim, rec = flight
    key = SIM_STATE.full_key(prefix)
    seen = []
    sub = rec._session.declare_subscriber(key, seen.append)
    assert wait_matched(sim, SIM_STATE)
    sent = [encode(hover_state(0.01 * i)) for i in range(DEPTH + 10)]
    for payload in sent[:10]:
        sim.publish_raw(key, payload)
    assert wait_until(lambda: len(seen) == 10, 5.0)
    source = seen[0].source_info.source_id
    got, reported = [], []
    second = SecondTry(rec._session, f"{prefix}/**",
                       lambda s: got.append(s.payload.to_bytes()),
                       lambda k, n: reported.append((k, n)), time.monotonic,
                       delays=(0.05, 0.1))
    try:
        second.delivered(seen[2])
        second.missed(source, 5)                  # 3..7: in the cache
        assert wait_until(lambda: not second.pending(), 5.0)
        assert got == sent[3:8] and reported == []
        for payload in sent[10:]:                 # 0..9 pushed out of the cache
            sim.publish_raw(key, payload)
        assert wait_until(lambda: len(seen) == len(sent), 5.0)
        second.missed(source, 5)                  # after 2 again: 3..7, gone
        assert wait_until(lambda: reported, 5.0)
        assert reported == [(key, 5)] and got == sent[3:8]
    finally:
        second.close()
        sub.undeclare()
