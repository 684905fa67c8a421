"""Services as processes on a router: start the router, spawn, wait for liveliness, stop.

One helper for everything that runs services as processes (``python -m services.node
NAME``, the router): the
launcher (``flatnav run``), replay over Zenoh, the benchmarks and the tests.

- :class:`Harness` joins the router named by ``ZENOH_CONNECT`` / ``ZENOH_CONFIG``
  in its environment, or starts one on a free loopback port (multicast off) and
  points its children at it: embedded in this process, or as its own process
  (``python -m services.router``, which :meth:`Harness.restart_router` starts again on
  the same port, from a warm spare; the sessions reconnect by themselves); it holds a
  bus session that watches the liveliness tokens of the services.
- A router it starts has access control on (services/access.py): fresh credentials for
  every user (the manifest's nodes, and the harness itself) in a private temporary
  folder, removed by :meth:`Harness.close`; each child connects as its service
  (``ZENOH_USER``, ``ZENOH_PASSWORD_FILE``). The harness's own role is ``role`` (the
  launcher only watches; by default, on its private router, it may do anything: tests,
  replay and benchmarks drive nodes with it). ``flights``: the key prefixes of more flights
  sharing that router (services/bench/scale.py): its access control covers them too, and
  their launchers join it with ``FLATNAV_CREDENTIALS`` = :attr:`Harness.credentials`' folder.
  Joining a router with access control
  (``ZENOH_CONNECT``), it takes the credentials in ``FLATNAV_CREDENTIALS`` (a folder
  ``python -m services.access`` wrote).
- Children run in their own session group and get SIGTERM if the parent dies,
  even by SIGKILL (Linux ``PR_SET_PDEATHSIG``).
- :func:`stop_process`: SIGTERM, then SIGKILL after ``STOP_TIMEOUT_S``.
"""

from __future__ import annotations

import ctypes
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

from services.access import (EVERYTHING, LAUNCHER_USER, PLAY, WATCH, Credentials, Role,
                             observer_roles, roles)
from services.manifest import load_manifest
from services.runtime import STOP_TIMEOUT_S
from services.zenoh_bus import ZenohBus, ZenohSettings, open_router, open_session

STARTUP_TIMEOUT_S = 60.0   # all services alive (imports, sessions) on a busy machine
ROUTER_UP_TIMEOUT_S = 20.0   # a router process listening
POLL_S = 0.05


class StartupError(RuntimeError):
    """A service did not come up."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop_process(proc: subprocess.Popen, timeout_s: float = STOP_TIMEOUT_S) -> int:
    """SIGTERM, then SIGKILL after ``timeout_s``; returns the exit code once it is gone."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def stop_all(procs: Iterable[subprocess.Popen], timeout_s: float = STOP_TIMEOUT_S,
             on_kill: Callable[[subprocess.Popen], None] | None = None) -> None:
    """SIGTERM to every process at once, then SIGKILL what has not exited by the deadline."""
    procs = [p for p in procs if p.poll() is None]
    for p in procs:
        p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            if on_kill:
                on_kill(p)
            p.kill()
            p.wait()


def _die_with_parent(sig: int = signal.SIGTERM) -> None:
    """preexec: ``sig`` to this child when its parent dies, even by SIGKILL (Linux)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, sig)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def _router_dies_with_parent() -> None:
    """The router has no file to finish: SIGKILL, so that it never outlives the launcher
    (a closing router session can wait on clients that are going away too)."""
    _die_with_parent(signal.SIGKILL)


def service_argv(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", module, *args]


def clean_env(env: Mapping[str, str]) -> dict[str, str]:
    """``env`` without zenoh settings (a private router is then started)."""
    return {k: v for k, v in env.items() if not k.startswith("ZENOH_")}


class Harness:
    """A router (joined or embedded), a watching session, and the processes spawned on it."""

    def __init__(self, env: Mapping[str, str], prefix: str, name: str = "harness",
                 router_log: Path | None = None, router_process: bool = False,
                 role: Role = EVERYTHING, flights: Sequence[str] = ()):
        self.env = dict(env)
        self.flights = tuple(flights)
        self.name = name
        self.router = None
        self.router_proc: subprocess.Popen | None = None
        self._spare: subprocess.Popen | None = None   # a warm router, for restart_router
        self._router_log = router_log
        self.bus_prefix = prefix
        self.credentials: Credentials | None = None
        self.router_config: Path | None = None
        settings = ZenohSettings.from_env(self.env)
        try:
            if not (settings.connect or settings.config_file):
                self.endpoint = f"tcp/127.0.0.1:{free_port()}"
                self._make_access(role)
                if router_process:
                    self.restart_router()
                else:
                    self.router = open_router(str(self.router_config))
                self.env["ZENOH_CONNECT"] = self.endpoint
                settings = ZenohSettings.from_env(self.env)
            else:
                self.endpoint = ",".join(settings.connect) or settings.config_file
                if self.env.get("FLATNAV_CREDENTIALS"):   # a router with access control
                    self.credentials = Credentials.load(Path(self.env["FLATNAV_CREDENTIALS"]))
                    self.env.update(self.credentials.env(self.name))
                    settings = ZenohSettings.from_env(self.env)
            self.bus = ZenohBus(open_session(settings), prefix, name)
        except Exception:
            self._close_router()
            raise
        self.alive = self.bus.watch_alive()
        self.procs: list[subprocess.Popen] = []

    def _make_access(self, role: Role) -> None:
        """Fresh credentials and the router's config, for the manifest's nodes and us."""
        manifest = load_manifest(self.env.get("FLATNAV_MANIFEST"), everything=True)
        users = roles(manifest)
        observers = observer_roles(manifest)
        users[WATCH] = observers[WATCH]   # flatnav watch may follow any flight
        users[PLAY] = observers[PLAY]     # and flatnav play play under its own prefix
        if self.flights:   # the flights' launchers join this router
            users[LAUNCHER_USER] = observers[LAUNCHER_USER]
        users[self.name] = role
        self.credentials = Credentials.fresh(Path(tempfile.mkdtemp(prefix="flatnav-access-")),
                                             users)
        self.router_config = self.credentials.write_router_config(
            users, [self.bus_prefix, *self.flights], [self.endpoint])
        self.env.update(self.credentials.env(self.name))

    def _spawn_router(self, *extra: str) -> subprocess.Popen:
        env = clean_env(self.env)
        env["ZENOH_CONFIG"] = str(self.router_config)
        logf = open(self._router_log, "ab") if self._router_log else None
        try:
            return subprocess.Popen(
                service_argv("services.router", "--label", self.bus_prefix, *extra), env=env,
                stdin=subprocess.DEVNULL, stdout=logf,
                stderr=logf, start_new_session=True, preexec_fn=_router_dies_with_parent)
        finally:
            if logf:
                logf.close()

    def restart_router(self) -> None:
        """(Re)start the router process on this harness's endpoint; back once it listens.

        A restart wakes the warm spare (``services.router --standby``, SIGUSR1) when it is
        up, and a new spare is started for the next time."""
        spare, self._spare = self._spare, None
        if spare is not None and spare.poll() is None:
            spare.send_signal(signal.SIGUSR1)
            self.router_proc = spare
        else:
            self.router_proc = self._spawn_router()
        try:
            self._wait_listening()
        except StartupError:
            if self.router_proc is not spare:
                raise
            self.router_proc = self._spawn_router()   # the spare died on the signal, still
            self._wait_listening()                    # starting: a plain start instead
        self._spare = self._spawn_router("--standby")

    def _wait_listening(self) -> None:
        host, port = self.endpoint.split("/", 1)[1].rsplit(":", 1)
        deadline = time.monotonic() + ROUTER_UP_TIMEOUT_S
        while True:
            if self.router_proc.poll() is not None:
                raise StartupError(f"the router exited with code {self.router_proc.returncode}")
            try:
                socket.create_connection((host, int(port)), 0.2).close()
                return
            except OSError:
                if time.monotonic() > deadline:
                    raise StartupError(f"the router is not listening on {self.endpoint} after "
                                       f"{ROUTER_UP_TIMEOUT_S:g} s") from None
                time.sleep(POLL_S)

    def _child_env(self, argv: list[str], user: str | None) -> dict[str, str]:
        """The child's credentials: ``user``'s, or those of the service the child runs
        (``-m services.node NAME``, or ``-m services.<name>``: the router), or the
        harness's own."""
        if self.credentials is None:
            return self.env
        if user is None:
            module = argv[2] if len(argv) > 2 and argv[1] == "-m" else ""
            if module == "services.node":
                name = argv[3] if len(argv) > 3 else ""
            else:
                name = module.split(".")[1] if module.startswith("services.") else ""
            user = name if name in self.credentials.users else self.name
        return {**self.env, **self.credentials.env(user)}

    def spawn(self, argv: list[str], log_path: Path | None = None, user: str | None = None,
              **kw) -> subprocess.Popen:
        """Start a child on this router, connecting as ``user`` (see :meth:`_child_env`); its
        output goes to ``log_path`` (appended) if given."""
        logf = open(log_path, "ab") if log_path else None
        try:
            kw.setdefault("stdout", logf)
            kw.setdefault("stderr", logf)
            proc = subprocess.Popen(argv, env=self._child_env(argv, user),
                                    stdin=subprocess.DEVNULL,
                                    start_new_session=True, preexec_fn=_die_with_parent, **kw)
        finally:
            if logf:
                logf.close()
        self.procs.append(proc)
        return proc

    def wait_alive(self, names: Iterable[str], timeout_s: float = STARTUP_TIMEOUT_S,
                   check: Callable[[], None] | None = None) -> None:
        """Until every one of ``names`` holds its liveliness token; ``check`` runs meanwhile
        (it raises to give up early: a child that exited)."""
        names = set(names)
        deadline = time.monotonic() + timeout_s
        changed = self.bus.alive_changed
        while True:
            changed.clear()   # before the test: a token arriving after it wakes the wait
            if names <= self.alive:
                return
            if check:
                check()
            if time.monotonic() > deadline:
                raise StartupError(f"services not alive after {timeout_s:g} s: "
                                   f"{', '.join(sorted(names - self.alive))}")
            self.bus.spin()   # what has arrived meanwhile
            changed.wait(POLL_S)   # a token, or the next check

    def _close_router(self) -> None:
        if self.router is not None:
            self.router.close()
            self.router = None
        stop_all([p for p in (self.router_proc, self._spare) if p is not None])
        self.router_proc = self._spare = None
        if self.router_config is not None:   # credentials of our own router only
            shutil.rmtree(self.credentials.directory, ignore_errors=True)

    def close(self) -> None:
        """Stop every child still running (SIGTERM, then SIGKILL), the session, the router."""
        try:
            stop_all(self.procs)
        finally:
            try:
                self.bus.close()
            finally:
                self._close_router()
