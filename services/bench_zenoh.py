"""Zenoh benchmarks for ``flatnav bench``: round trips measured side by side.

- ``bare``: zenoh-python alone. A child process echoes every ping (a payload
  the size of a ``sim/state``) back from inside its subscriber callback.
- ``control``: the real control service (``python -m services.control``):
  a ``sim/state`` goes out on the ZenohBus, the time until its
  ``control/command`` arrives is one round trip (decode, validate, the control
  law, the mixer, encode, two router hops each way).

Both go through the same embedded router on loopback, in the same run. The
child processes are stopped by pid in ``finally``.

``python -m services.bench_zenoh echo PREFIX`` is the bare echo child.
"""

from __future__ import annotations

import os
import queue
import signal
import statistics
import subprocess
import sys
import threading
import time

from flatnav.config import Config
from flatnav.messages import CONTROL_COMMAND, SIM_STATE, encode
from flatnav.state import VehicleState
from services.processes import Harness, clean_env, service_argv, stop_process
from services.zenoh_bus import ZenohSettings, open_session

READY_TIMEOUT_S = 60.0
REPLY_TIMEOUT_S = 5.0


def _hover_state(t: float, cfg: Config) -> VehicleState:
    return VehicleState.at_rest(t, 0.0, 0.0, cfg.mission.altitude_m)


def _median_us(samples: list[float]) -> float:
    return statistics.median(samples) * 1e6


def bare_ping_pong(harness: Harness, n: int, payload: bytes) -> float:
    """Median round trip (us) of zenoh-python alone, through the router."""
    env, prefix = harness.env, harness.bus.prefix
    child = harness.spawn(service_argv("services.bench_zenoh", "echo", prefix),
                          stdout=subprocess.PIPE)
    child_out = child.stdout
    session = open_session(ZenohSettings.from_env(env))
    pongs: queue.SimpleQueue = queue.SimpleQueue()
    sub = session.declare_subscriber(f"{prefix}/pong", lambda s: pongs.put(s.payload.to_bytes()))
    pub = session.declare_publisher(f"{prefix}/ping")
    try:
        if child_out.readline().strip() != b"ready":
            raise RuntimeError("the echo process did not start")
        samples = []
        deadline = time.monotonic() + READY_TIMEOUT_S
        while True:   # the first pong proves the route exists
            pub.put(payload)
            try:
                pongs.get(timeout=0.2)
                break
            except queue.Empty:
                if time.monotonic() > deadline:
                    raise RuntimeError("no pong from the echo process") from None
        for _ in range(n):
            t0 = time.perf_counter()
            pub.put(payload)
            pongs.get(timeout=REPLY_TIMEOUT_S)
            samples.append(time.perf_counter() - t0)
        return _median_us(samples)
    finally:
        sub.undeclare()
        pub.undeclare()
        session.close()
        stop_process(child)


def control_round_trip(harness: Harness, n: int, cfg: Config) -> float:
    """Median state -> command round trip (us) through the control service."""
    child = harness.spawn(service_argv("services.control", "--prefix", harness.bus.prefix,
                                       "--log-level", "WARNING"))
    bus = harness.bus
    replies: list[float] = []
    bus.subscribe(CONTROL_COMMAND, lambda m: replies.append(m.t))
    try:
        def exited() -> None:
            if child.poll() is not None:
                raise RuntimeError("the control service exited before it came up")
        harness.wait_alive(["control"], READY_TIMEOUT_S, exited)
        samples, t = [], 0.0
        for i in range(n + 20):   # the first 20 warm the route and the caches
            t = (i + 1) / cfg.control.rate_hz
            t0 = time.perf_counter()
            bus.publish(SIM_STATE, _hover_state(t, cfg))
            while not replies or replies[-1] != t:
                if not bus.spin(timeout=REPLY_TIMEOUT_S):
                    raise RuntimeError(f"no command for the state at t = {t}")
            if i >= 20:
                samples.append(time.perf_counter() - t0)
        return _median_us(samples)
    finally:
        stop_process(child)


def round_trips(n: int = 2000) -> dict:
    cfg = Config()
    prefix = f"bench{os.getpid()}"
    harness = Harness(clean_env(os.environ), prefix, "bench")
    try:
        payload = encode(_hover_state(12.345678901234, cfg))
        bare = bare_ping_pong(harness, n, payload)
        control = control_round_trip(harness, n, cfg)
    finally:
        harness.close()
    return {"bare_us": bare, "control_us": control, "ratio": control / bare,
            "payload_bytes": len(payload), "n": n}


def _echo(prefix: str) -> int:
    session = open_session(ZenohSettings.from_env(os.environ))
    pub = session.declare_publisher(f"{prefix}/pong")
    sub = session.declare_subscriber(f"{prefix}/ping", lambda s: pub.put(s.payload.to_bytes()))
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    print("ready", flush=True)
    try:
        stop.wait()
    finally:
        sub.undeclare()
        pub.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "echo":
        sys.exit(_echo(sys.argv[2]))
    print(round_trips())
