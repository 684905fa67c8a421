"""Process-level benchmarks for ``flatnav bench``: start-up, flights over Zenoh, the recorder.

Each figure comes with the baseline it is compared with, measured in the same run:

- :func:`startup_times`: wall time from spawning ``python -m services.node NAME`` to its
  liveliness token on the router, against a bare child (Python, zenoh, a session and a
  token, nothing of flatnav).
- :func:`fly`: a whole flight (services/launcher.py) joined to a router of this process, so
  that a subscriber here sees every ``sim/state`` as it arrives (wall times, for the real
  time period jitter), and the peak RSS (``VmHWM``) of every service is read before they
  are stopped; the sim's own count of steps on an older command comes from its log.
- :func:`recorder_load`: a recording's payloads published to the recorder service at a
  multiple of their real-time rate; what reached the file, against what was sent.
- :func:`play_timing`: ``flatnav play`` of a recording as its own process; when each message
  reached a subscriber here, against its place in the schedule (flatnav/playback.py).

Every child is stopped by pid (services/processes.py) on every path.
"""

from __future__ import annotations

import json
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

import zenoh

from flatnav.config import Config
from flatnav.messages import SIM_STATE, liveliness_key, topic_for_key
from services.launcher import Launcher
from services.manifest import load_manifest
from services.mcap_log import read_log
from services.processes import Harness, clean_env, service_argv, stop_process
from services.bench.probe import PROBE
from services.zenoh_bus import ZenohBus, ZenohSettings, open_session

READY_TIMEOUT_S = 60.0
_BARE_CHILD = """
import os, signal, sys, threading, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("connect/endpoints", '["%s"]' % os.environ["ZENOH_CONNECT"])
if os.environ.get("ZENOH_USER"):   # the router's access control, as for any client
    with open(os.environ["ZENOH_PASSWORD_FILE"]) as f:
        conf.insert_json5("transport/auth/usrpwd", '{"user": "%s", "password": "%s"}'
                          % (os.environ["ZENOH_USER"], f.read().strip()))
session = zenoh.open(conf)
token = session.liveliness().declare_token(sys.argv[1])
stop = threading.Event()
signal.signal(signal.SIGTERM, lambda *_: stop.set())
stop.wait()
token.undeclare()
session.close()
"""
BARE_NAME = "bare"
_LATE_RE = re.compile(r"real time: (\d+) steps on an older command, (\d+) slips")


def peak_rss_mib(pid: int) -> float | None:
    """Peak resident set size (``VmHWM``) of a live process, MiB; None once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def cpu_s(pid: int) -> float | None:
    """User + system CPU seconds a live process has used; None once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def sim_log_counts(log: Path) -> tuple[int | None, int | None]:
    """(steps on an older command, slips of the clock) a real-time sim logged when it stopped
    (services/sim/driver.py); None, None without that line."""
    late = _LATE_RE.search(log.read_text()) if log.exists() else None
    return (int(late.group(1)), int(late.group(2))) if late else (None, None)


def _minus(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a - b


def _bare_argv(prefix: str) -> list[str]:
    return [sys.executable, "-c", _BARE_CHILD, liveliness_key(BARE_NAME, prefix)]


def startup_times(repeat: int = 3) -> dict:
    """Median seconds from spawn to liveliness token, per service and for the bare child;
    the bare child's peak RSS (MiB) once up, the baseline of :func:`fly`'s.
    ``Harness.wait_alive`` wakes as the token arrives."""
    manifest = load_manifest()
    prefix = f"benchup{os.getpid()}"
    harness = Harness(clean_env(os.environ), prefix, "bench")
    times: dict[str, list[float]] = {BARE_NAME: [], **{n: [] for n in manifest.names}}
    bare_rss: list[float] = []
    try:
        for _ in range(repeat):
            for name in times:
                argv = (_bare_argv(prefix) if name == BARE_NAME else
                        service_argv(*manifest.entry_point(name), "--prefix", prefix,
                                     "--log-level", "WARNING",
                                     *(["--out", os.devnull] if name == "recorder" else [])))
                t0 = time.perf_counter()
                proc = harness.spawn(argv, stderr=subprocess.DEVNULL)
                try:
                    def exited(p=proc, n=name) -> None:
                        if p.poll() is not None:
                            raise RuntimeError(f"{n} exited with code {p.returncode}")
                    harness.wait_alive([name], READY_TIMEOUT_S, exited)
                    times[name].append(time.perf_counter() - t0)
                    if name == BARE_NAME:
                        bare_rss.append(peak_rss_mib(proc.pid) or 0.0)
                finally:
                    stop_process(proc)
                while name in harness.alive:   # its token gone before the next start
                    harness.bus.spin(timeout=0.05)
    finally:
        harness.close()
    return {"startup_s": {n: statistics.median(v) for n, v in times.items()},
            "bare_rss_mib": statistics.median(bare_rss), "runs": repeat}


def fly(cfg: Config, scenario: str, out: Path, realtime: bool) -> dict:
    """One flight of ``scenario`` over Zenoh; wall and sim time, peak RSS and CPU per service,
    wall arrival times of ``sim/state`` (services/bench/probe.py), the sim's late steps and
    slips (real time). The router is its own process, as in ``flatnav run``."""
    out.mkdir(parents=True, exist_ok=True)
    harness = Harness(clean_env(os.environ), f"benchfly{os.getpid()}", "bench",
                      out / "bench-router.log", router_process=True)
    cpu0: dict[str, float | None] = {}   # at the first state: start-up excluded
    launcher = Launcher(cfg, scenario, out, realtime, harness.env, prefix=harness.bus_prefix,
                        progress=False)

    def on_state(_sample) -> None:
        if not cpu0:
            cpu0.update({n: cpu_s(c.proc.pid) for n, c in launcher.children.items() if c.proc})

    session = open_session(ZenohSettings.from_env(harness.env))
    sub = session.declare_subscriber(SIM_STATE.full_key(harness.bus_prefix),
                                     zenoh.handlers.Callback(on_state, indirect=False))
    probe_out = out / "arrivals.json"
    probe = harness.spawn([sys.executable, "-m", "services.bench.probe", harness.bus_prefix,
                           str(probe_out)], stderr=subprocess.DEVNULL)
    try:
        harness.wait_alive([PROBE], READY_TIMEOUT_S)
        wall = launcher.run()
        procs = {name: c.proc.pid for name, c in launcher.children.items() if c.proc}
        rss = {name: peak_rss_mib(pid) for name, pid in procs.items()}
        cpu = {name: _minus(cpu_s(pid), cpu0.get(name)) for name, pid in procs.items()}
        sim_t = launcher.sim_t
    finally:
        try:
            launcher.close()
        finally:
            stop_process(probe)
            sub.undeclare()
            session.close()
            harness.close()
    arrivals = json.loads(probe_out.read_text())
    late, slips = sim_log_counts(out / "sim.log")
    return {"wall_s": wall, "sim_s": sim_t, "prefix": harness.bus_prefix, "rss_mib": rss,
            "cpu_s": cpu, "arrivals": arrivals, "late_steps": late, "slips": slips}


def period_jitter(arrivals: list[float], period_s: float) -> dict:
    """|interval - period| of consecutive arrivals: median and 99th percentile, ms."""
    dev = sorted(abs((b - a) - period_s) * 1e3 for a, b in zip(arrivals, arrivals[1:]))
    if not dev:
        return {"p50_ms": float("nan"), "p99_ms": float("nan"), "n": 0}
    return {"p50_ms": dev[len(dev) // 2], "p99_ms": dev[min(len(dev) - 1, int(0.99 * len(dev)))],
            "n": len(dev)}


def timer_jitter(period_s: float, duration_s: float) -> dict:
    """The baseline of :func:`period_jitter`: a bare Python loop sleeping to each deadline."""
    ticks, nxt = [], time.perf_counter()
    end = nxt + duration_s
    while nxt < end:
        nxt += period_s
        time.sleep(max(0.0, nxt - time.perf_counter()))
        ticks.append(time.perf_counter())
    return period_jitter(ticks, period_s)


def recorder_load(recording: Path, speed: float, out: Path) -> dict:
    """Publish the payloads of ``recording`` to the recorder service at ``speed`` times their
    real-time rate; messages offered and recorded, rates, drops."""
    # the bus's messages (not the Foxglove views the recorder derives from them)
    records = [(k, p, t) for k, p, t, _ in read_log(recording).records
               if topic_for_key(k, k.split("/", 1)[0]) is not None]
    prefix = records[0][0].split("/", 1)[0]
    harness = Harness(clean_env(os.environ), prefix, "bench")
    target = out / "load.mcap"
    # a load at a rate, not a lockstep flight: the recorder only records (no acks)
    proc = harness.spawn(service_argv("services.node", "recorder", "--prefix", prefix, "--out",
                                      str(target), "--mode", "realtime",
                                      "--log-level", "WARNING"),
                         stderr=subprocess.DEVNULL)
    bus = ZenohBus(open_session(ZenohSettings.from_env(harness.env)), prefix, "load")
    try:
        def exited() -> None:
            if proc.poll() is not None:
                raise RuntimeError(f"the recorder exited with code {proc.returncode}")
        harness.wait_alive(["recorder"], READY_TIMEOUT_S, exited)
        t_first = records[0][2]
        t0 = time.perf_counter()
        for key, payload, t in records:
            wait = (t - t_first) / speed - (time.perf_counter() - t0)
            if wait > 0:
                time.sleep(wait)
            bus.publish_raw(key, payload, t)
        sent_s = time.perf_counter() - t0
        bus.close()
        bus = None
        stop_process(proc)   # SIGTERM: it drains what arrived, then finishes the file
    finally:
        if bus is not None:
            bus.close()
        stop_process(proc)
        harness.close()
    recorded = sum(1 for k, *_ in read_log(target).records if topic_for_key(k, prefix) is not None)
    span = (records[-1][2] - t_first) / speed
    return {"offered": len(records), "recorded": recorded, "drops": len(records) - recorded,
            "offered_per_s": len(records) / span if span > 0 else float("nan"),
            "sent_per_s": len(records) / sent_s, "mb_per_s": sum(len(p) for _, p, _ in records)
            / sent_s / 1e6, "speed": speed}


def play_timing(recording: Path, rate: float, topics: tuple[str, ...] | None = None,
                timeout_s: float = 600.0) -> dict:
    """``flatnav play --rate RATE [--topics ...]`` of ``recording`` (``topics``: only those;
    None: every one) to a subscriber of this process: each message's arrival, from the first
    one's, minus its schedule offset, from the first's (s; positive: late); messages
    scheduled and received, and the schedule's span (s)."""
    from flatnav.playback import PlayOptions, schedule
    from services.play import read_recording

    offsets = [s.at_s for s in schedule(read_recording(recording),
                                        PlayOptions(rate=rate, topics=topics))]
    prefix = "bench-play"
    harness = Harness(clean_env(os.environ), prefix, "bench")
    arrivals: list[float] = []
    try:
        harness.bus.subscribe_raw(lambda *_: None,
                                  on_arrival=lambda *_: arrivals.append(time.monotonic()))
        proc = harness.spawn([sys.executable, "-m", "flatnav_app.cli", "play", str(recording),
                              "--rate", f"{rate:g}", "--quiet", "--prefix", prefix,
                              *(["--topics", ",".join(topics)] if topics else [])],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        proc.wait(timeout=timeout_s)
        harness.bus.spin(timeout=0.5)   # what is still on its way
    finally:
        harness.close()
    late = [(a - arrivals[0]) - (o - offsets[0]) for a, o in zip(arrivals, offsets)]
    return {"scheduled": len(offsets), "received": len(arrivals), "late_s": late,
            "span_s": offsets[-1] - offsets[0] if offsets else 0.0,
            "exit_code": proc.returncode}
