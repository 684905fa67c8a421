"""Shared fixtures for the tests over real Zenoh on loopback.

Every test gets its own router port and key prefix; every process a test
starts is stopped by pid at teardown (SIGTERM, then SIGKILL), even when the
test fails; every session is closed.
"""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "tests" / "fixtures"
_counter = itertools.count()


def unique_prefix() -> str:
    return f"t{os.getpid()}x{next(_counter)}{uuid.uuid4().hex[:6]}"


def processes_with(text: str) -> list[int]:
    """Pids of live processes whose command line contains ``text``."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if text in cmdline and state != "Z":
            pids.append(int(entry.name))
    return pids


def wait_until(predicate, timeout_s: float, poll_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return predicate()


def hover_state(t: float, z: float = 15.0) -> dict:
    """A ``sim/state`` message at rest at altitude ``z``."""
    return {"t": t, "x": 0.0, "y": 0.0, "z": z, "vx": 0.0, "vy": 0.0, "vz": 0.0, "roll": 0.0,
            "pitch": 0.0, "yaw": 0.0, "roll_rate": 0.0, "pitch_rate": 0.0, "yaw_rate": 0.0}


def spin_until(bus, predicate, timeout_s: float = 10.0) -> bool:
    """Deliver a bus's messages until ``predicate()`` holds or ``timeout_s`` passes."""
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        bus.spin(timeout=0.05)
    return predicate()


def stop_process(proc: subprocess.Popen) -> int:
    """The launcher's SIGTERM-then-SIGKILL stop; the exit code."""
    from services.launcher import stop_process as stop

    stop(proc)
    return proc.returncode


@pytest.fixture
def router():
    """(endpoint, prefix, env) of a fresh embedded router on a free loopback port."""
    from services.launcher import free_port
    from services.zenoh_bus import open_router

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = open_router(endpoint)
    prefix = unique_prefix()
    env = {k: v for k, v in os.environ.items() if not k.startswith("ZENOH_")}
    env.update(ZENOH_CONNECT=endpoint, FLATNAV_PREFIX=prefix)
    try:
        yield endpoint, prefix, env
    finally:
        session.close()


@pytest.fixture
def bus_factory(router):
    """Open ZenohBus clients of the test's router; all closed at teardown."""
    from services.zenoh_bus import ZenohBus, ZenohSettings, open_session

    _, prefix, env = router
    buses = []

    def make(name: str = "test", direct: bool = False):
        bus = ZenohBus(open_session(ZenohSettings.from_env(env)), prefix, name, direct=direct)
        buses.append(bus)
        return bus

    try:
        yield make
    finally:
        for bus in buses:
            bus.close()


@pytest.fixture
def spawn():
    """Start processes; each is stopped by pid at teardown."""
    procs: list[subprocess.Popen] = []

    def start(args: list[str], env: dict[str, str], **kw) -> subprocess.Popen:
        proc = subprocess.Popen(args, env=env, cwd=ROOT, stdin=subprocess.DEVNULL, **kw)
        procs.append(proc)
        return proc

    try:
        yield start
    finally:
        for proc in procs:
            stop_process(proc)


def service_argv(name: str, *extra: str) -> list[str]:
    return [sys.executable, "-m", f"services.{name}", *extra]


def flatnav_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "flatnav.cli", *args]
