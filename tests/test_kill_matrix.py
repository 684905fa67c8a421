"""The kill matrix: SIGKILL each service once in each phase (climb, search, track), in
lockstep and in real time. Lockstep: the flight is the one flown without a crash, state
for state. Real time: the mission completes within the bounds below. Double faults: the
recorder together with the nodes that restart from the bus's memory, and the router with
control, in lockstep.

Every flight is `short`. One flight per service and mode (its three kills in the same
flight, each waiting until the service is back), so the 42 cases take 14 flights. The
table of outcomes is in docs/services.md ("The kill matrix").
"""
import json
import os
import re

import msgspec
import pytest

from conftest import FIXTURES, Fault, processes_with, unique_prefix, wait_until
from flatnav.messages import SIM_STATE, VISION_TARGET
from services.manifest import load_manifest
from services.mcap_log import read_log
from services.scenarios import load_scenario, scenario_path

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

SERVICES = ("sim", "vision", "planner", "control", "memory", "recorder", "router")
# before services/memory, recorder+sim stalled (the restarted sim found no state and began
# again at t = 0), recorder+planner planned the mission again (1.83 m RMS off the first
# plan, 500 states more) and recorder+vision flew 1801 states differently (by 1e-11)
DOUBLE_FAULTS = (("recorder", "sim"), ("recorder", "vision"), ("recorder", "planner"),
                 ("router", "control"))
SHORT = str(FIXTURES / "short.toml")   # `paper` with the path in 10 s: tracked from 5.8 s
KILL_AT_S = {"climb": 2.0, "search": 5.1, "track": 10.0}   # sim time of each kill
# Real time, per service: (RMS, max) horizontal error against the planned path, m: the
# recovery issue's real-time target. A dead control or router stops the commands (the
# restart), the vehicle levels and sinks on its own meanwhile (sim.link_loss_s), and the
# transition of flatnav/rejoin.py takes it back onto the plan. Measured on a quiet machine
# on 2026-12-20: control 0.0009 m / 0.0052 m (restarted within the link-loss time), router
# 0.095 m / 0.178 m; before the transition 1.59-3.86 m RMS, 3.0-7.2 m max (control) and
# 0.11 m / 0.21 m (router); the others stay within 0.3 mm as without a kill.
REALTIME_BOUNDS = {"control": (0.2, 0.6), "router": (0.2, 0.6)}
QUIET_BOUNDS = (0.01, 0.02)
# A restarted vision publishes again within this long of its kill, s (its start-up and the
# next frame)
VISION_BACK_S = 2.0


def _fly_killing(services, scenario, tmp_path, realtime):
    """Fly ``scenario`` with the launcher in this process; SIGKILL each of ``services`` (a
    name or a tuple of names, killed at the same progress message) once at each time of
    KILL_AT_S, when it is up. (metrics, prefix, phases seen at the kills)."""
    from services import launcher
    from services.processes import clean_env

    prefix = unique_prefix()
    kills = [Fault(s, *KILL_AT_S.values())
             for s in ((services,) if isinstance(services, str) else services)]
    env = {**clean_env(os.environ), "FLATNAV_PREFIX": prefix}
    _, cfg = load_scenario(scenario)
    metrics = launcher.run_zenoh(cfg, str(scenario_path(scenario)), tmp_path, realtime=realtime,
                                 progress=False, env=env,
                                 on_progress=lambda *a: [kill(*a) for kill in kills])
    assert wait_until(lambda: processes_with(prefix) == [], 10.0)
    phases = {tuple(phase for _, phase in k.fired) for k in kills}
    assert len(phases) == 1, phases   # each kill of a double fault in the same phase
    return metrics, prefix, list(phases.pop())


def _payloads(out, topic, prefix):
    """Every recorded payload of ``topic``, parts in order."""
    key = topic.full_key(prefix)
    return [p for part in sorted(out.glob("flight*.mcap"))
            for k, p, _, _ in read_log(part).records if k == key]


def _states(out, prefix):
    """Every recorded sim/state payload. A resumed sim, or one that resends after a
    restart, sends its waiting state again: the recorder records it once."""
    return _payloads(out, SIM_STATE, prefix)


@pytest.fixture(scope="module")
def undisturbed(tmp_path_factory):
    from services.inproc import run_inproc

    out = tmp_path_factory.mktemp("undisturbed")
    run_inproc(load_scenario(SHORT)[1], out, progress=False)
    return _states(out, "flatnav")


@pytest.mark.parametrize("service", SERVICES)
def test_lockstep_flight_is_unchanged_by_a_kill_in_each_phase(service, undisturbed, tmp_path):
    metrics, prefix, phases = _fly_killing(service, SHORT, tmp_path, False)
    print(f"lockstep {service}: wall {metrics['wall_s']:.1f} s, restarts {metrics['restarts']}")
    assert phases == ["climb", "search", "track"]
    assert metrics["phase"] == "done" and metrics["restarts"] == {service: 3}
    flown = _states(tmp_path, prefix)
    # every state of the flight in the files, once: a killed recorder's unwritten messages
    # are taken from its journal into the next part (services/recorder/journal.py)
    assert flown == undisturbed
    if service == "recorder":
        assert metrics["recording_parts"] == ["flight.mcap"] + [f"flight.part{i}.mcap"
                                                                 for i in (1, 2, 3)]
        recovered = [int(n) for n in re.findall(r"journal: (\d+) messages its recorder",
                                                "".join(p.read_text() for p in
                                                        tmp_path.glob("recorder*.log")))]
        print(f"recovered from the journals: {recovered}")
        assert len(recovered) == 3 and not list(tmp_path.glob("*.journal"))


@pytest.mark.parametrize("services", DOUBLE_FAULTS, ids="+".join)
def test_lockstep_flight_is_unchanged_by_two_kills_at_once_in_each_phase(services, undisturbed,
                                                                          tmp_path):
    metrics, prefix, phases = _fly_killing(services, SHORT, tmp_path, False)
    assert phases == ["climb", "search", "track"]
    assert metrics["phase"] == "done" and metrics["restarts"] == {s: 3 for s in services}
    assert _states(tmp_path, prefix) == undisturbed


@pytest.mark.serial
@pytest.mark.parametrize("service", SERVICES)
def test_realtime_mission_completes_through_a_kill_in_each_phase(service, tmp_path):
    metrics, prefix, phases = _fly_killing(service, SHORT, tmp_path, True)
    assert phases == ["climb", "search", "track"]
    assert metrics["phase"] == "done" and metrics["restarts"] == {service: 3}
    if service == "vision":   # a target every frame, detected or not, but after each kill
        times = [msgspec.json.decode(p)["t"] for p in _payloads(tmp_path, VISION_TARGET, prefix)]
        gaps = [b - a for a, b in zip(times, times[1:])]
        print(f"realtime vision: its 3 longest gaps {sorted(gaps)[-3:]} s")
        assert sum(g > 0.2 for g in gaps) >= 3, "a kill left no gap: was vision killed?"
        assert max(gaps) <= VISION_BACK_S, f"vision published again only after {max(gaps):.2f} s"
    rms, worst = REALTIME_BOUNDS.get(service, QUIET_BOUNDS)
    print(f"realtime {service}: rms {metrics['rms_xy_m']:.4g} m, max {metrics['max_xy_m']:.4g} m, "
          f"image {metrics['rms_image_px']:.3g} px, wall {metrics['wall_s']:.1f} s, "
          f"missed {metrics['missed_samples']}")
    assert metrics["rms_xy_m"] <= rms and metrics["max_xy_m"] <= worst, metrics
    if service == "router":   # in real time nothing waits: what flowed while it was down is
        # recovered from the publishers' caches (seconds of each topic), and what could not be
        # would be counted exactly: the states absent from the file (the sim's period, 10 ms,
        # numbers them). Before the second tries and the caches sized by payload (16
        # samples), 33-39 states were lost here and counted.
        steps = sorted(round(json.loads(p)["t"] * 100) for p in _states(tmp_path, prefix))
        absent = steps[-1] - steps[0] + 1 - len(set(steps))
        missed = metrics["missed_samples"]["by_topic"].get("sim/state", 0)
        print(f"sim/state: {missed} reported missed, {absent} absent from the file")
        assert missed == absent == 0, metrics


# 20 router restarts in one lockstep flight of the short scenario (docs/services.md, the kill matrix): 17 kills
# spread over the flight, 3 of them followed by a second: the router killed again the moment
# the launcher has it listening again, while the nodes reconnect (that stalled a flight
# once). How many nodes were back then is printed, not asserted: it is the launcher's view of
# the liveliness tokens, which a warm spare's restart (milliseconds) can outrun, so that the
# tokens of the dead router's session still count (measured: [7, 7, 7] and [7, 7, 0] of 7).
ROUTER_KILLS_AT_S = tuple(0.5 + 0.9 * i for i in range(17))
KILLED_AGAIN_AT = {2, 8, 14}   # indexes into ROUTER_KILLS_AT_S


def test_lockstep_flight_is_whole_through_20_router_restarts(undisturbed, tmp_path,
                                                             monkeypatch):
    import threading

    from services import launcher
    from services.processes import clean_env

    monkeypatch.setattr(launcher, "ROUTER_RESTARTS", 20)
    prefix = unique_prefix()
    again: list[threading.Thread] = []
    killed_again: list[int] = []   # at each second kill, how many nodes the launcher saw alive
    stop = threading.Event()

    def kill_again(launcher_, first):
        """Once the launcher has a new router listening (its next spare is up), kill it."""
        h = launcher_.harness
        old_spare = h._spare
        ok = wait_until(lambda: stop.is_set() or (h.router_proc is not first and h._spare
                                                  is not old_spare and h._spare is not None),
                        30.0, 0.001)
        proc = h.router_proc
        if ok and not stop.is_set() and proc.poll() is None:
            proc.kill()
            killed_again.append(len(h.alive))

    def action(launcher_, proc, t):
        index = len(fault.fired) - 1
        proc.kill()
        if index in KILLED_AGAIN_AT:
            again.append(threading.Thread(target=kill_again, args=(launcher_, proc)))
            again[-1].start()

    fault = Fault("router", *ROUTER_KILLS_AT_S, action=action)
    launcher_nodes = load_manifest().names
    env = {**clean_env(os.environ), "FLATNAV_PREFIX": prefix}
    _, cfg = load_scenario(SHORT)
    try:
        metrics = launcher.run_zenoh(cfg, SHORT, tmp_path,
                                     progress=False, env=env, on_progress=fault)
    finally:
        stop.set()
        for thread in again:
            thread.join(10)
    assert wait_until(lambda: processes_with(prefix) == [], 10.0)
    flown = _states(tmp_path, prefix)
    print(f"20 router restarts: wall {metrics['wall_s']:.1f} s, kills at {fault.fired}, "
          f"killed again with {killed_again} of {len(launcher_nodes)} nodes seen alive, "
          f"{len(flown)} states, missed {metrics['missed_samples']}")
    assert len(fault.fired) == len(ROUTER_KILLS_AT_S) and len(killed_again) == 3
    assert metrics["phase"] == "done" and metrics["restarts"] == {"router": 20}
    assert flown == undisturbed   # every state of the flight, each once
    assert metrics["missed_samples"] == {"total": 0, "by_topic": {}, "unknown": []}
