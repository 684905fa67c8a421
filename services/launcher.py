"""``flatnav run``: every node of the manifest as its own process on Zenoh.

1. A :class:`services.processes.Harness`: the router of ``ZENOH_CONNECT`` /
   ``ZENOH_CONFIG``, or ``python -m services.router`` on ``tcp/127.0.0.1:<free port>``
   (restarted on the same port if it dies: every session reconnects by itself, and
   the lockstep sim sends again what its barrier waits on), with access control on:
   fresh credentials for this run, each service its own user and the rights its
   manifest entry needs (services/access.py); the launcher itself only watches.
2. ``python -m services.<name>`` for every node of the manifest
   (services/dataflow.yml), with its args; the leader's ``--mode`` is
   ``realtime`` or ``lockstep``, the recorder's ``--out`` the next part.
3. Wait for their liveliness tokens; the leader (the sim) starts by itself
   once it sees the others. With a ``gate`` (node, wait), that node is spawned only once
   the others are alive and ``wait()`` has returned: flights sharing one router start
   together (services/bench_scale.py holds back each flight's control, a quick start).
4. Watch: progress from ``sim/target_truth`` (15 Hz, small: the launcher
   does not take the control-rate traffic), the end from ``mission/status``.
   Nothing new from the sim for ``LOCKSTEP_TIMEOUT_S`` is an error naming the
   last time reached. A node that exits unexpectedly is restarted up to its
   manifest ``restart`` count; a restarted recorder writes the next part.
With ``--endpoint hil`` the manifest's ``hil`` profile flies: the radio and the card
emulator join, linked by a real pseudo-terminal pair the launcher opens (the card reads
the master side, handed over as ``--port fd:N``; the radio writes to the slave device),
and the sim takes its thrusts from ``card/output`` in real time.

With ``--endpoint radio`` (the real Phantom) the ``hardware`` profile flies, without a
simulator: nothing is lockstep, everything runs on wall time. The camera (on ``camera``,
the video source) is the flight's clock, so it starts last, once every other node is
alive: its first frame is t = 0, and the estimator's ticks start from it
(services/estimator/node.py). The radio writes to ``port``. Progress comes from
``state/estimate`` (nothing new for ``REALTIME_TIMEOUT_S``: stalled); the flight ends when
the mission is done or aborted, when the camera exits 0 (the end of a video file), or on
Ctrl-C / SIGTERM (``ended_by`` in the metrics says which). Then the vehicle is put in
failsafe before anything else stops: control first, then the radio once it sends failsafe
frames (its watchdog: no command for ``radio.command_timeout_s``; level and descend),
within ``FAILSAFE_WAIT_S``; the card goes neutral by itself after ``radio.card_timeout_s``.

5. Stop on every path (done, error, Ctrl-C, SIGTERM): by the manifest's stop
   groups (the flight nodes, then the recorder, which drains and finishes the
   file), SIGKILL after ``STOP_TIMEOUT_S``; the router last.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time
import tty
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from flatnav.config import Config
from flatnav.messages import (DEFAULT_PREFIX, MISSION_STATUS, RADIO_STATUS, SIM_TARGET_TRUTH,
                              STATE_ESTIMATE, MissionStatus, RadioStatus)
from flatnav.metrics import compute_metrics
from services.access import LAUNCHER_USER, launcher_role
from services.inproc import Progress
from services.manifest import Manifest, arg_flags, load_manifest
from services.mcap_log import load_messages, read_log
from services.processes import STOP_TIMEOUT_S, Harness, StartupError, service_argv, stop_all
from services.mission_end import mission_over

log = logging.getLogger("flatnav.launcher")

LOCKSTEP_TIMEOUT_S = 20.0   # nothing new from the sim for this long in lockstep: stalled
REALTIME_TIMEOUT_S = 5.0    # the same in real time (the sim steps by itself)
FAILSAFE_WAIT_S = 2.0       # radio endpoint, at the end: longest wait for failsafe frames
WATCH_S = 0.1               # launcher loop period
RECORDER = "recorder"
ROUTER_RESTARTS = 3         # the router process (started here unless ZENOH_* names one)
PROFILES = {"sim": None, "hil": "hil", "radio": "hardware"}   # endpoint -> manifest profile
LIVE_PROFILE = "live"       # the Foxglove live view (flatnav run --live)
CAMERA, RADIO, CONTROL = "camera", "radio", "control"


def flight_profile(endpoint: str, live: bool = False) -> str | None:
    """The manifest profile(s) of a flight: its endpoint's, and ``live`` for the live view."""
    chosen = [p for p in (PROFILES[endpoint], LIVE_PROFILE if live else None) if p]
    return ",".join(chosen) or None


class LaunchError(RuntimeError):
    """The mission could not be flown over Zenoh (startup, stall, crash)."""


@dataclass
class Child:
    name: str
    proc: subprocess.Popen | None = None
    restarts: int = 0


class SerialPair:
    """A pseudo-terminal pair, raw: the link between the radio and the card emulator."""

    def __init__(self):
        self.master, self.slave = os.openpty()
        for fd in (self.master, self.slave):
            tty.setraw(fd)
        self.device = os.ttyname(self.slave)   # kept open here, so the master never sees EIO

    def close(self) -> None:
        for fd in (self.master, self.slave):
            os.close(fd)


class Launcher:
    def __init__(self, cfg: Config, scenario: str, out: Path, realtime: bool,
                 env: dict[str, str], manifest: Manifest | None = None,
                 prefix: str | None = None, progress: bool = True, endpoint: str = "sim",
                 live_port: int | None = None, port: str | None = None,
                 camera: str | None = None,
                 gate: tuple[str, Callable[[], None]] | None = None):
        """``port``, ``camera``: the radio endpoint's serial port and video source; ``gate``:
        (node, wait) spawns that node only once the others are alive and ``wait()`` returned
        (flatnav bench's vehicles start together)."""
        self.endpoint = endpoint
        self.gate = gate
        self.hardware = endpoint == "radio"
        self.devices = {RADIO: {"port": port}, CAMERA: {"source": camera}} if self.hardware else {}
        self.failsafe_s = cfg.radio.command_timeout_s
        self.ended_by = ""
        self.radio_failsafe = False
        self.profile = flight_profile(endpoint, live=live_port is not None)
        self.live_port = live_port
        self.out, self.progress = out, progress
        # a serial link runs on wall time; the real Phantom has nothing else
        self.realtime = realtime or endpoint in ("hil", "radio")
        self.manifest = manifest or load_manifest(env.get("FLATNAV_MANIFEST"), self.profile)
        self.serial: SerialPair | None = None
        self.frame_period = 1.0 / cfg.camera.rate_hz
        self.prefix = prefix or env.get("FLATNAV_PREFIX") or DEFAULT_PREFIX
        self.env = dict(env)
        if self.manifest.path is not None:
            self.env["FLATNAV_MANIFEST"] = str(self.manifest.path)
        self.scenario = scenario
        self.children: dict[str, Child] = {}
        self.harness: Harness | None = None
        self.recorder_parts: list[Path] = []
        self.phase = MissionStatus(t=0.0, phase="climb", detail="")
        self.sim_t = -1.0
        self._last_sim_wall = 0.0
        self.router_restarts = 0

    # -- processes ------------------------------------------------------------------
    def _argv(self, name: str) -> list[str]:
        args = dict(self.manifest.nodes[name].args)
        if name == self.manifest.leader and "mode" in args:
            args["mode"] = "realtime" if self.realtime else "lockstep"
        if name == RECORDER:
            part = self.out / ("flight.mcap" if not self.recorder_parts
                               else f"flight.part{len(self.recorder_parts)}.mcap")
            self.recorder_parts.append(part)
            args["out"] = str(part)
        if name == "foxglove" and self.live_port is not None:
            args["port"] = self.live_port
        args.update({k: v for k, v in self.devices.get(name, {}).items() if v})
        if self.serial is not None and name in ("radio", "card"):
            args["port"] = (self.serial.device if name == "radio"
                            else f"fd:{self.serial.master}")
        argv = service_argv(self.manifest.module(name), "--scenario", self.scenario,
                            "--prefix", self.prefix)
        if self.profile:
            argv += ["--profile", self.profile]
        return argv + arg_flags(args)

    def _spawn(self, name: str) -> None:
        child = self.children.setdefault(name, Child(name))
        fds = (self.serial.master,) if self.serial is not None and name == "card" else ()
        child.proc = self.harness.spawn(self._argv(name), self.out / f"{name}.log",
                                        user=name, pass_fds=fds)

    def _check_router(self) -> None:
        proc = self.harness.router_proc
        if proc is None or proc.poll() is None:
            return
        if self.router_restarts >= ROUTER_RESTARTS:
            raise LaunchError(f"the router exited with code {proc.returncode} and was restarted "
                              f"{ROUTER_RESTARTS} times already; see {self.out}/router.log")
        self.router_restarts += 1
        log.warning("the router exited with code %s: restarting it (%d/%d)", proc.returncode,
                    self.router_restarts, ROUTER_RESTARTS)
        print(f"  router exited with code {proc.returncode}: restarted", file=sys.stderr)
        try:
            self.harness.restart_router()
        except StartupError as exc:
            raise LaunchError(str(exc)) from None

    def _check_children(self) -> None:
        self._check_router()
        for child in self.children.values():
            code = child.proc.poll()
            if code is None or code == 0 and self.hardware and child.name == CAMERA:
                continue   # the camera at the end of its video file: the flight ends
            limit = self.manifest.nodes[child.name].restart
            if child.restarts >= limit:
                raise LaunchError(f"{child.name} exited with code {code} and was restarted "
                                  f"{limit} times already; see {self.out / child.name}.log")
            child.restarts += 1
            log.warning("%s exited with code %s: restarting it (%d/%d)", child.name, code,
                        child.restarts, limit)
            print(f"  {child.name} exited with code {code}: restarted", file=sys.stderr)
            self._spawn(child.name)

    def _stop(self, names) -> None:
        stop_all([c.proc for n, c in self.children.items() if n in names and c.proc],
                 STOP_TIMEOUT_S,
                 lambda p: log.error("pid %d did not stop on SIGTERM: killing it", p.pid))

    def stop(self) -> None:
        """By the manifest's stop groups; SIGKILL what does not exit in time. The radio
        endpoint first puts the vehicle in failsafe (:meth:`_failsafe`)."""
        if self.hardware and self.harness is not None and RADIO in self.children:
            self._failsafe()
        for group in self.manifest.stop_groups():
            self._stop(group)

    def _failsafe(self) -> None:
        """Control stops; the radio, left alone, sends failsafe frames once no command came
        for ``radio.command_timeout_s``: wait for its status saying so, then stop it."""
        self._stop([CONTROL])
        deadline = time.monotonic() + self.failsafe_s + FAILSAFE_WAIT_S
        self.radio_failsafe = False
        while not self.radio_failsafe and time.monotonic() < deadline \
                and self.children[RADIO].proc.poll() is None:
            self.harness.bus.spin(timeout=WATCH_S)
        if self.radio_failsafe:
            log.info("the radio sends failsafe frames: stopping it")
        else:
            log.warning("the radio did not report failsafe frames within %g s",
                        self.failsafe_s + FAILSAFE_WAIT_S)
        self._stop([RADIO])

    # -- the run --------------------------------------------------------------------
    def _on_truth(self, msg) -> None:
        self.sim_t = msg.t
        self._last_sim_wall = time.monotonic()

    def _on_status(self, msg: MissionStatus) -> None:
        self.phase = msg

    def _on_radio(self, msg: RadioStatus) -> None:
        self.radio_failsafe = msg.failsafe

    def _finished(self) -> bool:
        if not self.hardware:
            return mission_over(self.phase, self.sim_t, self.frame_period)
        if self.phase.phase in ("done", "abort"):
            self.ended_by = f"mission {self.phase.phase}"
        camera = self.children[CAMERA].proc
        if not self.ended_by and camera.poll() == 0:
            self.ended_by = "the video source ended"
            log.info("the camera's source %s ended: stopping the flight", self.devices[CAMERA])
            print("  the video source ended: failsafe and stop", file=sys.stderr)
        return bool(self.ended_by)

    def run(self) -> float:
        """Fly the mission; returns the wall time of the flight (start to end)."""
        self.out.mkdir(parents=True, exist_ok=True)
        if self.endpoint == "hil":
            self.serial = SerialPair()
        self.harness = Harness(self.env, self.prefix, LAUNCHER_USER, self.out / "router.log",
                               router_process=True, role=launcher_role(self.manifest))
        bus = self.harness.bus
        bus.subscribe(STATE_ESTIMATE if self.hardware else SIM_TARGET_TRUTH, self._on_truth)
        bus.subscribe(MISSION_STATUS, self._on_status)
        if self.hardware:
            bus.subscribe(RADIO_STATUS, self._on_radio)
        # the radio endpoint's clock, the camera, starts once the others are alive
        held, wait = (CAMERA, None) if self.hardware else (self.gate or (None, None))
        first = [n for n in self.manifest.names if n != held]
        for name in first:
            self._spawn(name)
        try:
            self.harness.wait_alive(first, check=self._check_children)
            if held is not None:
                if wait is not None:
                    wait()
                self._spawn(held)
                self.harness.wait_alive(self.manifest.names, check=self._check_children)
        except StartupError as exc:
            raise LaunchError(str(exc)) from None
        wall0 = self._last_sim_wall = time.monotonic()
        bar = Progress(self.progress)
        stall_s = REALTIME_TIMEOUT_S if self.realtime else LOCKSTEP_TIMEOUT_S
        source = "the estimator" if self.hardware else "the sim"
        try:
            while not self._finished():
                bus.spin(timeout=WATCH_S)
                self._check_children()
                now = time.monotonic()
                if now - self._last_sim_wall > stall_s:
                    raise LaunchError(f"nothing new from {source} for {stall_s:g} s: the "
                                      f"mission stalled at t = {self.sim_t:.3f} s in phase "
                                      f"{self.phase.phase}")
                bar.show(max(self.sim_t, 0.0), self.phase.phase, now - wall0)
        except KeyboardInterrupt:
            if not self.hardware:
                raise
            self.ended_by = "interrupted (Ctrl-C or SIGTERM)"
            print(f"  {self.ended_by}: failsafe and stop", file=sys.stderr)
        wall = time.monotonic() - wall0
        bar.show(max(self.sim_t, 0.0), self.phase.phase, wall, force=True)
        return wall

    def close(self) -> None:
        try:
            self.stop()
        finally:
            if self.harness is not None:
                self.harness.close()
            if self.serial is not None:
                self.serial.close()


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def run_zenoh(cfg: Config, scenario: str, out: Path, realtime: bool = False,
              progress: bool = True, env: dict[str, str] | None = None,
              manifest: Manifest | None = None, endpoint: str = "sim",
              live_port: int | None = None, port: str | None = None,
              camera: str | None = None) -> dict:
    """``live_port``: also serve the Foxglove live view there (services/foxglove);
    ``port``, ``camera``: the radio endpoint's serial port and video source."""
    launcher = Launcher(cfg, scenario, out, realtime, dict(os.environ if env is None else env),
                        manifest=manifest, progress=progress, endpoint=endpoint,
                        live_port=live_port, port=port, camera=camera)
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        wall = launcher.run()
    finally:
        launcher.close()
        signal.signal(signal.SIGTERM, previous)
    msgs: dict[str, list] = defaultdict(list)
    for part in launcher.recorder_parts:   # flight.mcap, then one part per recorder restart
        for key, items in load_messages(part, launcher.prefix).items():
            msgs[key].extend(items)
    metrics = compute_metrics(cfg, msgs, wall)
    # the end as the launcher saw it on the bus (a recording may stop early: a full disk)
    metrics["phase"], metrics["phase_detail"] = launcher.phase.phase, launcher.phase.detail
    metrics["recording_truncated"] = [p.name for p in launcher.recorder_parts
                                      if read_log(p).truncated]
    metrics["transport"] = "zenoh"
    metrics["mode"] = "realtime" if launcher.realtime else "lockstep"
    metrics["endpoint"] = endpoint
    if launcher.hardware:
        metrics["ended_by"] = launcher.ended_by
    metrics["restarts"] = {n: c.restarts for n, c in launcher.children.items() if c.restarts}
    if launcher.router_restarts:
        metrics["restarts"]["router"] = launcher.router_restarts
    metrics["recording_parts"] = [p.name for p in launcher.recorder_parts]
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return metrics
