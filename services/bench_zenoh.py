"""Zenoh benchmarks for ``flatnav bench``: round trips measured side by side, interleaved.

- ``bare``: zenoh-python alone, the fastest echo there is: a child process puts every
  ping (a payload the size of a ``sim/state``) back from inside its subscriber callback,
  run on zenoh's receive thread (no thread hand-off), and the pong wakes the bench
  from a callback on zenoh's thread too.
- ``control``: the real control service (``python -m services.control``): a
  ``sim/state`` goes out on a ZenohBus, the time until its ``control/command`` arrives is
  one round trip (decode, validate, the control law, the mixer, encode, two router hops
  each way). The bench's bus delivers directly on zenoh's thread, as the sim's does.

Both go through the same embedded router on loopback, in the same run, one ping of each
in turn (``ROUNDS`` rounds of ``n`` pairs): this machine's load moves both alike, so the
ratio of the medians is the figure, and its spread over the rounds is reported. The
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

import zenoh

from flatnav.config import Config
from flatnav.messages import CONTROL_COMMAND, SIM_STATE, encode
from flatnav.state import VehicleState
from services.processes import Harness, clean_env, service_argv, stop_process
from services.zenoh_bus import ZenohBus, ZenohSettings, open_session

READY_TIMEOUT_S = 60.0
REPLY_TIMEOUT_S = 5.0
WARM_UP = 50   # round trips of each kind before measuring (routes, caches)
ROUNDS = 5


def _hover_state(t: float, cfg: Config) -> VehicleState:
    return VehicleState.at_rest(t, 0.0, 0.0, cfg.mission.altitude_m)


def _direct(fn) -> zenoh.handlers.Callback:
    return zenoh.handlers.Callback(fn, indirect=False)


class _BarePing:
    """One bare round trip per call, through the echo child."""

    def __init__(self, session: zenoh.Session, prefix: str, payload: bytes):
        self.payload = payload
        self.pongs: queue.SimpleQueue = queue.SimpleQueue()
        self.sub = session.declare_subscriber(f"{prefix}/pong", _direct(
            lambda s: self.pongs.put(None)))
        self.pub = session.declare_publisher(f"{prefix}/ping")

    def wait_route(self) -> None:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while True:   # the first pong proves the route exists
            self.pub.put(self.payload)
            try:
                self.pongs.get(timeout=0.2)
                break
            except queue.Empty:
                if time.monotonic() > deadline:
                    raise RuntimeError("no pong from the echo process") from None
        while not self.pongs.empty():
            self.pongs.get()

    def __call__(self) -> float:
        t0 = time.perf_counter()
        self.pub.put(self.payload)
        self.pongs.get(timeout=REPLY_TIMEOUT_S)
        return time.perf_counter() - t0

    def close(self) -> None:
        self.sub.undeclare()
        self.pub.undeclare()


class _ControlPing:
    """One state -> command round trip per call, through the control service."""

    def __init__(self, bus: ZenohBus, cfg: Config):
        self.bus, self.cfg, self.i = bus, cfg, 0
        self.replies: queue.SimpleQueue = queue.SimpleQueue()
        bus.subscribe(CONTROL_COMMAND, lambda m: self.replies.put(m.t))

    def __call__(self) -> float:
        self.i += 1
        t = self.i / self.cfg.control.rate_hz
        t0 = time.perf_counter()
        self.bus.publish(SIM_STATE, _hover_state(t, self.cfg))
        while self.replies.get(timeout=REPLY_TIMEOUT_S) != t:
            pass
        return time.perf_counter() - t0


def round_trips(n: int = 400, rounds: int = ROUNDS) -> dict:
    """Median round trips (us) of ``rounds`` x ``n`` interleaved bare and control pings."""
    cfg = Config()
    prefix = f"bench{os.getpid()}"
    harness = Harness(clean_env(os.environ), prefix, "bench")
    session = bus = None
    try:
        payload = encode(_hover_state(12.345678901234, cfg))
        echo = harness.spawn(service_argv("services.bench_zenoh", "echo", f"{prefix}/bare"),
                             stdout=subprocess.PIPE)
        control = harness.spawn(service_argv("services.control", "--prefix", prefix,
                                             "--log-level", "WARNING"))
        if echo.stdout.readline().strip() != b"ready":
            raise RuntimeError("the echo process did not start")

        def exited() -> None:
            if control.poll() is not None:
                raise RuntimeError("the control service exited before it came up")
        harness.wait_alive(["control"], READY_TIMEOUT_S, exited)
        session = open_session(ZenohSettings.from_env(harness.env))
        bus = ZenohBus(open_session(ZenohSettings.from_env(harness.env)), prefix, "bench",
                       direct=True)
        bare, ctl = _BarePing(session, f"{prefix}/bare", payload), _ControlPing(bus, cfg)
        try:
            bare.wait_route()
            for _ in range(WARM_UP):
                bare(), ctl()
            per_round = []
            for _ in range(rounds):
                b, c = [], []
                for _ in range(n):
                    b.append(bare())
                    c.append(ctl())
                per_round.append((b, c))
        finally:
            bare.close()
    finally:
        if bus is not None:
            bus.close()
        if session is not None:
            session.close()
        harness.close()
    bare_all = [s for b, _ in per_round for s in b]
    ctl_all = [s for _, c in per_round for s in c]
    bare_us, control_us = statistics.median(bare_all) * 1e6, statistics.median(ctl_all) * 1e6
    ratios = [statistics.median(c) / statistics.median(b) for b, c in per_round]
    return {"bare_us": bare_us, "control_us": control_us, "ratio": control_us / bare_us,
            "round_ratios": ratios, "payload_bytes": len(payload), "n": n * rounds}


def _echo(prefix: str) -> int:
    session = open_session(ZenohSettings.from_env(os.environ))
    pub = session.declare_publisher(f"{prefix}/pong")
    sub = session.declare_subscriber(f"{prefix}/ping",
                                     _direct(lambda s: pub.put(s.payload.to_bytes())))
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
