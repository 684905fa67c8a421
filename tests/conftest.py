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


def hover_state(t: float, z: float = 15.0):
    """A ``sim/state`` message at rest at altitude ``z``."""
    from flatnav.state import VehicleState

    return VehicleState.at_rest(t, 0.0, 0.0, z)


def spin_until(bus, predicate, timeout_s: float = 10.0) -> bool:
    """Deliver a bus's messages until ``predicate()`` holds or ``timeout_s`` passes."""
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        bus.spin(timeout=0.05)
    return predicate()


def stop_process(proc: subprocess.Popen) -> int:
    """SIGTERM, then SIGKILL (services/processes.py); the exit code."""
    from services.processes import stop_process as stop

    return stop(proc)


@pytest.fixture
def harness():
    """A fresh embedded router on a free loopback port with a watching session, and the
    processes spawned on it (services/processes.py); all stopped at teardown."""
    from services.processes import Harness, clean_env

    prefix = unique_prefix()
    env = clean_env(os.environ)
    env["FLATNAV_PREFIX"] = prefix
    h = Harness(env, prefix, "test")
    try:
        yield h
    finally:
        h.close()


@pytest.fixture
def router(harness):
    """(endpoint, prefix, env) of the test's router."""
    return harness.endpoint, harness.bus.prefix, harness.env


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
    return [sys.executable, "-m", "flatnav_app.cli", *args]
