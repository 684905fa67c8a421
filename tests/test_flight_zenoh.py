"""``flatnav run`` over Zenoh, one process per service: same flight as in-process,
complete recording, replay, restarts, and no process left behind on any exit path."""
import json
import os
import re
import signal
import subprocess
import threading

import pytest

from services.manifest import load_manifest
from conftest import (Fault, flatnav_argv, processes_with, unique_prefix,
                      wait_until)
from flatnav_app.cli import main as flatnav_main
from flatnav.messages import (CONTROL_COMMAND, ESTIMATOR_STATE, SENSORS_ALTIMETER, SENSORS_IMU,
                              SIM_CAMERA, SIM_STATE, STATE_ESTIMATE, TOPICS, VIEW_TOPICS)
from services.mcap_log import McapLog, read_log, recorded_config

pytestmark = [pytest.mark.timeout(240), pytest.mark.integration]


def _env(prefix):
    env = {k: v for k, v in os.environ.items() if not k.startswith("ZENOH_")}
    env["FLATNAV_PREFIX"] = prefix
    return env


def _payloads(path, key):
    return [p for k, p, _, _ in read_log(path).records if k == key]


@pytest.fixture(scope="module")
def paper_flights(tmp_path_factory):
    """The paper mission over Zenoh (lockstep, separate processes) and in-process."""
    prefix = unique_prefix()
    zdir, idir = tmp_path_factory.mktemp("zenoh"), tmp_path_factory.mktemp("inproc")
    proc = subprocess.run(flatnav_argv("run", "--scenario", "paper", "--out", str(zdir)),
                          env=_env(prefix), capture_output=True, text=True, timeout=200)
    leftovers = processes_with(prefix)
    for pid in leftovers:   # never leave them behind, even when the assertion below fails
        os.kill(pid, signal.SIGKILL)
    assert flatnav_main(["run", "--inproc", "--quiet", "--scenario", "paper",
                         "--out", str(idir)]) == 0
    return {"proc": proc, "prefix": prefix, "zenoh": zdir, "inproc": idir, "leftovers": leftovers}


def test_zenoh_flight_completes_and_leaves_no_process(paper_flights):
    proc = paper_flights["proc"]
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "mission done" in proc.stdout
    assert paper_flights["leftovers"] == []
    metrics = json.loads((paper_flights["zenoh"] / "metrics.json").read_text())
    assert metrics["transport"] == "zenoh" and metrics["phase"] == "done"
    assert metrics["restarts"] == {}
    # the recorder's advanced subscriber saw no gap in any publisher's numbers
    assert metrics["missed_samples"] == {"total": 0, "by_topic": {}, "unknown": []}


def test_zenoh_states_are_identical_to_inproc(paper_flights):
    zkey = SIM_STATE.full_key(paper_flights["prefix"])
    zenoh_states = _payloads(paper_flights["zenoh"] / "flight.mcap", zkey)
    inproc_states = _payloads(paper_flights["inproc"] / "flight.mcap", SIM_STATE.full_key())
    assert len(zenoh_states) > 2000
    assert zenoh_states == inproc_states


def test_every_topic_is_recorded_with_its_schema(paper_flights):
    log = read_log(paper_flights["zenoh"] / "flight.mcap")
    assert log.truncated is None
    schemas = {k: s for k, _, _, s in log.records}
    prefix = paper_flights["prefix"]
    manifest = load_manifest()   # what the nodes of the sim endpoint publish, and nothing else
    keys = {k for e in manifest.nodes.values() for k in e.outputs}
    expected = {t.full_key(prefix): t.schema_name for t in TOPICS if t.key in keys}
    # a flight on the truth: no sensors, and the estimator idle (it publishes nothing)
    idle = {SENSORS_IMU, SENSORS_ALTIMETER, STATE_ESTIMATE, ESTIMATOR_STATE}
    expected = {k: v for k, v in expected.items() if k not in {t.full_key(prefix) for t in idle}}
    views = {t.full_key(prefix): t.schema_name for t in VIEW_TOPICS}   # the Foxglove views
    assert schemas == {**expected, **views} and len(expected) == 11
    assert schemas[SIM_CAMERA.full_key(prefix)] == "foxglove.RawImage"   # read back as sent
    assert recorded_config(log)[1] == prefix


@pytest.mark.parametrize("service", ["vision", "planner", "control"])
def test_replay_of_a_fresh_recording_matches(paper_flights, service, capsys):
    assert flatnav_main(["replay", str(paper_flights["zenoh"] / "flight.mcap"),
                         "--service", service]) == 0
    out = capsys.readouterr().out
    assert "outputs match the recording" in out and "MISMATCH" not in out


def test_replay_detects_an_altered_output(paper_flights, tmp_path, capsys):
    src = paper_flights["zenoh"] / "flight.mcap"
    log = read_log(src)
    config, prefix = recorded_config(log)
    key = CONTROL_COMMAND.full_key(prefix)
    altered = tmp_path / "altered.mcap"
    out = McapLog(altered, prefix, config=config)
    n = 0
    for k, payload, t, _ in log.records:
        if k == key:
            n += 1
            if n == 1500:   # one command, one thrust, 1 mN more
                msg = json.loads(payload)
                msg["thrust"][2] += 1e-3
                payload = json.dumps(msg, separators=(",", ":")).encode()
        out.write(k, payload, t)
    out.close()
    assert flatnav_main(["replay", str(altered), "--service", "control"]) == 1
    text = capsys.readouterr().out
    assert "message 1499: .thrust[2]" in text and "MISMATCH" in text


def test_replay_rejects_what_it_cannot_replay(tmp_path, capsys):
    assert flatnav_main(["replay", str(tmp_path / "missing.mcap"), "--service", "vision"]) == 2
    empty = tmp_path / "empty.mcap"
    McapLog(empty).close()
    assert flatnav_main(["replay", str(empty), "--service", "vision"]) == 2
    assert "no flatnav.config" in capsys.readouterr().err


def _watch_stderr(proc, lines):
    for line in proc.stderr:
        lines.append(line)


def test_ctrl_c_stops_every_process_and_finishes_the_file(tmp_path, spawn):
    """The file reads back and holds the flight, state after state, at least as far as the
    progress line seen before Ctrl-C (how far that is depends on the machine's load)."""
    prefix = unique_prefix()
    proc = spawn(flatnav_argv("run", "--scenario", "paper", "--out", str(tmp_path)),
                 _env(prefix), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    threading.Thread(target=_watch_stderr, args=(proc, lines), daemon=True).start()
    flying = re.compile(r"t = +([0-9.]+) s +phase (climb|search|plan|track)")

    def seen_t():
        return max((float(m.group(1)) for m in map(flying.search, list(lines)) if m),
                   default=0.0)
    assert wait_until(lambda: seen_t() >= 1.0, 120.0), "".join(lines)
    shown = seen_t()
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) == 130
    assert wait_until(lambda: processes_with(prefix) == [], 10.0)
    log = read_log(tmp_path / "flight.mcap")
    assert log.truncated is None
    cfg = recorded_config(log)[0]
    period = 1.0 / cfg["control"]["rate_hz"]
    times = [t for key, _, t, _ in log.records if key == SIM_STATE.full_key(prefix)]
    assert times[0] == 0.0 and times[-1] >= shown, (shown, times[-3:])
    assert max(b - a for a, b in zip(times, times[1:])) < 1.5 * period   # no state lost


def _fly_paper_killing(service, at_t, prefix, tmp_path, monkeypatch, **launcher_constants):
    """Fly ``paper`` under ``prefix`` with the launcher in this process; SIGKILL ``service``
    once, when the sim reaches ``at_t``. The run's metrics."""
    from services.scenarios import load_scenario, scenario_path
    from services import launcher

    monkeypatch.setenv("FLATNAV_PREFIX", prefix)
    for name, value in launcher_constants.items():
        monkeypatch.setattr(launcher, name, value)
    _, cfg = load_scenario("paper")
    return launcher.run_zenoh(cfg, str(scenario_path("paper")), tmp_path, progress=False,
                              on_progress=Fault(service, at_t))


def test_lockstep_stall_is_a_clear_error_and_stops_everything(tmp_path, monkeypatch):
    """A planner that hangs (SIGSTOP: alive, never answering) stalls the lockstep barrier:
    the launcher says so and cleans up (a killed one is restarted: tests/test_kill_matrix.py)."""
    import signal

    from services import launcher
    from services.launcher import LaunchError
    from services.scenarios import load_scenario, scenario_path

    prefix = unique_prefix()
    monkeypatch.setenv("FLATNAV_PREFIX", prefix)
    monkeypatch.setattr(launcher, "LOCKSTEP_TIMEOUT_S", 3.0)
    monkeypatch.setattr(launcher, "STOP_TIMEOUT_S", 2.0)
    _, cfg = load_scenario("paper")
    with pytest.raises(LaunchError, match="stalled at t = "):
        launcher.run_zenoh(cfg, str(scenario_path("paper")), tmp_path, progress=False,
                           on_progress=Fault("planner", 2.0, sig=signal.SIGSTOP))
    assert wait_until(lambda: processes_with(prefix) == [], 10.0)
    assert read_log(tmp_path / "flight.mcap").truncated is None


def test_a_killed_recorder_is_restarted_into_a_new_part(tmp_path, monkeypatch):
    """The first file reads back up to its last chunk; the restart records the rest."""
    prefix = unique_prefix()
    # killed at 10 s: the file keeps all but the recorder's last chunk (FLUSH_EVERY_MESSAGES)
    # and its backlog, what it had not yet received: the lockstep flight does not wait for
    # the recorder, and at a load of 10 its first part ended at 2.93 s (4.66 s in CI once).
    # That loss is the kill matrix's (docs/services.md); here: parts in order, none empty.
    metrics = _fly_paper_killing("recorder", 10.0, prefix, tmp_path, monkeypatch)
    assert metrics["phase"] == "done" and metrics["restarts"] == {"recorder": 1}
    assert metrics["recording_parts"] == ["flight.mcap", "flight.part1.mcap"]
    first, second = read_log(tmp_path / "flight.mcap"), read_log(tmp_path / "flight.part1.mcap")
    assert first.truncated and second.truncated is None
    key = SIM_STATE.full_key(prefix)
    t_first = [json.loads(p)["t"] for k, p, _, _ in first.records if k == key]
    t_second = [json.loads(p)["t"] for k, p, _, _ in second.records if k == key]
    assert t_first[0] == 0.0 and 0.0 < t_first[-1] < t_second[0] and t_second[-1] > 23.0
    assert wait_until(lambda: processes_with(prefix) == [], 10.0)


def test_lockstep_flies_on_through_a_control_crash(paper_flights, tmp_path, monkeypatch):
    """Control killed mid-track: restarted, it fetches the plan and gets the waiting state
    again; the flight is the one flown without the crash, state for state."""
    prefix = unique_prefix()
    metrics = _fly_paper_killing("control", 10.0, prefix, tmp_path, monkeypatch)
    assert metrics["phase"] == "done" and metrics["restarts"] == {"control": 1}
    states = _payloads(tmp_path / "flight.mcap", SIM_STATE.full_key(prefix))
    # the waiting state, sent once more to the restarted control, is recorded once
    assert states == _payloads(paper_flights["inproc"] / "flight.mcap", SIM_STATE.full_key())
    assert "took over the latest planner/plan" in (tmp_path / "control.log").read_text()
    assert wait_until(lambda: processes_with(prefix) == [], 10.0)
