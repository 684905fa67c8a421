"""``flatnav run``: every node of the manifest as its own process on Zenoh.

No node is known here by its name: each one's part in the flight is a field of its
manifest entry (services/dataflow.yml; in brackets below).

1. A :class:`services.processes.Harness`: the router of ``ZENOH_CONNECT`` /
   ``ZENOH_CONFIG``, or ``python -m services.router`` on ``tcp/127.0.0.1:<free port>``
   (restarted on the same port if it dies: every session reconnects by itself, and
   the lockstep sim sends again what its barrier waits on), with access control on:
   fresh credentials for this run, each service its own user and the rights its
   manifest entry needs (services/access.py); the launcher itself only watches.
2. ``python -m services.node NAME`` (services/node.py; or the node's own ``module``) for
   every node of the endpoint's selection, with its args; the leader's ``--mode`` is
   ``realtime`` or ``lockstep``, a recorder's file [``records``] the next part, the ``flatnav run`` options a node takes [``run_args``].
3. Wait for their liveliness tokens; the leader (the sim) starts by itself
   once it sees the others. With a ``gate`` (node, wait), that node is spawned only once
   the others are alive and ``wait()`` has returned: flights sharing one router start
   together (services/bench/scale.py holds back each flight's control, a quick start).
4. Watch: progress from the clock's topic [``clock.progress``: ``sim/target_truth``, 15 Hz,
   small: the launcher does not take the control-rate traffic], the end from
   ``mission/status``. Nothing new for ``LOCKSTEP_TIMEOUT_S`` is an error naming the
   last time reached. A node that exits unexpectedly is restarted up to its
   manifest ``restart`` count; a restarted recorder writes the next part.
With ``--endpoint hil`` the manifest's ``hil`` profile flies: the radio and the card
emulator join, linked by a real pseudo-terminal pair the launcher opens [``pty``] (the card
reads the master side, handed over as ``--port fd:N``; the radio writes to the slave
device), and the sim takes its thrusts from ``card/output`` in real time.

With ``--endpoint radio`` (the real Phantom) the ``hardware`` profile flies, without a
simulator: nothing is lockstep, everything runs on wall time [``wall_time``]. The camera
is the flight's clock [``clock.wall``], so it starts last, once every other node is
alive: its first frame is t = 0, and the estimator's ticks start from it
(services/estimator/node.py). Progress comes from ``state/estimate`` (nothing new for
``REALTIME_TIMEOUT_S``: stalled); the flight ends when the mission is done or aborted,
when the clock exits 0 (the end of a video file), or on Ctrl-C / SIGTERM (``ended_by`` in
the metrics says which). Then the vehicle is put in failsafe before anything else stops:
the nodes commanding the actuator [``actuator``: the radio] first (control), then the
actuator once its status says it sends failsafe frames (its watchdog: no command for
``radio.command_timeout_s``; level and descend), within ``FAILSAFE_WAIT_S``; the card
goes neutral by itself after ``radio.card_timeout_s``.

5. Stop on every path (done, error, Ctrl-C, SIGTERM): by the manifest's stop
   groups [``stop``] (the flight nodes, then the recorder, which drains and finishes the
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
from flatnav.messages import BY_KEY, DEFAULT_PREFIX, MISSION_STATUS, MissionStatus
from services.access import LAUNCHER_USER, launcher_role
from services.follow import Follower, Stalled
from services.manifest import Manifest, arg_flags, load_flight
from services.mcap_log import load_messages, read_log, recorded_missed
from services.processes import STOP_TIMEOUT_S, Harness, StartupError, service_argv, stop_all

log = logging.getLogger("flatnav.launcher")

LOCKSTEP_TIMEOUT_S = 20.0   # nothing new from the sim for this long in lockstep: stalled
REALTIME_TIMEOUT_S = 5.0    # the same in real time (the sim steps by itself)
FAILSAFE_WAIT_S = 2.0       # radio endpoint, at the end: longest wait for failsafe frames
WATCH_S = 0.1               # launcher loop period
ROUTER_RESTARTS = 3         # the router process (started here unless ZENOH_* names one)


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
                 prefix: str | None = None, progress: bool = True, endpoint: str | None = None,
                 live_port: int | None = None, port: str | None = None,
                 camera: str | None = None,
                 gate: tuple[str, Callable[[], None]] | None = None,
                 on_progress: Callable[["Launcher", float], None] | None = None):
        """``endpoint``: one of the manifest's (None: its default); ``live_port``, ``port``,
        ``camera``: the ``flatnav run`` options a node's ``run_args`` name (the live view's
        port, the radio endpoint's serial port and video source); ``gate``: (node, wait)
        spawns that node only once the others are alive and ``wait()`` returned (flatnav
        bench's vehicles start together); ``on_progress(launcher, t)``: called at each of
        the clock's progress messages, t its time (faults injected from outside: a signal
        to :meth:`process`, as a user's kill would). Every node's part in the flight comes from its
        manifest entry (services/dataflow.yml): the clock, the actuator, the recorders, the
        pseudo-terminal's ends."""
        live = live_port is not None
        self.manifest = manifest or load_flight(env.get("FLATNAV_MANIFEST"), endpoint, live)
        self.endpoint = endpoint or self.manifest.default_endpoint
        self.profile = self.manifest.flight_profile(self.endpoint, live)
        self.gate = gate
        self.on_progress = on_progress
        self.options = {"port": port, "camera": camera, "live": live_port}
        self.clock = self.manifest.clock
        clock = self.manifest.nodes[self.clock].clock
        # wall time without a simulator: the clock starts last, the actuator fails safe
        self.wall_clock = clock.wall
        self.progress_topic = BY_KEY[clock.progress]
        self.actuator = self.manifest.actuator
        self.failsafe_s = cfg.radio.command_timeout_s
        self.ended_by = ""
        self.actuator_failsafe = False
        self.out = out
        # a serial link runs on wall time; the real Phantom has nothing else
        self.realtime = realtime or self.manifest.endpoints[self.endpoint].wall_time
        self.serial: SerialPair | None = None
        self.follow = Follower(
            cfg, progress, REALTIME_TIMEOUT_S if self.realtime else LOCKSTEP_TIMEOUT_S,
            "the " + self.manifest.publishers(self.progress_topic.key)[0])
        self.prefix = prefix or env.get("FLATNAV_PREFIX") or DEFAULT_PREFIX
        self.env = dict(env)
        if self.manifest.path is not None:
            self.env["FLATNAV_MANIFEST"] = str(self.manifest.path)
        self.scenario = scenario
        self.children: dict[str, Child] = {}
        self.harness: Harness | None = None
        self.parts: dict[str, list[Path]] = {n: [] for n in self.manifest.recorders}
        self.router_restarts = 0

    @property
    def phase(self) -> MissionStatus:
        return self.follow.status

    @property
    def sim_t(self) -> float:
        """The clock's time (s): its progress topic's last message."""
        return self.follow.sim_t

    @property
    def recorder_parts(self) -> list[Path]:
        """The flight's recording: flight.mcap, then a part per restart of its recorder."""
        return self.parts[self.manifest.recorders[0]] if self.parts else []

    # -- processes ------------------------------------------------------------------
    def _argv(self, name: str) -> list[str]:
        e = self.manifest.nodes[name]
        args = dict(e.args)
        if "mode" in args:   # the leader, and the members that act on the flight's mode
            args["mode"] = "realtime" if self.realtime else "lockstep"
        if e.records:
            parts = self.parts[name]
            stem = "flight" if name == self.manifest.recorders[0] else name
            part = self.out / (f"{stem}.mcap" if not parts else f"{stem}.part{len(parts)}.mcap")
            parts.append(part)
            args[e.records] = str(part)
        args.update({arg: self.options[opt] for arg, opt in e.run_args.items()
                     if self.options.get(opt) is not None and self.options[opt] != ""})
        if self.serial is not None:
            args.update({arg: self.serial.device if end == "device" else f"fd:{self.serial.master}"
                         for arg, end in e.pty.items()})
        argv = service_argv(*self.manifest.entry_point(name), "--scenario", self.scenario,
                            "--prefix", self.prefix)
        if self.profile:
            argv += ["--profile", self.profile]
        return argv + arg_flags(args)

    def _spawn(self, name: str) -> None:
        child = self.children.setdefault(name, Child(name))
        takes_fd = "fd" in self.manifest.nodes[name].pty.values()
        fds = (self.serial.master,) if self.serial is not None and takes_fd else ()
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
            if code is None or code == 0 and self.wall_clock and child.name == self.clock:
                continue   # the clock at the end of its source (a video file): the flight ends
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
        """By the manifest's stop groups; SIGKILL what does not exit in time. A wall-clock
        flight first puts the vehicle in failsafe (:meth:`_failsafe`)."""
        if self.wall_clock and self.harness is not None and self.actuator in self.children:
            self._failsafe()
        for group in self.manifest.stop_groups():
            self._stop(group)

    def _failsafe(self) -> None:
        """The nodes commanding the actuator (control) stop; the actuator (the radio), left
        alone, sends failsafe frames once no command came for ``radio.command_timeout_s``:
        wait for its status saying so, then stop it."""
        self._stop(self.manifest.commanders(self.actuator))
        deadline = time.monotonic() + self.failsafe_s + FAILSAFE_WAIT_S
        self.actuator_failsafe = False
        while not self.actuator_failsafe and time.monotonic() < deadline \
                and self.children[self.actuator].proc.poll() is None:
            self.harness.bus.spin(timeout=WATCH_S)
        if self.actuator_failsafe:
            log.info("the %s sends failsafe frames: stopping it", self.actuator)
        else:
            log.warning("the %s did not report failsafe frames within %g s", self.actuator,
                        self.failsafe_s + FAILSAFE_WAIT_S)
        self._stop([self.actuator])

    # -- the run --------------------------------------------------------------------
    def _on_truth(self, msg) -> None:
        """The clock's progress topic (sim/target_truth; the estimate without a simulator)."""
        self.follow.on_clock(msg.t)
        if self.on_progress is not None:
            self.on_progress(self, msg.t)

    def process(self, name: str):
        """The running process of node ``name``, or of the router (``"router"``); None while
        it is down (killed, not yet back)."""
        if name == "router":
            proc = self.harness.router_proc
        elif name in self.harness.alive:
            proc = self.children[name].proc
        else:
            return None
        return proc if proc is not None and proc.poll() is None else None

    def _on_actuator(self, msg) -> None:
        self.actuator_failsafe = msg.failsafe

    def _finished(self) -> bool:
        if not self.wall_clock:
            return self.follow.over()
        if self.phase.phase in ("done", "abort"):
            self.ended_by = f"mission {self.phase.phase}"
        if not self.ended_by and self.children[self.clock].proc.poll() == 0:
            self.ended_by = f"the {self.clock}'s source ended"
            log.info("%s exited 0, its source ended: stopping the flight", self.clock)
            print(f"  {self.ended_by}: failsafe and stop", file=sys.stderr)
        return bool(self.ended_by)

    def run(self) -> float:
        """Fly the mission; returns the wall time of the flight (start to end)."""
        self.out.mkdir(parents=True, exist_ok=True)
        ends = {end for e in self.manifest.nodes.values() for end in e.pty.values()}
        if ends == {"device", "fd"}:   # both ends flying (hil): the pair links them
            self.serial = SerialPair()
        self.harness = Harness(self.env, self.prefix, LAUNCHER_USER, self.out / "router.log",
                               router_process=True, role=launcher_role(self.manifest))
        bus = self.harness.bus
        bus.subscribe(self.progress_topic, self._on_truth)
        bus.subscribe(MISSION_STATUS, self.follow.on_status)
        if self.actuator is not None:
            bus.subscribe(BY_KEY[self.manifest.nodes[self.actuator].actuator.status],
                          self._on_actuator)
        # a wall clock (the camera) starts once the others are alive: its first output is t = 0
        held, wait = (self.clock, None) if self.wall_clock else (self.gate or (None, None))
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
        self.follow.start()
        try:
            while not self._finished():
                bus.spin(timeout=WATCH_S)
                self._check_children()
                self.follow.check()
        except Stalled as exc:
            raise LaunchError(str(exc)) from None
        except KeyboardInterrupt:
            if not self.wall_clock:
                raise
            self.ended_by = "interrupted (Ctrl-C or SIGTERM)"
            print(f"  {self.ended_by}: failsafe and stop", file=sys.stderr)
        return self.follow.end()

    def close(self) -> None:
        try:
            self.stop()
        finally:
            if self.harness is not None:
                self.harness.close()
            if self.serial is not None:
                self.serial.close()


def missed_samples(logs: dict) -> dict:
    """The recorders' missed-sample counts, per topic, summed over the parts (``logs``: part
    name -> its read_log; the recorder's metadata); ``unknown``: the parts whose recorder
    was killed before writing it."""
    counts: dict[str, int] = {}
    unknown = []
    for name, contents in logs.items():
        found = recorded_missed(contents)
        if found is None:
            unknown.append(name)
        for key, n in (found or {}).items():
            counts[key] = counts.get(key, 0) + n
    return {"total": sum(counts.values()), "by_topic": dict(sorted(counts.items())),
            "unknown": unknown}


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def run_zenoh(cfg: Config, scenario: str, out: Path, realtime: bool = False,
              progress: bool = True, env: dict[str, str] | None = None,
              manifest: Manifest | None = None, endpoint: str | None = None,
              live_port: int | None = None, port: str | None = None,
              camera: str | None = None,
              on_progress: Callable[[Launcher, float], None] | None = None) -> dict:
    """``live_port``: also serve the Foxglove live view there (services/foxglove);
    ``port``, ``camera``: the radio endpoint's serial port and video source;
    ``on_progress``: as :class:`Launcher`'s."""
    launcher = Launcher(cfg, scenario, out, realtime, dict(os.environ if env is None else env),
                        manifest=manifest, progress=progress, endpoint=endpoint,
                        live_port=live_port, port=port, camera=camera,
                        on_progress=on_progress)
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        wall = launcher.run()
    finally:
        launcher.close()
        signal.signal(signal.SIGTERM, previous)
    msgs: dict[str, list] = defaultdict(list)
    logs = {p.name: read_log(p) for p in launcher.recorder_parts}
    for contents in logs.values():   # flight.mcap, then one part per recorder restart
        for key, items in load_messages(contents, launcher.prefix).items():
            msgs[key].extend(items)
    # the end as the launcher saw it on the bus (a recording may stop early: a full disk)
    metrics = launcher.follow.metrics(cfg, msgs, wall)
    metrics["recording_truncated"] = [name for name, c in logs.items() if c.truncated]
    metrics["transport"] = "zenoh"
    metrics["mode"] = "realtime" if launcher.realtime else "lockstep"
    metrics["endpoint"] = launcher.endpoint
    if launcher.wall_clock:
        metrics["ended_by"] = launcher.ended_by
    metrics["restarts"] = {n: c.restarts for n, c in launcher.children.items() if c.restarts}
    if launcher.router_restarts:
        metrics["restarts"]["router"] = launcher.router_restarts
    metrics["recording_parts"] = [p.name for p in launcher.recorder_parts]
    metrics["missed_samples"] = missed_samples(logs)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return metrics
