"""``python -m services.bench.probe PREFIX OUT``: the arrival times of ``sim/state`` under
PREFIX, as a consumer on the loop's critical path sees them (flatnav bench's real-time
jitter).

Its own process at control's real-time priority (services/priority.py), so that the
arrivals measure the sim's period and the router, not the benchmark's own scheduling;
zenoh settings and credentials from the environment as for any service. On SIGTERM it
writes the arrivals (``time.perf_counter()``: CLOCK_MONOTONIC, the same clock in every
process) as a JSON list to OUT.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
import threading
import time

import zenoh

from flatnav.messages import SIM_STATE, liveliness_key
from services.manifest import load_manifest
from services.priority import set_priority
from services.zenoh_bus import ZenohSettings, open_session

PROBE = "probe"   # its liveliness token's name: it listens from then on


def main(argv: list[str]) -> int:
    prefix, out = argv
    set_priority(load_manifest().nodes["control"].priority, os.environ,
                 logging.getLogger("flatnav.probe"))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    arrivals: list[float] = []
    session = open_session(ZenohSettings.from_env(os.environ))
    try:
        sub = session.declare_subscriber(
            SIM_STATE.full_key(prefix), zenoh.handlers.Callback(lambda _s: arrivals.append(time.perf_counter()),
                                         indirect=False))
        token = session.liveliness().declare_token(liveliness_key(PROBE, prefix))
        stop.wait()
        token.undeclare()
        sub.undeclare()
    finally:
        session.close()
    with open(out, "w") as f:
        json.dump(arrivals, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
