"""Zenoh benchmarks for ``flatnav bench``: round trips measured side by side, interleaved.

Four round trips, each adding one layer to the one before, so that the difference between
two is what that layer costs:

- ``bare``: zenoh-python alone, the fastest echo there is: a child process puts every
  ping (a payload the size of a ``sim/state``) back from inside its subscriber callback,
  run on zenoh's receive thread (no thread hand-off), and the pong wakes the bench
  from a callback on zenoh's thread too.
- ``codec``: the same raw zenoh path, the child decoding the ``sim/state`` (typed,
  validated) and answering with an encoded ``control/command`` for it.
- ``bus``: the project's bus at both ends (``ZenohBus``, direct delivery): the bench
  publishes the state and decodes the command, the child is a node that answers every
  state with a fixed command.
- ``control``: the real control service (``python -m services.node control``) on the other
  end: the control law, the reference and the mixer added.

All go through the same embedded router on loopback, in the same run, one ping of each
kind in turn (``ROUNDS`` rounds of ``n``): this machine's load moves them alike, so the
ratio of the medians is the figure, and its spread over the rounds is reported. The
child processes are stopped by pid in ``finally``.

``python -m services.bench.round_trip echo PREFIX bare|codec|bus`` is the echo child.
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
from flatnav.messages import (CONTROL_COMMAND, SIM_STATE, ControlCommand, RefPoint, decode,
                              encode)
from flatnav.state import VehicleState
from services.processes import Harness, clean_env, service_argv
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
    """One raw zenoh round trip per call, through an echo child (bare or codec)."""

    def __init__(self, session: zenoh.Session, prefix: str, payload: bytes):
        self.payload = payload
        self.pongs: queue.Queue = queue.Queue()   # not SimpleQueue: see services/zenoh_bus.py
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


class _StatePing:
    """One state -> command round trip per call, on the project's bus (control or bus echo)."""

    def __init__(self, bus: ZenohBus, cfg: Config):
        self.bus, self.cfg, self.i = bus, cfg, 0
        self.replies: queue.Queue = queue.Queue()   # not SimpleQueue: see services/zenoh_bus.py
        bus.subscribe(CONTROL_COMMAND, lambda m: self.replies.put(m.t))

    def __call__(self) -> float:
        self.i += 1
        t = self.i / self.cfg.control.rate_hz
        t0 = time.perf_counter()
        self.bus.publish(SIM_STATE, _hover_state(t, self.cfg))
        while self.replies.get(timeout=REPLY_TIMEOUT_S) != t:
            pass
        return time.perf_counter() - t0


KINDS = ("bare", "codec", "bus", "control")


def round_trips(n: int = 400, rounds: int = ROUNDS) -> dict:
    """Median round trips (us) of ``rounds`` x ``n`` interleaved pings of each of ``KINDS``."""
    cfg = Config()
    prefix = f"bench{os.getpid()}"
    harness = Harness(clean_env(os.environ), prefix, "bench")
    session = None
    buses: list[ZenohBus] = []
    try:
        payload = encode(_hover_state(12.345678901234, cfg))
        echoes = [harness.spawn(service_argv("services.bench.round_trip", "echo", f"{prefix}/{k}", k),
                                stdout=subprocess.PIPE) for k in KINDS[:3]]
        control = harness.spawn(service_argv("services.node", "control", "--prefix", prefix,
                                             "--log-level", "WARNING"))
        for echo in echoes:
            if echo.stdout.readline().strip() != b"ready":
                raise RuntimeError("an echo process did not start")

        def exited() -> None:
            if control.poll() is not None:
                raise RuntimeError("the control service exited before it came up")
        harness.wait_alive(["control"], READY_TIMEOUT_S, exited)
        settings = ZenohSettings.from_env(harness.env)
        session = open_session(settings)
        for p in (f"{prefix}/bus", prefix):
            buses.append(ZenohBus(open_session(settings), p, "bench", direct=True))
        raw = [_BarePing(session, f"{prefix}/{k}", payload) for k in KINDS[:2]]
        pings = dict(zip(KINDS, raw + [_StatePing(b, cfg) for b in buses]))
        try:
            for r in raw:
                r.wait_route()
            for _ in range(WARM_UP):
                for ping in pings.values():
                    ping()
            per_round = []
            for _ in range(rounds):
                samples: dict[str, list[float]] = {k: [] for k in KINDS}
                for _ in range(n):
                    for k, ping in pings.items():
                        samples[k].append(ping())
                per_round.append(samples)
        finally:
            for r in raw:
                r.close()
    finally:
        for b in buses:
            b.close()
        if session is not None:
            session.close()
        harness.close()
    us = {k: statistics.median([x for r in per_round for x in r[k]]) * 1e6 for k in KINDS}
    ratios = [statistics.median(r["control"]) / statistics.median(r["bare"]) for r in per_round]
    return {"bare_us": us["bare"], "control_us": us["control"],
            "ratio": us["control"] / us["bare"], "median_us": us, "round_ratios": ratios,
            "payload_bytes": len(payload), "n": n * rounds}


def _fixed_command(t: float) -> ControlCommand:
    return ControlCommand(t=t, u=[9.81, 0.0, 0.0, 0.0], thrust=[1.6, 1.6, 1.6, 1.6],
                          ref=RefPoint(x=0.0, y=0.0, z=15.0, yaw=0.0), mode="hover",
                          saturated=False)


def _echo(prefix: str, kind: str) -> int:
    session = open_session(ZenohSettings.from_env(os.environ))
    declared: list = []
    if kind == "bus":
        bus = ZenohBus(session, prefix, "echo", direct=True)
        bus.subscribe(SIM_STATE, lambda s: bus.publish(CONTROL_COMMAND, _fixed_command(s.t)))
    else:
        pub = session.declare_publisher(f"{prefix}/pong")
        if kind == "codec":
            def answer(sample) -> None:
                state = decode(SIM_STATE, sample.payload.to_bytes())
                pub.put(encode(_fixed_command(state.t)))
        else:
            def answer(sample) -> None:
                pub.put(sample.payload.to_bytes())
        declared = [session.declare_subscriber(f"{prefix}/ping", _direct(answer)), pub]
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    print("ready", flush=True)
    try:
        stop.wait()
    finally:
        for entity in declared:
            entity.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "echo" and sys.argv[3] in KINDS[:3]:
        sys.exit(_echo(sys.argv[2], sys.argv[3]))
    print(round_trips())
