"""Shared fixtures for the tests over real Zenoh on loopback, and the test tiers.

Every test gets its own router port and key prefix; every process a test
starts is stopped by pid at teardown (SIGTERM, then SIGKILL), even when the
test fails; every session is closed.

Tiers (README): a module joins the ``fast`` tier only by being named in
``FAST_MODULES``; its tests marked ``flight``, ``integration`` or ``bulk`` stay out. A fast
test that starts a process, opens a Zenoh session or flies a mission fails at once,
so a slow test cannot join the tier unnoticed.

``make test`` runs the tests in two passes: everything not ``serial`` two at a time
(pytest-xdist, a module's tests on one worker), then the ``serial`` ones one by one with
nothing beside them. A test is ``serial`` when it is not fast and its module is in
``SERIAL_MODULES`` (real-time flights, watchdogs and rates measured on the wall clock,
pseudo-terminals), or when it is marked so by hand.

Hypothesis runs derandomized (the ``deterministic`` profile) unless ``HYPOTHESIS_PROFILE`` names another: ``fast`` (what
``make test-fast`` loads) draws 10 examples a test instead of 100, ``explore`` random ones.
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from hypothesis import settings

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "tests" / "fixtures"
_counter = itertools.count()

# A session started in the background without job control (`nohup make test &`) inherits
# SIGINT ignored, and so would every process it starts: the Ctrl-C tests' flights and
# sweeps would never see their Ctrl-C. The tests run as from a terminal.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# The pure core, codecs and protocols: no process, no Zenoh, no flight.
FAST_MODULES = frozenset({
    "test_bench_tools", "test_camera", "test_card", "test_compose_secrets", "test_config",
    "test_control", "test_decoders", "test_deploy_files", "test_dynamics", "test_encoding",
    "test_estimate_gains", "test_estimator", "test_estimator_jacobians", "test_flatness_eq29",
    "test_follow",
    "test_ground_vision", "test_hil", "test_image_path", "test_jet", "test_layering",
    "test_link_faults", "test_lockstep", "test_log_writer", "test_mcap_log", "test_metrics_range", "test_mission",
    "test_nodes",
    "test_planner", "test_play", "test_prerequisites", "test_radio", "test_radio_endpoint",
    "test_radio_link", "test_render", "test_signing", "test_sim_endpoints",
    "test_second_try", "test_simulation", "test_speed_equivalence", "test_stop_request",
    "test_tear_check",
    "test_time_base",
    "test_tracker", "test_virtual_robot", "test_vision", "test_vision_climb", "test_vision_evidence",
    "test_vision_local",
})

# Their tests that are not fast run alone (the second pass of ``make test``).
# Lockstep flights over namespaces or Docker (test_hosts, test_sweep_hosts, test_docker)
# and the launcher's grace periods (seconds of margin) run in the first pass.
SERIAL_MODULES = frozenset({
    "test_access", "test_bench_scale", "test_camera_service", "test_card", "test_deploy_files",
    "test_estimator_loop", "test_faults_realtime", "test_foxglove", "test_hil", "test_nodes",
    "test_phantom", "test_play", "test_prerequisites", "test_radio", "test_radio_endpoint",
    "test_radio_link", "test_recorder", "test_router_service", "test_signing",
    "test_sim_endpoints", "test_vision", "test_zenoh",
})

# Derandomized: a failing example is the same on every run and every machine, and the
# example database stays off so an earlier run cannot change what this one draws.
settings.register_profile("deterministic", derandomize=True, database=None)
settings.register_profile("fast", settings.get_profile("deterministic"), max_examples=10)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))


def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.module.__name__.rpartition(".")[2]
        if (module in FAST_MODULES
                and not any(item.get_closest_marker(m) for m in ("flight", "integration", "bulk"))):
            item.add_marker(pytest.mark.fast)
        elif module in SERIAL_MODULES:
            item.add_marker(pytest.mark.serial)


class NotInFastTier(AssertionError):
    pass


def _refuse(what: str):
    def refuse(*args, **kwargs):
        raise NotInFastTier(f"a fast-tier test {what}: mark it @pytest.mark.flight "
                            "(or move it out of FAST_MODULES in tests/conftest.py)")
    return refuse


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """In the fast tier, starting a process, opening a Zenoh session or flying a mission
    raises ``NotInFastTier``, in the test's fixtures too (a module-scoped flight is set up
    inside its first test's protocol)."""
    if item.get_closest_marker("fast") is None:
        yield
        return
    import zenoh
    import services.inproc

    patch = pytest.MonkeyPatch()
    patch.setattr(subprocess.Popen, "_execute_child", _refuse("starts a process"))
    patch.setattr(os, "fork", _refuse("forks"))
    patch.setattr(zenoh, "open", _refuse("opens a Zenoh session"))
    original = services.inproc.run_inproc
    for module in list(sys.modules.values()):
        if getattr(module, "run_inproc", None) is original:
            patch.setattr(module, "run_inproc", _refuse("flies a mission"))
    try:
        yield
    finally:
        patch.undo()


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


def wait_matched(bus, *topics, timeout_s: float = 10.0) -> bool:
    """Until zenoh reports, for ``bus``'s session, a subscriber matching each of ``topics``
    (the publisher's matching status, which the router keeps): the event a fixed sleep
    "for the subscription to reach the router" only hoped had happened."""
    pubs = [bus._session.declare_publisher(t.full_key(bus.prefix)) for t in topics]
    try:
        return wait_until(lambda: all(p.matching_status.matching for p in pubs), timeout_s,
                          0.005)
    finally:
        for p in pubs:
            p.undeclare()


class Fault:
    """The fault tests' one way in: a ``run_zenoh(..., on_progress=...)`` callback
    (services/launcher.py) that, at the first progress time at or after each of ``at_s``,
    once ``launcher.process(service)`` is up (a service coming back from the last fault
    gets it at a later message), sends it ``sig``, or calls ``action(launcher, proc, t)``
    instead. ``service`` None: ``action(launcher, None, t)`` at each time. ``fired``: the
    (time, mission phase) of each."""

    def __init__(self, service: str | None, *at_s: float, sig: int = signal.SIGKILL,
                 action=None):
        self.service, self.sig, self.action = service, sig, action
        self.pending = sorted(at_s)
        self.fired: list[tuple[float, str]] = []

    def __call__(self, launcher, t: float) -> None:
        if not self.pending or t < self.pending[0]:
            return
        proc = None if self.service is None else launcher.process(self.service)
        if self.service is not None and proc is None:
            return
        self.pending.pop(0)
        self.fired.append((t, launcher.phase.phase))
        if self.action is not None:
            self.action(launcher, proc, t)
        else:
            proc.send_signal(self.sig)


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
    """Node ``name`` of the manifest as the launcher runs it (its entry point: ``python -m
    services.node NAME``, or its own module), or ``python -m services.<name>`` for what is
    no node (the standalone router)."""
    from services.manifest import load_manifest

    manifest = load_manifest(everything=True)
    entry = manifest.entry_point(name) if name in manifest.nodes else [f"services.{name}"]
    return [sys.executable, "-m", *entry, *extra]


def flatnav_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "flatnav_app.cli", *args]


def fly_over_zenoh(scenario: str, out: Path, timeout_s: float) -> tuple[str, str]:
    """``flatnav run --scenario SCENARIO`` (lockstep, over Zenoh) under a prefix of its own,
    every process left under it killed after; (its prefix, its stderr). Fails on its exit."""
    prefix = unique_prefix()
    env = {k: v for k, v in os.environ.items() if not k.startswith("ZENOH_")}
    env["FLATNAV_PREFIX"] = prefix
    try:
        proc = subprocess.run(flatnav_argv("run", "--scenario", scenario, "--out", str(out),
                                           "--quiet", "--no-report"),
                              env=env, capture_output=True, text=True, timeout=timeout_s)
    finally:
        for pid in processes_with(prefix):
            os.kill(pid, signal.SIGKILL)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return prefix, proc.stderr
