"""``flatnav play LOG.mcap``: a recording's bus messages published again, on their timing.

To watch an old flight as if it flew now (the live view, ``python -m services.node
foxglove``), to feed a new build of a service (vision) from a recorded flight, or to demo
without a vehicle. The recording's payloads go out byte for byte as they were recorded
(camera frames, stored as PNG, as the RawImage payloads they were: services/mcap_log.py),
under a key prefix of their own, so that they never mix with a flight on the same router.

This is the clock and the session around the schedule (flatnav/playback.py, pure): it
joins the router of ``ZENOH_CONNECT`` / ``ZENOH_CONFIG`` as ``flatnav watch`` does (it
never starts one of its own), publishes each message when its time comes, shows one status
line, and ends at the schedule's end or when ``stop`` is set (SIGINT, SIGTERM; ``q`` on a
terminal), with its session closed. On a terminal, space pauses and resumes (:class:`Keys`):
the schedule resumes where it was, later by the pause. With a live view (``--live``), the
Foxglove bridge of ``flatnav run --live`` runs beside it under the same prefix, with the
recording's config, and stops with it.
"""

from __future__ import annotations

import json
import os
import select
import sys
import termios
import threading
import time
import tty
from pathlib import Path
from typing import Iterator, Mapping

from mcap.writer import MCAP0_MAGIC

from flatnav.config import config_from_dict, config_to_dict, known_keys_only
from flatnav.messages import DEFAULT_PREFIX, topic_for_key
from flatnav.playback import PlayError, PlayOptions, Recorded, Send, schedule
from services.manifest import LIVE_PROFILE, arg_flags, load_manifest
from services.mcap_log import LogContents, read_log, recorded_config
from services.processes import Harness, StartupError, service_argv
from services.zenoh_bus import ZenohConfigError, ZenohSettings

STATUS_EVERY_S = 0.25   # the status line's refresh
KEY_POLL_S = 0.1        # how soon a key, or a pause, is noticed


def open_recording(path: str | Path) -> LogContents:
    """The recording read back (payloads as they crossed the bus); PlayError for a file that
    is not an MCAP recording."""
    path = Path(path)
    if not path.is_file():
        raise PlayError(f"{path}: no such recording")
    with open(path, "rb") as f:
        if f.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
            raise PlayError(f"{path}: not an MCAP recording")
    return read_log(path)


def bus_messages(log: LogContents) -> list[Recorded]:
    """The bus messages of a recording (topics after its prefix; the Foxglove views, which
    never crossed the bus, left out), in recorded order."""
    meta = recorded_config(log)
    prefix = meta[1] if meta else DEFAULT_PREFIX
    out = []
    for key, payload, t, _ in log.records:
        topic = topic_for_key(key, prefix)
        if topic is not None:
            out.append(Recorded(topic.key, payload, t))
    return out


def read_recording(path: str | Path) -> list[Recorded]:
    """:func:`bus_messages` of the recording at ``path`` (:func:`open_recording`)."""
    return bus_messages(open_recording(path))


class Status:
    """One line on ``stream``, rewritten in place on a terminal (a line a second if not)."""

    def __init__(self, enabled: bool, stream=sys.stderr):
        self.enabled, self.stream = enabled, stream
        self._tty = enabled and stream.isatty()
        self._last = -1e9

    def show(self, flight_s: float, sent: int, wall_s: float, rate: str,
             end: bool = False, paused: bool = False) -> None:
        every = STATUS_EVERY_S if self._tty else 1.0
        if not self.enabled or (wall_s - self._last < every and not (end or paused)):
            return
        self._last = wall_s
        pace = f"{sent / wall_s:7.0f} msg/s" if wall_s > 0 else ""
        line = (f"  flight {flight_s:7.2f} s  sent {sent:7d}  {pace}  rate {rate}"
                f"{'  paused (space: resume)' if paused else ''}")
        self.stream.write(f"\r{line}\x1b[K" + ("\n" if end else "") if self._tty
                          else line + "\n")
        self.stream.flush()


class Keys:
    """Space toggles :attr:`paused`, ``q`` sets ``stop``: read from stdin when it is a
    terminal (in cbreak mode, which keeps Ctrl-C; its settings are restored on exit)."""

    def __init__(self, stop: threading.Event, stream=sys.stdin):
        self.stop, self.stream = stop, stream
        self.paused = threading.Event()
        self._done = threading.Event()
        self._saved = None
        self._thread: threading.Thread | None = None

    def __enter__(self) -> "Keys":
        if self.stream.isatty():
            self._saved = termios.tcgetattr(self.stream)
            tty.setcbreak(self.stream)
            self._thread = threading.Thread(target=self._read, name="play-keys", daemon=True)
            self._thread.start()
        return self

    def _read(self) -> None:
        while not (self._done.is_set() or self.stop.is_set()):
            if select.select([self.stream], [], [], KEY_POLL_S)[0]:
                key = os.read(self.stream.fileno(), 1).decode(errors="replace")
                if key == " ":
                    self.paused.clear() if self.paused.is_set() else self.paused.set()
                elif key in ("q", "Q"):
                    self.stop.set()

    def __exit__(self, *exc) -> None:
        self._done.set()
        if self._thread is not None:
            self._thread.join()
            termios.tcsetattr(self.stream, termios.TCSADRAIN, self._saved)


def prepare(log: LogContents, options: PlayOptions, env: Mapping[str, str]) -> Iterator[Send]:
    """What :func:`play` will send of the recording ``log`` (:func:`open_recording`):
    PlayError (bad options) or ZenohConfigError (no router named in ``env``) before anything
    is sent."""
    sends = schedule(bus_messages(log), options)
    settings = ZenohSettings.from_env(env)
    if not (settings.connect or settings.config_file):
        raise ZenohConfigError("no router to play to: set ZENOH_CONNECT (e.g. "
                               "tcp/127.0.0.1:7447) or ZENOH_CONFIG")
    return sends


def recorded_scenario(log: LogContents, folder: Path) -> Path:
    """The recording's config as a scenario file in ``folder`` (what the live view renders
    with: the camera, the target, the ground); PlayError when none is recorded."""
    meta = recorded_config(log)
    if meta is None:
        raise PlayError("the recording holds no config (the live view needs the flight's)")
    scenario = folder / "recorded-config.json"
    scenario.write_text(json.dumps(config_to_dict(config_from_dict(
        known_keys_only(meta[0])[0]))))
    return scenario


def start_live_view(harness: Harness, scenario: Path, port: int, prefix: str,
                    log_path: Path, host: str | None = None) -> None:
    """The live view of ``flatnav run --live`` (the manifest's nodes of the live profile,
    their ``live`` run arg set to ``port``, their ``live_host`` one to ``host`` if given: a
    container's 0.0.0.0), under the play's prefix, up before the first message goes out;
    stopped with the harness."""
    manifest = load_manifest(everything=True)
    names = [n for n, e in manifest.nodes.items() if LIVE_PROFILE in e.profiles]
    options = {"live": port, "live_host": host}
    procs = [harness.spawn(service_argv(
        *manifest.entry_point(name), "--scenario", str(scenario), "--prefix", prefix, "--profile",
        LIVE_PROFILE, *arg_flags({arg: options[opt] for arg, opt
                                  in manifest.nodes[name].run_args.items()
                                  if options.get(opt) is not None})), log_path)
             for name in names]

    def tail() -> str:
        lines = log_path.read_text(errors="replace").splitlines() if log_path.is_file() else []
        return "; its log ends: " + " | ".join(lines[-3:]) if lines else ""

    def exited() -> None:
        for proc in procs:
            if proc.poll() is not None:
                raise PlayError(f"the live view exited with code {proc.poll()} before it "
                                f"came up{tail()}")
    try:
        harness.wait_alive(names, check=exited)
    except StartupError as exc:
        raise PlayError(f"the live view did not come up: {exc}{tail()}") from None


def play(sends: Iterator[Send], options: PlayOptions, env: Mapping[str, str], prefix: str,
         stop: threading.Event, status: Status | None = None,
         paused: threading.Event | None = None,
         live: tuple[Path, int, Path, str | None] | None = None) -> int:
    """Publish ``sends`` (:func:`prepare`) under ``prefix`` on the router ``env`` names,
    each at its time, holding while ``paused`` is set; the number of messages sent.
    ``live``: (scenario, port, log, host) of a live view to show them in
    (:func:`start_live_view`)."""
    status = status or Status(False)
    paused = paused or threading.Event()
    rate = "max" if options.max_speed else f"{options.rate:g}x"
    harness = Harness(env, prefix, "play")
    sent, flight_s, wall0 = 0, 0.0, time.monotonic()
    try:
        if live is not None:
            start_live_view(harness, live[0], live[1], prefix, live[2], live[3])
            wall0 = time.monotonic()
        for s in sends:
            while not stop.is_set():
                if paused.is_set():   # the schedule moves on by the pause
                    held = time.monotonic()
                    status.show(flight_s, sent, held - wall0, rate, paused=True)
                    while paused.is_set() and not stop.wait(KEY_POLL_S):
                        pass
                    wall0 += time.monotonic() - held
                wait = wall0 + s.at_s - time.monotonic()
                if wait <= 0:
                    break
                stop.wait(min(wait, KEY_POLL_S))
            if stop.is_set():
                break
            harness.bus.publish_raw(f"{prefix}/{s.topic}", s.payload)
            sent, flight_s = sent + 1, s.flight_s
            status.show(flight_s, sent, time.monotonic() - wall0, rate)
    finally:
        harness.close()
        status.show(flight_s, sent, time.monotonic() - wall0, rate, end=True)
    return sent
