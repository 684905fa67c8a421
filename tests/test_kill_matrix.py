"""The kill matrix: SIGKILL each service once in each phase (climb, search, track), in
lockstep and in real time. Lockstep: the flight is the one flown without a crash, state
for state. Real time: the mission completes within the bounds below.

One flight per service and mode (its three kills in the same flight, each waiting until
the service is back), so the 36 cases take 12 flights. The table of outcomes is in
docs/services.md ("The kill matrix").
"""
import os
import re

import pytest

from conftest import FIXTURES, Fault, processes_with, unique_prefix, wait_until
from flatnav.messages import SIM_STATE
from services.mcap_log import read_log
from services.scenarios import load_scenario, scenario_path

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

SERVICES = ("sim", "vision", "planner", "control", "recorder", "router")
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


def _fly_killing(service, scenario, tmp_path, realtime):
    """Fly ``scenario`` with the launcher in this process; SIGKILL ``service`` once at each
    time of KILL_AT_S, when it is up. (metrics, prefix, phases seen at the kills)."""
    from services import launcher
    from services.processes import clean_env

    prefix = unique_prefix()
    kill = Fault(service, *KILL_AT_S.values())
    env = {**clean_env(os.environ), "FLATNAV_PREFIX": prefix}
    _, cfg = load_scenario(scenario)
    metrics = launcher.run_zenoh(cfg, str(scenario_path(scenario)), tmp_path, realtime=realtime,
                                 progress=False, env=env, on_progress=kill)
    assert wait_until(lambda: processes_with(prefix) == [], 10.0)
    return metrics, prefix, [phase for _, phase in kill.fired]


def _states(out, prefix):
    """Every recorded sim/state payload, parts in order. A resumed sim, or one that resends
    after a restart, sends its waiting state again: the recorder records it once."""
    key = SIM_STATE.full_key(prefix)
    payloads = []
    for part in sorted(out.glob("flight*.mcap")):
        payloads += [p for k, p, _, _ in read_log(part).records if k == key]
    return payloads


@pytest.fixture(scope="module")
def undisturbed(tmp_path_factory):
    from services.inproc import run_inproc

    out = tmp_path_factory.mktemp("undisturbed")
    run_inproc(load_scenario("paper")[1], out, progress=False)
    return _states(out, "flatnav")


@pytest.mark.parametrize("service", SERVICES)
def test_lockstep_flight_is_unchanged_by_a_kill_in_each_phase(service, undisturbed, tmp_path):
    metrics, prefix, phases = _fly_killing(service, "paper", tmp_path, False)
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


@pytest.mark.parametrize("service", SERVICES)
def test_realtime_mission_completes_through_a_kill_in_each_phase(service, tmp_path):
    metrics, _, phases = _fly_killing(service, str(FIXTURES / "short.toml"), tmp_path, True)
    assert phases == ["climb", "search", "track"]
    assert metrics["phase"] == "done" and metrics["restarts"] == {service: 3}
    rms, worst = REALTIME_BOUNDS.get(service, QUIET_BOUNDS)
    print(f"realtime {service}: rms {metrics['rms_xy_m']:.4g} m, max {metrics['max_xy_m']:.4g} m, "
          f"image {metrics['rms_image_px']:.3g} px, wall {metrics['wall_s']:.1f} s")
    assert metrics["rms_xy_m"] <= rms and metrics["max_xy_m"] <= worst, metrics
