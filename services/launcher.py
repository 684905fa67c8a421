"""``flatnav run``: the embedded router and every service as its own process on Zenoh.

1. A router-mode zenoh session on ``tcp/127.0.0.1:<free port>`` (multicast
   off), unless ``ZENOH_CONNECT`` or ``ZENOH_CONFIG`` names another router.
2. ``python -m services.<name>`` for sim, vision, planner, control, recorder,
   each in its own session group, killed with SIGTERM if the launcher dies.
3. Wait for their liveliness tokens (``STARTUP_TIMEOUT_S``); the sim starts
   by itself once it sees the others.
4. Watch: progress from ``sim/target_truth`` (15 Hz, small: the launcher
   does not take the control-rate traffic), the end from ``mission/status``.
   Nothing new from the sim for ``LOCKSTEP_TIMEOUT_S`` is an error naming the
   last time reached. A service that exits unexpectedly is restarted (at most
   ``MAX_RESTARTS`` times each); a restarted recorder writes the next part.
5. Stop on every path (done, error, Ctrl-C, SIGTERM): the flight services
   first, then the recorder (it drains and finishes the file), SIGKILL after
   ``STOP_TIMEOUT_S``; the router last.
"""

from __future__ import annotations

import ctypes
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

from flatnav.config import Config
from flatnav.messages import DEFAULT_PREFIX, MISSION_STATUS, SERVICES, SIM_TARGET_TRUTH
from flatnav.metrics import compute_metrics
from services.inproc import Progress
from services.mcap_log import load_messages
from services.sim.node import ABORT_HOVER_S
from services.zenoh_bus import ZenohBus, ZenohSettings, open_router, open_session

log = logging.getLogger("flatnav.launcher")

STARTUP_TIMEOUT_S = 60.0    # all services alive (imports, sessions) on a busy machine
LOCKSTEP_TIMEOUT_S = 20.0   # nothing new from the sim for this long in lockstep: stalled
REALTIME_TIMEOUT_S = 5.0    # the same in real time (the sim steps by itself)
STOP_TIMEOUT_S = 10.0       # SIGTERM to exit, then SIGKILL
MAX_RESTARTS = 3
WATCH_S = 0.1               # launcher loop period
FLIGHT_SERVICES = tuple(s for s in SERVICES if s != "recorder")


class LaunchError(RuntimeError):
    """The mission could not be flown over Zenoh (startup, stall, crash)."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop_process(proc: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL after ``STOP_TIMEOUT_S``; returns once the process is gone."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _die_with_parent() -> None:
    """preexec: SIGTERM this child when the launcher dies, even by SIGKILL (Linux)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


@dataclass
class Child:
    name: str
    argv: list[str]
    proc: subprocess.Popen | None = None
    restarts: int = 0


class Launcher:
    def __init__(self, cfg: Config, scenario: str, out: Path, realtime: bool,
                 env: dict[str, str], prefix: str | None = None, progress: bool = True):
        self.out, self.realtime, self.progress = out, realtime, progress
        self.frame_period = 1.0 / cfg.camera.rate_hz
        self.prefix = prefix or env.get("FLATNAV_PREFIX") or DEFAULT_PREFIX
        self.env = dict(env)
        self.scenario = scenario
        self.children: dict[str, Child] = {}
        self.router = None
        self.bus: ZenohBus | None = None
        self.recorder_parts: list[Path] = []
        self.phase = {"phase": "climb", "t": 0.0, "detail": ""}
        self.sim_t = -1.0
        self._last_sim_wall = 0.0

    # -- processes ------------------------------------------------------------------
    def _argv(self, name: str) -> list[str]:
        argv = [sys.executable, "-m", f"services.{name}", "--scenario", self.scenario,
                "--prefix", self.prefix]
        if name == "sim":
            argv += ["--mode", "realtime" if self.realtime else "lockstep"]
        if name == "recorder":
            part = self.out / ("flight.mcap" if not self.recorder_parts
                               else f"flight.part{len(self.recorder_parts)}.mcap")
            self.recorder_parts.append(part)
            argv += ["--out", str(part)]
        return argv

    def _spawn(self, name: str) -> None:
        child = self.children.setdefault(name, Child(name, []))
        child.argv = self._argv(name)
        logf = open(self.out / f"{name}.log", "ab")
        try:
            child.proc = subprocess.Popen(child.argv, env=self.env, stdout=logf, stderr=logf,
                                          stdin=subprocess.DEVNULL, start_new_session=True,
                                          preexec_fn=_die_with_parent)
        finally:
            logf.close()

    def _check_children(self) -> None:
        for child in self.children.values():
            code = child.proc.poll()
            if code is None:
                continue
            if child.restarts >= MAX_RESTARTS:
                raise LaunchError(f"{child.name} exited with code {code} and was restarted "
                                  f"{MAX_RESTARTS} times already; see {self.out / child.name}.log")
            child.restarts += 1
            log.warning("%s exited with code %s: restarting it (%d/%d)", child.name, code,
                        child.restarts, MAX_RESTARTS)
            print(f"  {child.name} exited with code {code}: restarted", file=sys.stderr)
            self._spawn(child.name)

    def stop(self) -> None:
        """Flight services, then the recorder; SIGKILL what does not exit in time."""
        for group in (FLIGHT_SERVICES, ("recorder",)):
            procs = [c.proc for n, c in self.children.items() if n in group and c.proc]
            for p in procs:
                if p.poll() is None:
                    p.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + STOP_TIMEOUT_S
            for p in procs:
                try:
                    p.wait(timeout=max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    log.error("pid %d did not stop on SIGTERM: killing it", p.pid)
                    p.kill()
                    p.wait()

    # -- the run --------------------------------------------------------------------
    def _on_truth(self, msg: dict) -> None:
        self.sim_t = msg["t"]
        self._last_sim_wall = time.monotonic()

    def _on_status(self, msg: dict) -> None:
        self.phase = {"phase": msg["phase"], "t": msg["t"], "detail": msg["detail"]}

    def _finished(self) -> bool:
        p = self.phase
        # the sim stops ABORT_HOVER_S after an abort; truth comes once a frame period
        return p["phase"] == "done" or (p["phase"] == "abort" and self.sim_t + self.frame_period
                                        >= p["t"] + ABORT_HOVER_S)

    def _connect(self) -> None:
        settings = ZenohSettings.from_env(self.env)
        if not (settings.connect or settings.config_file):
            endpoint = f"tcp/127.0.0.1:{free_port()}"
            self.router = open_router(endpoint)
            self.env["ZENOH_CONNECT"] = endpoint
            settings = ZenohSettings.from_env(self.env)
        self.bus = ZenohBus(open_session(settings), self.prefix, "launcher")

    def run(self) -> float:
        """Fly the mission; returns the wall time of the flight (start to end)."""
        self.out.mkdir(parents=True, exist_ok=True)
        self._connect()
        alive = self.bus.watch_alive()
        self.bus.subscribe(SIM_TARGET_TRUTH, self._on_truth)
        self.bus.subscribe(MISSION_STATUS, self._on_status)
        for name in SERVICES:
            self._spawn(name)
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while not set(SERVICES) <= alive:
            self._check_children()
            if time.monotonic() > deadline:
                raise LaunchError(f"services not alive after {STARTUP_TIMEOUT_S:g} s: "
                                  f"{', '.join(sorted(set(SERVICES) - alive))}")
            self.bus.spin(timeout=WATCH_S)
        wall0 = self._last_sim_wall = time.monotonic()
        bar = Progress(self.progress)
        stall_s = REALTIME_TIMEOUT_S if self.realtime else LOCKSTEP_TIMEOUT_S
        while not self._finished():
            self.bus.spin(timeout=WATCH_S)
            self._check_children()
            now = time.monotonic()
            if now - self._last_sim_wall > stall_s:
                raise LaunchError(f"nothing new from the sim for {stall_s:g} s: the mission "
                                  f"stalled at t = {self.sim_t:.3f} s in phase "
                                  f"{self.phase['phase']}")
            bar.show(max(self.sim_t, 0.0), self.phase["phase"], now - wall0)
        wall = time.monotonic() - wall0
        bar.show(self.sim_t, self.phase["phase"], wall, force=True)
        return wall

    def close(self) -> None:
        try:
            self.stop()
        finally:
            if self.bus is not None:
                self.bus.close()
            if self.router is not None:
                self.router.close()


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def run_zenoh(cfg: Config, scenario: str, out: Path, realtime: bool = False,
              progress: bool = True, env: dict[str, str] | None = None) -> dict:
    launcher = Launcher(cfg, scenario, out, realtime, dict(os.environ if env is None else env),
                        progress=progress)
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        wall = launcher.run()
    finally:
        launcher.close()
        signal.signal(signal.SIGTERM, previous)
    msgs: dict[str, list[dict]] = defaultdict(list)
    for part in launcher.recorder_parts:   # flight.mcap, then one part per recorder restart
        for key, items in load_messages(part, launcher.prefix).items():
            msgs[key].extend(items)
    metrics = compute_metrics(cfg, msgs, wall)
    metrics["transport"] = "zenoh"
    metrics["mode"] = "realtime" if realtime else "lockstep"
    metrics["restarts"] = {n: c.restarts for n, c in launcher.children.items() if c.restarts}
    metrics["recording_parts"] = [p.name for p in launcher.recorder_parts]
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return metrics
