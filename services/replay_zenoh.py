"""``flatnav replay --transport zenoh``: the service as its own process, fed over Zenoh.

A private router on a free loopback port, ``python -m services.<name>`` with
the recorded config (a JSON file) and prefix, one session that publishes the
recorded inputs in order and collects every output payload. Collection ends
when each output topic has as many messages as the recording (then
``SETTLE_S`` more, to catch extra ones) or when nothing has arrived for
``QUIET_S``. The process is stopped by pid on every path.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from flatnav.config import Config, config_to_dict
from services.launcher import STARTUP_TIMEOUT_S, free_port, stop_process
from services.replay import ReplayError
from services.zenoh_bus import ZenohBus, ZenohSettings, open_router, open_session

QUIET_S = 3.0      # no output for this long: the service is done with its inputs
SETTLE_S = 0.5     # after the expected counts, wait this long for extra outputs
POLL_S = 0.05


class ReplayProcessError(ReplayError):
    """The service process could not be run for the replay."""


def replay_process(service: str, cfg: Config, prefix: str, feed, out_keys,
                   expected: dict[str, int]) -> dict[str, list[bytes]]:
    replayed: dict[str, list[bytes]] = {k: [] for k in out_keys}
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_router(endpoint)
    env = {k: v for k, v in os.environ.items() if not k.startswith("ZENOH_")}
    env["ZENOH_CONNECT"] = endpoint
    with tempfile.TemporaryDirectory() as tmp:
        config = Path(tmp) / "config.json"
        config.write_text(json.dumps(config_to_dict(cfg)))
        proc = subprocess.Popen([sys.executable, "-m", f"services.{service}", "--scenario",
                                 str(config), "--prefix", prefix, "--log-level", "WARNING"],
                                env=env, stdin=subprocess.DEVNULL)
        bus = ZenohBus(open_session(ZenohSettings.from_env(env)), prefix, "replay")
        try:
            alive = bus.watch_alive()
            bus.subscribe_raw(lambda key, payload: replayed[key].append(payload)
                              if key in replayed else None)
            deadline = time.monotonic() + STARTUP_TIMEOUT_S
            while service not in alive:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise ReplayProcessError(f"services.{service} did not come up "
                                             f"(exit code {proc.poll()})")
                time.sleep(POLL_S)
            for key, payload, t in feed:
                bus.publish_raw(key, payload, t)
            _collect(bus, replayed, expected)
        finally:
            bus.close()
            stop_process(proc)
            router.close()
    return replayed


def _collect(bus: ZenohBus, replayed, expected) -> None:
    last_count, last_change = -1, time.monotonic()
    complete_at = None
    while True:
        bus.spin(timeout=POLL_S)
        now = time.monotonic()
        count = sum(len(v) for v in replayed.values())
        if count != last_count:
            last_count, last_change = count, now
        if complete_at is None and all(len(replayed[k]) >= n for k, n in expected.items()):
            complete_at = now
        if (complete_at is not None and now - complete_at >= SETTLE_S) or \
                now - last_change >= QUIET_S:
            return
