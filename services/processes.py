"""Services as processes on a router: start the router, spawn, wait for liveliness, stop.

One helper for everything that runs ``python -m services.<name>`` processes: the
launcher (``flatnav run``), replay over Zenoh, the benchmarks and the tests.

- :class:`Harness` joins the router named by ``ZENOH_CONNECT`` / ``ZENOH_CONFIG``
  in its environment, or starts an embedded one on a free loopback port
  (multicast off) and points its children at it; it holds a bus session that
  watches the liveliness tokens of the services.
- Children run in their own session group and get SIGTERM if the parent dies,
  even by SIGKILL (Linux ``PR_SET_PDEATHSIG``).
- :func:`stop_process`: SIGTERM, then SIGKILL after ``STOP_TIMEOUT_S``.
"""

from __future__ import annotations

import ctypes
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Iterable, Mapping

from services.zenoh_bus import ZenohBus, ZenohSettings, open_router, open_session

STARTUP_TIMEOUT_S = 60.0   # all services alive (imports, sessions) on a busy machine
STOP_TIMEOUT_S = 10.0      # SIGTERM to exit, then SIGKILL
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


def _die_with_parent() -> None:
    """preexec: SIGTERM this child when its parent dies, even by SIGKILL (Linux)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def service_argv(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", module, *args]


def clean_env(env: Mapping[str, str]) -> dict[str, str]:
    """``env`` without zenoh settings (a private router is then started)."""
    return {k: v for k, v in env.items() if not k.startswith("ZENOH_")}


class Harness:
    """A router (joined or embedded), a watching session, and the processes spawned on it."""

    def __init__(self, env: Mapping[str, str], prefix: str, name: str = "harness"):
        self.env = dict(env)
        self.router = None
        settings = ZenohSettings.from_env(self.env)
        if not (settings.connect or settings.config_file):
            self.endpoint = f"tcp/127.0.0.1:{free_port()}"
            self.router = open_router(self.endpoint)
            self.env["ZENOH_CONNECT"] = self.endpoint
            settings = ZenohSettings.from_env(self.env)
        else:
            self.endpoint = ",".join(settings.connect) or settings.config_file
        try:
            self.bus = ZenohBus(open_session(settings), prefix, name)
        except Exception:
            self._close_router()
            raise
        self.alive = self.bus.watch_alive()
        self.procs: list[subprocess.Popen] = []

    def spawn(self, argv: list[str], log_path: Path | None = None, **kw) -> subprocess.Popen:
        """Start a child on this router; its output goes to ``log_path`` (appended) if given."""
        logf = open(log_path, "ab") if log_path else None
        try:
            kw.setdefault("stdout", logf)
            kw.setdefault("stderr", logf)
            proc = subprocess.Popen(argv, env=self.env, stdin=subprocess.DEVNULL,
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
        while not names <= self.alive:
            if check:
                check()
            if time.monotonic() > deadline:
                raise StartupError(f"services not alive after {timeout_s:g} s: "
                                   f"{', '.join(sorted(names - self.alive))}")
            self.bus.spin(timeout=POLL_S)

    def _close_router(self) -> None:
        if self.router is not None:
            self.router.close()
            self.router = None

    def close(self) -> None:
        """Stop every child still running (SIGTERM, then SIGKILL), the session, the router."""
        try:
            stop_all(self.procs)
        finally:
            try:
                self.bus.close()
            finally:
                self._close_router()
