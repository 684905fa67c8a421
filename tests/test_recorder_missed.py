"""The recorder's missed samples (services/zenoh_bus.py, services/recorder/driver.py): every
publisher numbers its samples and caches its last CACHE_SAMPLES (zenoh.ext); the recorder's
advanced subscriber recovers a gap from that cache, through the router's access control
(services/access.py), and counts what it cannot recover, per topic."""
import os
import threading
from collections import defaultdict

import pytest

from conftest import hover_state, unique_prefix, wait_matched, wait_until
from flatnav.messages import SIM_STATE, encode
from services.processes import Harness, clean_env
from services.zenoh_bus import CACHE_SAMPLES, ZenohBus, ZenohSettings, open_session

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

LOST = 3 * CACHE_SAMPLES   # states published while the router is down: more than a cache


def _bus(harness, user):
    """A session as the manifest's ``user``, with its credentials (the router's ACL)."""
    env = {**harness.env, **harness.credentials.env(user)}
    return ZenohBus(open_session(ZenohSettings.from_env(env)), harness.bus_prefix, user)


def test_a_gap_is_recovered_from_the_cache_and_the_rest_counted_as_missed(tmp_path):
    prefix = unique_prefix()
    harness = Harness({**clean_env(os.environ), "FLATNAV_PREFIX": prefix}, prefix, "test",
                      tmp_path / "router.log", router_process=True)
    buses = []
    try:
        sim, rec = _bus(harness, "sim"), _bus(harness, "recorder")
        buses += [sim, rec]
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
        assert wait_until(lambda: len(got) + missed[key] == len(sent), 5.0), \
            (len(sent), len(got), dict(missed))
        recovered = [p for p in got if p in sent[10:10 + LOST]]
        print(f"sent {len(sent)}, received {len(got)} ({len(recovered)} of the {LOST} sent "
              f"while the router was down, from the cache), missed {dict(missed)}")
        assert len(set(got)) == len(got)            # each once, in the order sent
        assert got == [p for p in sent if p in got]
        assert recovered                            # the cache answered through the ACL
        assert missed[key] >= LOST - CACHE_SAMPLES  # older than the cache: counted
        assert set(missed) == {key}
    finally:
        for bus in buses:
            bus.close()
        harness.close()
