"""What every ``python -m services.<name>`` shares: arguments, config, bus, signals, loop.

A service is a *driver* object built from (config, bus, arguments). The loop
delivers bus messages on the main thread and calls ``driver.poll(now)``
(monotonic wall seconds; returns how long it may sleep, or None) between
deliveries, until SIGTERM or SIGINT; then ``driver.finish()`` (a node first
handles the messages already received, so the log is complete) and the
session is closed. Configuration: ``--scenario`` (name or TOML path, default ``paper``)
and the environment, read here once (``FLATNAV_PREFIX``, ``ZENOH_*``, see
services/zenoh_bus.py).

Exit codes: 0 stopped by a signal (or the driver finished), 1 the service
failed, 2 bad arguments or config, 4 no zenoh session (router unreachable).
"""

from __future__ import annotations

import argparse
import gc
import logging
import os
import signal
import sys
import threading
import time
from typing import Callable, Mapping, Protocol

from flatnav.config import Config, ConfigError
from flatnav.messages import DEFAULT_PREFIX
from flatnav.scenarios import load_scenario
from services.zenoh_bus import ZenohBus, ZenohConfigError, ZenohSettings, open_session

EXIT_OK, EXIT_FAILED, EXIT_CONFIG, EXIT_BUS = 0, 1, 2, 4
SPIN_S = 0.05   # longest wait for a message, so a signal is seen promptly


class Driver(Protocol):
    # batch_s (optional attribute): handle messages in batches this often instead of
    # as each arrives (a recorder is not on anyone's critical path)
    def poll(self, now: float) -> float | None: ...
    def finish(self) -> None: ...


class NodeDriver:
    """A node that only reacts to messages; on stop it first handles what has arrived."""

    def __init__(self, node, bus: ZenohBus):
        self.node, self.bus = node, bus

    def poll(self, now: float) -> float | None:
        return None

    def finish(self) -> None:
        while self.bus.spin():
            pass


def base_parser(name: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"python -m services.{name}",
                                description=f"flatnav {name} service on Zenoh")
    p.add_argument("--scenario", default=None, help="scenario name or TOML path (default: paper)")
    p.add_argument("--prefix", default=None,
                   help=f"key prefix (default: $FLATNAV_PREFIX or {DEFAULT_PREFIX})")
    p.add_argument("--log-level", default="INFO", help="logging level (default: INFO)")
    return p


def run_service(name: str, build: Callable[[Config, ZenohBus, argparse.Namespace], Driver],
                argv: list[str] | None = None, parser: argparse.ArgumentParser | None = None,
                env: Mapping[str, str] = os.environ, direct: bool = False) -> int:
    """``direct``: messages are handled on zenoh's thread (services/zenoh_bus.py)."""
    args = (parser or base_parser(name)).parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), stream=sys.stderr,
                        format=f"%(asctime)s {name} %(levelname)s %(message)s")
    log = logging.getLogger(f"flatnav.{name}")
    try:
        _, cfg = load_scenario(args.scenario)
        settings = ZenohSettings.from_env(env)
    except ConfigError as exc:
        log.error("%s", exc)
        return EXIT_CONFIG
    prefix = args.prefix or env.get("FLATNAV_PREFIX") or DEFAULT_PREFIX
    try:
        session = open_session(settings)
    except ZenohConfigError as exc:
        log.error("%s", exc)
        return EXIT_BUS

    stop = threading.Event()

    def on_signal(signum, _frame):
        log.info("%s received: stopping", signal.Signals(signum).name)
        stop.set()

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, on_signal)
    bus = ZenohBus(session, prefix, name, direct=direct)
    try:
        driver = build(cfg, bus, args)
        gc.collect()
        gc.freeze()   # start-up objects (modules, textures, tables) leave the GC's scans
        bus.declare_alive(name)
        log.info("running on %s (prefix %s)", settings.connect or settings.config_file, prefix)
        batch_s = getattr(driver, "batch_s", None)
        while not stop.is_set():
            with bus.lock:   # a direct bus delivers under it: the node is never entered twice
                wait = driver.poll(time.monotonic())
            if batch_s:   # not on the critical path: wake once per batch, not per message
                stop.wait(batch_s)
                bus.spin()
            else:
                bus.spin(timeout=SPIN_S if wait is None else max(0.0, min(SPIN_S, wait)))
        with bus.lock:
            driver.finish()
        return EXIT_OK
    except Exception:
        log.exception("%s failed", name)
        return EXIT_FAILED
    finally:
        if bus.drops.total:
            log.info("dropped %d invalid messages: %s", bus.drops.total, dict(bus.drops.counts))
        bus.close()
