"""Whole missions in one process (issue: flight): the figures the issue asks for,
measured from the recorded flight.mcap."""
import math

import pytest

from flatnav.messages import SIM_STATE, TOPICS
from services.scenarios import load_scenario
from services.inproc import run_inproc
from services.mcap_log import iter_payloads


def _fly(tmp_path_factory, name):
    out = tmp_path_factory.mktemp(name)
    return out, run_inproc(load_scenario(name)[1], out, progress=False)


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    return _fly(tmp_path_factory, "paper")


def test_paper_tracking(paper):
    _, m = paper
    assert m["phase"] == "done"
    assert m["rms_xy_m"] <= 0.005 and m["max_xy_m"] <= 0.015
    assert m["rms_image_px"] <= 1.0


def test_paper_climb_and_thrust(paper):
    _, m = paper
    assert m["altitude_settle_s"] is not None and m["altitude_settle_s"] <= 4.0
    assert m["max_abs_u1"] < 15.0 and m["min_thrust_n"] >= 0.0


def test_paper_detections(paper):
    _, m = paper
    assert m["frames_in_view"] > 200 and m["detection_rate_in_view"] >= 0.95


def test_recording_has_every_topic_with_its_schema(paper):
    out, _ = paper
    seen = {}
    for key, _, _, schema in iter_payloads(out / "flight.mcap"):
        seen[key] = schema
    expected = {t.full_key(): t.schema_name for t in TOPICS if t.key != "radio/status"}
    assert {k: seen.get(k) for k in expected} == expected
    assert seen["flatnav/sim/camera"] == "foxglove.RawImage"


def test_runs_are_deterministic(paper, tmp_path):
    out, _ = paper
    again = tmp_path / "again"
    run_inproc(load_scenario("paper")[1], again, progress=False)

    def states(path):
        return [p for k, p, _, _ in iter_payloads(path / "flight.mcap") if k == SIM_STATE.full_key()]

    a, b = states(out), states(again)
    assert len(a) > 2000 and a == b


def test_gust_bridges_lost_frames(tmp_path_factory):
    _, m = _fly(tmp_path_factory, "gust")
    assert m["phase"] == "done"
    assert m["max_missed_run_frames"] >= 5
    assert m["vision_rms_px"] <= 3.0


def test_landing_ends_over_the_target(tmp_path_factory):
    _, m = _fly(tmp_path_factory, "landing")
    assert m["phase"] == "done"
    assert math.isclose(m["final_altitude_m"], 1.0, abs_tol=0.01)
    assert m["final_target_xy_m"] <= 0.05
    assert m["out_of_view_frames_after_plan"] == 0


def test_paper_descent_keeps_the_cartesian_reference(tmp_path_factory):
    _, m = _fly(tmp_path_factory, "paper-descent")
    assert m["phase"] == "done" and m["rms_xy_m"] <= 0.05
    assert math.isclose(m["final_altitude_m"], 1.0, abs_tol=0.01)


def test_experiment_aborts_and_hovers(tmp_path_factory):
    _, m = _fly(tmp_path_factory, "paper-experiment")
    assert m["phase"] == "abort" and m["feasible"] is False
    assert "singular column" in m["phase_detail"]
