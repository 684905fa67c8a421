"""Faults in a `--realtime` flight (docs/services.md, faults in real time): a rogue client, the router SIGKILLed and
restarted, control SIGKILLed. The launcher flies in this process (as in
tests/test_kill_matrix.py); the fault is injected from its progress callback, and what it
did is read from the recording and the sim's log (services/sim/node.py logs every gap
without a fresh command). The figures are printed (pytest -s) for docs/services.md.
"""
import os
import re
import signal
import socket
import threading
import time

import msgspec
import pytest

from conftest import FIXTURES, Fault, processes_with, unique_prefix, wait_until
from flatnav.messages import (CONTROL_COMMAND, SIM_ALTIMETER, ControlCommand, RefPoint, encode,
                              liveliness_key)
from services.mcap_log import read_log
from services.scenarios import load_scenario, scenario_path
from services.zenoh_bus import ZenohBus, ZenohConfigError, ZenohSettings, open_session

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

SCENARIO = str(FIXTURES / "short.toml")
FAULT_AT_S = 9.0          # sim time of the fault: tracking the path
# (RMS, max) horizontal error of a flight the rogue must leave as it was, m: undisturbed,
# `short` in real time tracks within 0.3 mm (the kill matrix's quiet rows); measured with
# the rogue 0.75 mm / 1.1 mm on a quiet machine (33 to 55 mm RMS at a load of 5-10, from
# late commands, none forged: the serial pass runs alone); the forged commands
# made 14 mm / 33 mm on a quiet one
QUIET = (0.005, 0.01)
DOWN_S = 0.7              # the router stays dead this long before its restart
# A killed control is held back this long before its restart, so that with its start-up
# (0.4-0.65 s here on 2026-12-22) commands are out about 0.9-1.1 s: the 0.7 s and a
# margin. Held back 0.7 s, the gap was 1.12-1.36 s, and at 1.36 s (1 of 4 runs, the code
# before and after 2026-12-22 alike) the flight missed the target: 0.36 m RMS, 1.18 m max.
CONTROL_HELD_S = 0.45
# (RMS, max) horizontal error against the planned path of a flight through a gap of about
# 0.7-1 s at FAULT_AT_S, m: the path brakes hard there (0.35 rad of tilt) while the vehicle
# levels and coasts; the transition of flatnav/rejoin.py takes it back. The recovery issue's
# real-time target, for the router's restart, a control killed and held back (CONTROL_HELD_S,
# then its start-up) and a control frozen 0.7 s. Measured on a quiet machine, 3 runs
# each (2026-12-20): router 0.085 m / 0.287 m, control killed 0.084-0.096 m / 0.287 m,
# frozen 0.068-0.069 m / 0.255-0.261 m. Before the transition (the paper's law alone):
# router 1.76-2.81 m RMS, 3.15-5.10 m max over 5 runs at a load of 2.5-12; and before the
# transitions were rate-limited, a restarted control fell behind its states in 1 of 4 runs
# (10.5 m RMS).
RECOVERY_BOUNDS = (0.2, 0.6)
MAX_TILT_DEG = 60.0
LOST = re.compile(r"no fresh command since t = ([\d.]+) s: levelling and descending at "
                  r"t = ([\d.]+) s")
BACK = re.compile(r"commands back at t = ([\d.]+) s: (\d+) steps without a fresh command "
                  r"\(since t = ([\d.]+) s\); meanwhile drifted ([\d.]+) m horizontally, tilt "
                  r"([\d.]+) -> ([\d.]+) rad, vz (-?[\d.]+) m/s")
ZERO = ControlCommand(t=0.0, u=[0.0] * 4, thrust=[0.0] * 4,
                      ref=RefPoint(x=0.0, y=0.0, z=15.0, yaw=0.0), mode="track",
                      saturated=False)


def _fly(tmp_path, fault):
    """Fly short.toml in real time; ``fault(launcher, t)`` once sim time reaches FAULT_AT_S."""
    from services import launcher
    from services.processes import clean_env

    prefix = unique_prefix()
    once = Fault(None, FAULT_AT_S, action=lambda launcher, _proc, t: fault(launcher, t))
    env = {**clean_env(os.environ), "FLATNAV_PREFIX": prefix}
    metrics = launcher.run_zenoh(load_scenario(SCENARIO)[1], str(scenario_path(SCENARIO)),
                                 tmp_path, realtime=True, progress=False, env=env,
                                 on_progress=once)
    assert wait_until(lambda: processes_with(prefix) == [], 10.0)
    assert once.fired, f"the flight never reached the fault: {metrics['phase_detail']}"
    return metrics, prefix, once.fired[0][0]


def _gap(tmp_path, fault_t):
    """(lost, back) matches of the sim's log: the gap without a fresh command that follows
    the fault (a loaded machine can make others, e.g. at the start)."""
    text = (tmp_path / "sim.log").read_text()
    lost = [m for m in LOST.finditer(text) if float(m[1]) >= fault_t - 0.2]
    back = [m for m in BACK.finditer(text) if float(m[3]) >= fault_t - 0.2]
    assert lost and back, text[-2000:]
    return lost[0], back[0]


def _error_when_back(tmp_path, prefix, t_back):
    """Horizontal error to the planned path (planner/plan's reference) at the first recorded
    state of t >= t_back, m."""
    from flatnav.reference import ReferenceTrajectory
    from services.mcap_log import load_messages

    msgs = load_messages(tmp_path / "flight.mcap", prefix)
    planned = ReferenceTrajectory.from_plan_message(msgs["planner/plan"][0])
    s = next(s for s in msgs["sim/state"] if s.t >= t_back - 1e-9)
    r = planned.sample(s.t)
    return ((s.x - r.x[0]) ** 2 + (s.y - r.y[0]) ** 2) ** 0.5


class Rogue(threading.Thread):
    """Forges zero-thrust commands with the times of the next states (it learns them from
    ``sim/altimeter``, which vision's credentials may read), as in the issue."""

    def __init__(self, endpoint, prefix, credentials):
        super().__init__(daemon=True)
        self.endpoint, self.prefix, self.credentials = endpoint, prefix, credentials
        self.stop, self.forged, self.refused = threading.Event(), set(), []
        self.error: BaseException | None = None

    def run(self):
        try:
            try:
                open_session(ZenohSettings.from_env({"ZENOH_CONNECT": self.endpoint})).close()
            except ZenohConfigError as exc:
                self.refused.append(str(exc))
            env = {"ZENOH_CONNECT": self.endpoint, **self.credentials.env("vision")}
            bus = ZenohBus(open_session(ZenohSettings.from_env(env)), self.prefix, "rogue")
            times = []
            bus.subscribe(SIM_ALTIMETER, lambda m: times.append(m.t))
            try:
                while not self.stop.is_set() and len(self.forged) < 300:
                    bus.spin(timeout=0.05)
                    if times:
                        for k in range(1, 8):   # the states of the next frame period
                            cmd = msgspec.structs.replace(ZERO, t=round(times[-1] + k * 0.01, 3))
                            self.forged.add(encode(cmd))
                            bus.publish(CONTROL_COMMAND, cmd)
            finally:
                bus.close()
        except BaseException as exc:   # reported by the test
            self.error = exc


def test_a_rogue_client_is_refused_and_changes_nothing(tmp_path, monkeypatch):
    rogues = []

    def start_rogue(launcher, t):
        rogue = Rogue(launcher.harness.endpoint, launcher.prefix, launcher.harness.credentials)
        rogues.append(rogue)
        rogue.start()

    try:
        metrics, prefix, _ = _fly(tmp_path, start_rogue)
    finally:
        for r in rogues:
            r.stop.set()
            r.join(10)
    rogue = rogues[0]
    assert rogue.error is None, rogue.error
    assert rogue.refused, "a client without credentials got a session"
    key = CONTROL_COMMAND.full_key(prefix)
    recorded = [p for k, p, _, _ in read_log(tmp_path / "flight.mcap").records if k == key]
    print(f"rogue: {len(rogue.forged)} forged commands sent; recorded commands "
          f"{len(recorded)}, forged among them {len(rogue.forged & set(recorded))}; "
          f"rms {metrics['rms_xy_m'] * 1e3:.3f} mm, max {metrics['max_xy_m'] * 1e3:.3f} mm")
    assert len(rogue.forged) >= 200
    assert metrics["phase"] == "done"
    assert not rogue.forged & set(recorded)
    assert not any(msgspec.json.decode(p)["thrust"] == [0.0] * 4 for p in recorded)
    assert metrics["rms_xy_m"] <= QUIET[0] and metrics["max_xy_m"] <= QUIET[1], metrics


def test_router_sigkilled_and_restarted_mid_flight(tmp_path, monkeypatch):
    seen = {}

    def kill_router(launcher, t):
        harness, proc = launcher.harness, launcher.harness.router_proc
        names = set(launcher.manifest.names)
        host, port = harness.endpoint.split("/", 1)[1].rsplit(":", 1)
        address = (host, int(port))
        restart = harness.restart_router

        def restart_late():   # down for about a second, as in the issue (a warm spare is
            time.sleep(DOWN_S)   # up in tens of ms: the watchdog would not even engage)
            restart()

        monkeypatch.setattr(harness, "restart_router", restart_late)
        seen["kill"] = time.monotonic()
        proc.kill()

        def listening():
            try:
                socket.create_connection(address, 0.1).close()
                return True
            except OSError:
                return False

        def watch():   # the restarted router listening, then every service's token on it
            session = harness.bus._session
            while time.monotonic() - seen["kill"] < 10.0:
                if "restarted" not in seen and proc.poll() is not None and listening():
                    seen["restarted"] = time.monotonic()
                if "restarted" in seen:
                    live = {str(r.ok.key_expr).rsplit("/", 1)[1] for r in session.liveliness()
                            .get(liveliness_key("*", launcher.prefix), timeout=0.5) if r.ok}
                    if names <= live:
                        seen["back"] = time.monotonic()
                        return
                time.sleep(0.02)

        threading.Thread(target=watch, daemon=True).start()

    metrics, prefix, fault_t = _fly(tmp_path, kill_router)
    lost, back = _gap(tmp_path, fault_t)
    error = _error_when_back(tmp_path, prefix, float(back[1]))
    steps, drift, tilt0, tilt1, vz = (int(back[2]), float(back[4]), float(back[5]),
                                      float(back[6]), float(back[7]))
    restart_s = seen["restarted"] - seen["kill"]
    back_s = seen.get("back", float("inf")) - seen["kill"]
    print(f"router: restarted after {restart_s:.2f} s, every service back after {back_s:.2f} s; "
          f"{steps} steps without a fresh command (failsafe from t = {lost[2]} s); drift "
          f"{drift:.3f} m, tilt {tilt0:.4f} -> {tilt1:.4f} rad, vz {vz:.2f} m/s; error when "
          f"back {error:.3f} m; flight rms "
          f"{metrics['rms_xy_m']:.3f} m, max {metrics['max_xy_m']:.3f} m")
    assert metrics["phase"] == "done" and metrics["restarts"] == {"router": 1}
    assert restart_s <= 1.0 and back_s <= 3.0
    # levelling and descending, not a frozen stick (which holds the last command's tilt)
    assert tilt1 <= 0.6 * tilt0 and vz < 0.0
    assert metrics["rms_xy_m"] <= RECOVERY_BOUNDS[0], metrics["rms_xy_m"]
    assert metrics["max_xy_m"] <= RECOVERY_BOUNDS[1], metrics["max_xy_m"]
    assert metrics["max_tilt_deg"] < MAX_TILT_DEG


def test_control_sigkilled_mid_flight_gives_a_failsafe_within_0_3_s(tmp_path, monkeypatch):
    def kill_control(launcher, t):
        spawn = launcher._spawn

        def spawn_late(name):   # held back: a restarted control is up in about 0.26 s on a
            if name == "control":   # quiet machine, about sim.link_loss_s: no failsafe
                time.sleep(CONTROL_HELD_S)
            spawn(name)

        monkeypatch.setattr(launcher, "_spawn", spawn_late)
        launcher.children["control"].proc.kill()

    metrics, prefix, fault_t = _fly(tmp_path, kill_control)
    lost, back = _gap(tmp_path, fault_t)
    error = _error_when_back(tmp_path, prefix, float(back[1]))
    last_t, failsafe_t = float(lost[1]), float(lost[2])
    print(f"control: killed near t = {fault_t:.3f} s; last command t = {last_t:.3f} s, "
          f"failsafe at t = {failsafe_t:.3f} s ({failsafe_t - last_t:.3f} s later); commands "
          f"back at t = {back[1]} s after {back[2]} steps, error then {error:.3f} m; flight "
          f"rms {metrics['rms_xy_m']:.3f} m, max {metrics['max_xy_m']:.3f} m")
    from services.mcap_log import load_messages

    after = [c for c in load_messages(tmp_path / "flight.mcap", prefix)["control/command"]
             if float(back[1]) - 0.5 <= c.t <= float(back[1]) + 1.0]
    # the restarted control has the plan before it commands a state (services/runtime.py)
    assert after and all(c.mode in ("track", "rejoin") for c in after), [c.mode for c in after]
    assert last_t >= fault_t - 0.2           # the gap is the kill's
    assert failsafe_t - last_t <= 0.3
    assert metrics["phase"] == "done" and metrics["restarts"] == {"control": 1}
    assert metrics["rms_xy_m"] <= RECOVERY_BOUNDS[0], metrics["rms_xy_m"]
    assert metrics["max_xy_m"] <= RECOVERY_BOUNDS[1], metrics["max_xy_m"]
    assert metrics["max_tilt_deg"] < MAX_TILT_DEG


def test_control_frozen_for_0_7_s_recovers_onto_the_planned_path(tmp_path, monkeypatch):
    """SIGSTOP then SIGCONT 0.7 s later (a stalled process, as the issue measured): the
    vehicle levels on its own, then control's first state starts the transition."""
    frozen = {}

    def freeze_control(launcher, t):
        pid = launcher.children["control"].proc.pid
        os.kill(pid, signal.SIGSTOP)
        frozen["pid"] = pid
        timer = threading.Timer(DOWN_S, os.kill, (pid, signal.SIGCONT))
        timer.start()
        frozen["timer"] = timer

    try:
        metrics, prefix, fault_t = _fly(tmp_path, freeze_control)
    finally:
        if "timer" in frozen:       # never leave a stopped process behind
            frozen["timer"].join(5.0)
            try:
                os.kill(frozen["pid"], signal.SIGCONT)
            except ProcessLookupError:
                pass
    lost, back = _gap(tmp_path, fault_t)
    error = _error_when_back(tmp_path, prefix, float(back[1]))
    print(f"control frozen at t = {fault_t:.3f} s: commands back at t = {back[1]} s after "
          f"{back[2]} steps, error then {error:.3f} m; flight rms {metrics['rms_xy_m']:.3f} m, "
          f"max {metrics['max_xy_m']:.3f} m")
    assert metrics["phase"] == "done" and metrics["restarts"] == {}
    assert metrics["rms_xy_m"] <= RECOVERY_BOUNDS[0], metrics["rms_xy_m"]
    assert metrics["max_xy_m"] <= RECOVERY_BOUNDS[1], metrics["max_xy_m"]
    assert metrics["max_tilt_deg"] < MAX_TILT_DEG
