"""K vehicles on one router: what each added flight costs.

:func:`scale_flights` flies K whole flights at once, each the manifest's default profile
(sim, vision, planner, control, estimator, recorder) under its own key prefix, in
``--realtime``, all joined to ONE router process (``python -m services.router``, started by
a :class:`services.processes.Harness` whose access control covers the K prefixes; each
:class:`services.launcher.Launcher` joins it with ``FLATNAV_CREDENTIALS``):

- start-up: at most ``STARTING`` vehicles start at a time (a machine busy importing must
  not time a start-up out); each flight's control is held back (the launcher's ``gate``)
  until every vehicle's other nodes are alive, so the K sims start together instead of
  the first ones flying through the others' start-up;
- one subscriber session on the router (the harness's user, which may read every
  prefix) takes every ``sim/state`` and ``control/command`` with its wall arrival time;
  the round trip of a vehicle's state of time t is the arrival of its first
  ``control/command`` of t minus that of the state;
- the router's CPU: user + system seconds from ``/proc/<pid>/stat`` over the window from
  the K flights' start (the gate) to the end of the last, divided by that wall time; the
  same for each vehicle's services, from its first state to its end (what a vehicle
  costs the machine, beside what it costs the router);
- late steps and clock slips: the line each sim logs when it stops (sim.log), summed;
  the steps are the states the subscriber saw.

:func:`scale_sweep` runs K = 1, 2, 4, ... and stops at the first K whose late share is
above a bound. Every process is stopped by pid (the launchers', then the harness's
router) on every path.
"""

from __future__ import annotations

import os
import statistics
import threading
import time
from pathlib import Path

import zenoh

from flatnav.config import Config
from flatnav.messages import CONTROL_COMMAND, SIM_STATE, decode
from services.bench.runs import cpu_s, sim_log_counts
from services.launcher import Launcher
from services.processes import STARTUP_TIMEOUT_S, Harness, clean_env
from services.zenoh_bus import ZenohSettings, open_session

STARTING = 2          # vehicles starting their processes at once (the imports are CPU-bound)
HELD_BACK = "control"   # the node spawned at the gate: it starts in a few hundred ms
JOIN_TIMEOUT_S = 30.0   # a launcher thread to end once its children were stopped


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))] if s else float("nan")


def round_trips(states: list[tuple[float, bytes]],
                commands: list[tuple[float, bytes]]) -> list[float]:
    """Seconds from each state's arrival to the arrival of the first command of its time."""
    at = {}
    for wall, payload in states:
        at.setdefault(decode(SIM_STATE, payload).t, wall)
    answered: dict[float, float] = {}
    for wall, payload in commands:
        t = decode(CONTROL_COMMAND, payload).t
        if t in at:
            answered.setdefault(t, wall - at[t])
    return list(answered.values())


class _Vehicle:
    """One flight of the K: its launcher, thread, what the subscriber saw, how it ended."""

    def __init__(self):
        self.launcher: Launcher | None = None
        self.released = False   # its start-up slot given back (at the gate, or on failure)
        self.states: list[tuple[float, bytes]] = []
        self.commands: list[tuple[float, bytes]] = []
        self.error: str | None = None
        self.end: tuple[float, float | None] | None = None   # (wall, router CPU) at its end
        self.cpu0: float | None = None   # its services' CPU seconds at its first state
        self.cpu1: float | None = None   # and at its end
        self.thread: threading.Thread | None = None

    def services_cpu_s(self) -> float | None:
        """User + system CPU seconds of its services now; None if one is gone."""
        procs = [c.proc for c in self.launcher.children.values() if c.proc is not None]
        got = [cpu_s(p.pid) for p in procs]
        return None if not got or None in got else sum(got)

    def on_state(self, sample) -> None:
        if not self.states:
            self.cpu0 = self.services_cpu_s()
        self.states.append((time.perf_counter(), sample.payload.to_bytes()))

    def on_command(self, sample) -> None:
        self.commands.append((time.perf_counter(), sample.payload.to_bytes()))


def scale_flights(cfg: Config, scenario: str, out: Path, k: int) -> dict:
    """K flights of ``scenario`` at once in real time on one router; the figures of the
    module docstring, per flight and summed."""
    out.mkdir(parents=True, exist_ok=True)
    tag = f"scale{os.getpid()}k{k}"
    prefixes = [f"{tag}v{i}" for i in range(k)]
    harness = Harness(clean_env(os.environ), f"{tag}obs", "bench", out / "router.log",
                      router_process=True, flights=prefixes)
    router_pid = harness.router_proc.pid
    env = {**clean_env(os.environ), "ZENOH_CONNECT": harness.endpoint,
           "FLATNAV_CREDENTIALS": str(harness.credentials.directory)}
    window: dict[str, float | None] = {}

    def all_up() -> None:   # the barrier's action: the K flights start now
        window["t0"], window["cpu0"] = time.perf_counter(), cpu_s(router_pid)

    barrier = threading.Barrier(k, action=all_up)
    starting = threading.Semaphore(STARTING)
    session = None
    subs = []
    vehicles: list[_Vehicle] = []
    try:
        session = open_session(ZenohSettings.from_env(harness.env))
        for i, prefix in enumerate(prefixes):
            v = _Vehicle()
            v.launcher = Launcher(cfg, scenario, out / f"v{i}", True, env, prefix=prefix,
                                  progress=False, gate=(HELD_BACK, _gate(v, barrier, starting,
                                                                         STARTUP_TIMEOUT_S * k)))
            for topic, on in ((SIM_STATE, v.on_state), (CONTROL_COMMAND, v.on_command)):
                subs.append(session.declare_subscriber(
                    topic.full_key(prefix), zenoh.handlers.Callback(on, indirect=False)))
            v.thread = threading.Thread(target=_fly, args=(v, barrier, starting, router_pid),
                                        name=f"scale-{prefix}", daemon=True)
            vehicles.append(v)
        for v in vehicles:
            v.thread.start()
        for v in vehicles:
            v.thread.join()
    finally:
        barrier.abort()
        running = [v for v in vehicles if v.thread is not None and v.thread.is_alive()]
        for v in running:   # interrupted: its children stopped now...
            v.launcher.stop()
        for sub in subs:
            sub.undeclare()
        if session is not None:
            session.close()
        harness.close()
        for v in running:   # ...and without the router its launcher stalls, gives up, closes
            v.thread.join(JOIN_TIMEOUT_S)
    return _figures(cfg, out, k, prefixes, vehicles, window)


def _gate(v: _Vehicle, barrier: threading.Barrier, starting: threading.Semaphore,
          timeout_s: float):
    def wait() -> None:   # this vehicle is up but for its control: the next may start
        v.released = True
        starting.release()
        try:
            barrier.wait(timeout_s)
        except threading.BrokenBarrierError:
            raise RuntimeError("another vehicle did not come up") from None
    return wait


def _fly(v: _Vehicle, barrier: threading.Barrier, starting: threading.Semaphore,
         router_pid: int) -> None:
    starting.acquire()
    try:
        v.launcher.run()
        v.end = (time.perf_counter(), cpu_s(router_pid))
        v.cpu1 = v.services_cpu_s()
    except Exception as exc:   # recorded: a K at which flights fail is where it broke
        v.error = f"{type(exc).__name__}: {exc}"
        barrier.abort()
    finally:
        if not v.released:
            starting.release()
        try:
            v.launcher.close()   # its children by pid: the sim logs its counts as it stops
        except Exception as exc:
            v.error = v.error or f"close: {exc}"


def _figures(cfg: Config, out: Path, k: int, prefixes: list[str], vehicles: list[_Vehicle],
             window: dict) -> dict:
    per = []
    for i, (prefix, v) in enumerate(zip(prefixes, vehicles)):
        late, slips = sim_log_counts(out / f"v{i}" / "sim.log")
        rts = round_trips(v.states, v.commands)
        flown = v.end[0] - v.states[0][0] if v.end and v.states else None
        cpu = v.cpu1 - v.cpu0 if v.cpu0 is not None and v.cpu1 is not None else None
        per.append({"prefix": prefix, "phase": v.launcher.phase.phase, "sim_s": v.launcher.sim_t,
                    "error": v.error, "steps": len(v.states), "late_steps": late,
                    "slips": slips, "round_trips": len(rts),
                    "round_trip_p50_ms": _pct(rts, 0.5) * 1e3,
                    "services_cpu_share": cpu / flown if cpu is not None and flown else None,
                    "first_state": v.states[0][0] if v.states else None, "_rts": rts})
    rts = [x for p in per for x in p.pop("_rts")]
    ends = [v.end for v in vehicles if v.end is not None]
    t1, cpu1 = max(ends) if ends else (None, None)
    wall = t1 - window["t0"] if t1 is not None and "t0" in window else None
    cpu = (cpu1 - window["cpu0"] if cpu1 is not None and window.get("cpu0") is not None
           else None)
    steps = sum(p["steps"] for p in per)
    late = sum(p["late_steps"] or 0 for p in per)
    firsts = [p["first_state"] for p in per if p["first_state"] is not None]
    shares = [p["services_cpu_share"] for p in per if p["services_cpu_share"] is not None]
    return {"k": k, "rate_hz": cfg.control.rate_hz, "vehicles": per,
            "errors": [p["error"] for p in per if p["error"]],
            "completed": sum(p["phase"] == "done" and p["error"] is None for p in per),
            "steps": steps, "late_steps": late, "late_share": late / steps if steps else None,
            "slips": sum(p["slips"] or 0 for p in per),
            "round_trip_ms": {"p50": _pct(rts, 0.5) * 1e3, "p99": _pct(rts, 0.99) * 1e3,
                              "n": len(rts)},
            "router_cpu_s": cpu, "wall_s": wall,
            "router_cpu_share": cpu / wall if cpu is not None and wall else None,
            "services_cpu_share": statistics.mean(shares) if shares else None,
            "start_spread_s": max(firsts) - min(firsts) if firsts else None}


def scale_sweep(cfg: Config, scenario: str, out: Path, ks: tuple[int, ...],
                stop_above: float, always: int = 0) -> list[dict]:
    """:func:`scale_flights` for each K in turn; past K = ``always``, until the first K whose
    late share is above ``stop_above``. A K whose flights failed ends the sweep."""
    results = []
    for k in ks:
        r = scale_flights(cfg, scenario, out / f"k{k}", k)
        results.append(r)
        if r["errors"] or r["late_share"] is None or (k >= always
                                                       and r["late_share"] > stop_above):
            break
    return results


def linear_fit(ks: list[int], ys: list[float]) -> tuple[float, float]:
    """(slope per vehicle, intercept) of a least-squares line; two points at least."""
    fit = statistics.linear_regression(ks, ys)
    return fit.slope, fit.intercept
