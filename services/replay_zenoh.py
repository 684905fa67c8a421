"""``flatnav replay --transport zenoh``: the service as its own process, fed over Zenoh.

A private router on a free loopback port (services/processes.py),
``python -m`` and the node's entry point (``services.node NAME``, or its own module) with the recorded config (a JSON file) and prefix, one
session that publishes the
recorded inputs in order and collects every output payload. Collection ends
when each output topic has as many messages as the recording (then
``SETTLE_S`` more, to catch extra ones) or when nothing has arrived for
``QUIET_S``. The process is stopped by pid on every path.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

from flatnav.config import Config, config_to_dict
from services.processes import Harness, StartupError, clean_env, service_argv
from services.zenoh_bus import ZenohBus

QUIET_S = 3.0      # no output for this long: the service is done with its inputs
SETTLE_S = 0.5     # after the expected counts, wait this long for extra outputs
POLL_S = 0.05


class ReplayProcessError(RuntimeError):
    """The service process could not be run for the replay."""


def replay_process(entry_point: list[str], service: str, cfg: Config, prefix: str, feed, out_keys,
                   expected: dict[str, int]) -> dict[str, list[bytes]]:
    replayed: dict[str, list[bytes]] = {k: [] for k in out_keys}
    with tempfile.TemporaryDirectory() as tmp:
        config = Path(tmp) / "config.json"
        config.write_text(json.dumps(config_to_dict(cfg)))
        harness = Harness(clean_env(os.environ), prefix, "replay")
        try:
            proc = harness.spawn(service_argv(*entry_point, "--scenario", str(config), "--prefix",
                                              prefix, "--log-level", "WARNING"))
            harness.bus.subscribe_raw(lambda key, payload: replayed[key].append(payload)
                                      if key in replayed else None)

            def exited() -> None:
                if proc.poll() is not None:
                    raise ReplayProcessError(f"{' '.join(entry_point)} exited with code {proc.poll()} "
                                             "before it came up")
            try:
                harness.wait_alive([service], check=exited)
            except StartupError as exc:
                raise ReplayProcessError(str(exc)) from None
            for key, payload, t in feed:
                harness.bus.publish_raw(key, payload, t)
            _collect(harness.bus, replayed, expected)
        finally:
            harness.close()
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
