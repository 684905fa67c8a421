"""The tools behind ``flatnav bench`` and the speed work: recording diff, jitter, RSS, the
recorder under load, start-up times."""

import math
import os
import subprocess
import sys

import pytest

from flatnav.messages import CONTROL_COMMAND, SIM_STATE, ControlCommand, RefPoint, encode
from flatnav.state import VehicleState
from services import mcap_diff
from services.bench.runs import (BARE_NAME, peak_rss_mib, period_jitter, recorder_load,
                                     startup_times)
from services.mcap_log import McapLog, read_log

PREFIX = "flatnav"


def _state(t: float, x: float = 0.0) -> VehicleState:
    return VehicleState.at_rest(t, x, 0.0, 15.0)


def _record(path, states, commands=0):
    log = McapLog(path, PREFIX)
    for s in states:
        log.write(SIM_STATE.full_key(PREFIX), encode(s), s.t)
    for i in range(commands):
        cmd = ControlCommand(t=i * 0.01, u=[9.81, 0.0, 0.0, 0.0], thrust=[1.6] * 4,
                             ref=RefPoint(x=0.0, y=0.0, z=15.0, yaw=0.0), mode="hover",
                             saturated=False)
        log.write(CONTROL_COMMAND.full_key(PREFIX), encode(cmd), cmd.t)
    log.close()


def test_mcap_diff_finds_identical_recordings_equal(tmp_path):
    states = [_state(i * 0.01, 0.1 * i) for i in range(50)]
    _record(tmp_path / "a.mcap", states, commands=5)
    _record(tmp_path / "b.mcap", states)
    assert mcap_diff.main([str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap")]) == 0


def test_mcap_diff_reports_the_first_difference_and_its_size(tmp_path, capsys):
    states = [_state(i * 0.01, 0.1 * i) for i in range(50)]
    changed = list(states)
    changed[17] = _state(0.17, 1.7 + 1e-12)
    _record(tmp_path / "a.mcap", states)
    _record(tmp_path / "b.mcap", changed)
    a = mcap_diff.topic_payloads(tmp_path / "a.mcap", SIM_STATE.key)
    b = mcap_diff.topic_payloads(tmp_path / "b.mcap", SIM_STATE.key)
    r = mcap_diff.compare(a, b, SIM_STATE.key)
    assert not r["equal"] and r["identical"] == 49 and r["first_difference"] == 17
    assert r["max_abs_difference"]["x"] == pytest.approx(1e-12, rel=1e-3)
    assert r["max_abs_difference"]["y"] == 0.0
    assert mcap_diff.main([str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap")]) == 1
    assert "first difference at message 17" in capsys.readouterr().out


def test_mcap_diff_counts_a_missing_message_as_a_difference(tmp_path):
    states = [_state(i * 0.01) for i in range(10)]
    _record(tmp_path / "a.mcap", states)
    _record(tmp_path / "b.mcap", states[:-1])
    assert mcap_diff.main([str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap")]) == 1


def test_mcap_diff_usage_error_for_a_missing_file(tmp_path, capsys):
    assert mcap_diff.main([str(tmp_path / "none.mcap"), str(tmp_path / "none.mcap")]) == 2
    assert "no such recording" in capsys.readouterr().err


def test_period_jitter_of_known_intervals():
    period = 0.01
    arrivals, t = [0.0], 0.0
    for i in range(100):   # every interval 10 ms, except one of 13 ms and one of 8 ms
        t += period + (0.003 if i == 40 else -0.002 if i == 70 else 0.0)
        arrivals.append(t)
    j = period_jitter(arrivals, period)
    assert j["n"] == 100
    assert j["p50_ms"] == pytest.approx(0.0, abs=1e-9)
    assert j["p99_ms"] == pytest.approx(3.0, abs=1e-6)   # the largest deviation of 100


def test_period_jitter_without_intervals_is_nan():
    for arrivals in ([], [1.0]):
        j = period_jitter(arrivals, 0.01)
        assert j["n"] == 0 and math.isnan(j["p50_ms"]) and math.isnan(j["p99_ms"])


@pytest.mark.flight
def test_peak_rss_of_a_live_and_a_finished_process():
    me = peak_rss_mib(os.getpid())
    assert me is not None and me > 1.0
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait(timeout=60)
    assert peak_rss_mib(proc.pid) is None


@pytest.mark.integration
@pytest.mark.timeout(180)
def test_the_recorder_records_every_message_of_a_replayed_load(tmp_path):
    _record(tmp_path / "src.mcap", [_state(i * 0.01, 0.01 * i) for i in range(300)],
            commands=300)
    r = recorder_load(tmp_path / "src.mcap", speed=50.0, out=tmp_path)
    assert r["offered"] == 600
    assert r["recorded"] == 600 and r["drops"] == 0
    got = [p for k, p, _, _ in read_log(tmp_path / "load.mcap").records
           if k == SIM_STATE.full_key(PREFIX)]
    assert got == mcap_diff.topic_payloads(tmp_path / "src.mcap", SIM_STATE.key)


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_startup_times_cover_every_service_and_the_bare_child():
    r = startup_times(repeat=1)
    assert {BARE_NAME, "sim", "vision", "planner", "control", "recorder"} <= set(r["startup_s"])
    assert all(0.0 < s < 60.0 for s in r["startup_s"].values())
    assert r["bare_rss_mib"] > 1.0


def test_every_benchmark_takes_the_repetitions_and_the_shared_context():
    import inspect

    from flatnav_app.bench import BENCHMARKS

    for bench in BENCHMARKS:
        assert list(inspect.signature(bench).parameters)[:2] == ["repeat", "ctx"], bench.__name__


def test_a_campaign_whose_seeds_give_other_rows_on_more_workers_is_flagged(tmp_path,
                                                                           monkeypatch):
    from flatnav_app import bench_campaign as bc

    def cost(workers, per_worker, out, scenario, seed):   # seed 1000's row changes with workers
        return {"workers": workers, "runs": workers * per_worker, "wall_s": 10.0,
                "runs_per_minute": 6.0 * workers, "mean_run_s": 9.0, "busy_share": 0.9,
                "rows": [{"seed": seed + i, "rms_xy_m": workers} for i in range(workers)]}

    monkeypatch.setattr(bc, "campaign_cost", cost)
    monkeypatch.setattr(bc, "task_overhead", lambda n, m: {
        "per_task_s": 0.002, "round_trip_s": 0.004, "tasks": n, "round_trips": m})
    rows = {r["name"]: r for r in bc.bench_campaign(1, {"tmp": tmp_path, "quick": True})}
    assert rows["campaign_rows_differ"]["ok"] is False
    assert rows["campaign_2_workers"]["value"] == 12.0
    assert "2.00x the one worker's rate" in rows["campaign_2_workers"]["detail"]
    assert rows["campaign_task_overhead"]["value"] == 2.0   # ms
