"""Whole missions in one process (issue: flight): the figures the issue asks for,
measured from the recorded flight.mcap.

Where the issue's bound sits far above what is achieved, a regression bound near the
measured value is asserted too, its margin stated beside it (measured 2026-12-15).
"""
import math

import pytest

from flatnav.messages import (ESTIMATOR_STATE, SENSORS_ALTIMETER, SENSORS_IMU, SIM_STATE,
                              STATE_ESTIMATE, TOPICS)
from services.scenarios import load_scenario
from services.manifest import load_manifest
from services.inproc import run_inproc
from services.mcap_log import iter_payloads


SCENARIOS = ("paper", "gust", "gust-uncompensated", "landing", "paper-descent",
             "paper-experiment")
_flown: dict = {}


def _fly(tmp_path_factory, name):
    """Each scenario flown once per test session, shared by the tests below."""
    if name not in _flown:
        out = tmp_path_factory.mktemp(name)
        _flown[name] = out, run_inproc(load_scenario(name)[1], out, progress=False)
    return _flown[name]


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    return _fly(tmp_path_factory, "paper")


@pytest.mark.parametrize("name", SCENARIOS)
def test_no_saturation_no_failsafe_no_dropped_message(tmp_path_factory, name):
    _, m = _fly(tmp_path_factory, name)
    assert (m["saturated_commands"], m["failsafe_commands"], m["dropped_messages"]) == (0, 0, 0)


def test_paper_tracking(paper):
    _, m = paper
    assert m["phase"] == "done"
    assert m["rms_xy_m"] <= 0.005 and m["max_xy_m"] <= 0.015
    # regression: measured 0.010 mm RMS, 0.024 mm max (the bounds are 500x above)
    assert m["rms_xy_m"] <= 3e-5 and m["max_xy_m"] <= 6e-5
    assert m["rms_image_px"] <= 1.0


def test_paper_climb_and_thrust(paper):
    _, m = paper
    assert m["altitude_settle_s"] is not None and m["altitude_settle_s"] <= 4.0
    assert m["max_abs_u1"] < 15.0
    # the mixer clips at 0 N, so ">= 0" could not fail: measured 0.82 N in the climb's
    # deceleration; 0.7 N leaves 15 %
    assert m["min_thrust_n"] >= 0.7


def test_paper_detections(paper):
    _, m = paper
    assert m["frames_in_view"] > 200 and m["detection_rate_in_view"] >= 0.95


def test_recording_has_every_topic_with_its_schema(paper):
    out, _ = paper
    seen = {}
    for key, _, _, schema in iter_payloads(out / "flight.mcap"):
        seen[key] = schema
    manifest = load_manifest()   # every output of the nodes that fly on the sim endpoint
    keys = {k for n in manifest.in_process() for k in manifest.nodes[n].outputs}
    # off in paper
    keys -= {SENSORS_IMU.key, SENSORS_ALTIMETER.key, STATE_ESTIMATE.key, ESTIMATOR_STATE.key}
    expected = {t.full_key(): t.schema_name for t in TOPICS if t.key in keys}
    assert len(expected) == 11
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
    assert m["max_missed_run_frames"] >= 5   # the scenario's forced runs of 6 lost frames
    assert m["vision_rms_px"] <= 3.0         # the bound
    assert m["vision_rms_px"] <= 0.8         # regression: measured 0.57 px, 40 % margin
    # the estimate alone, on the delivered frames without a detection (corrupted, missed):
    # measured 17 frames, worst 3.57 px; 12 and 2.34 px before the whole-frame tear check
    # refused 5 more frames the link tore (all 5 with a tear; the worst, frame 55 at 3.67 s,
    # just after acquisition, where the prediction alone is 3.6 px off)
    assert m["vision_undetected_frames"] >= 10 and m["vision_undetected_max_px"] <= 4.5


def test_gust_tracking_is_bounded_without_compensation(tmp_path_factory):
    # a 0.3 N, 3 s gust against Table 1's slow (s+1)^4 poles: measured 0.82 m RMS, 1.95 m
    # max, 11.9 px RMS in the image; bounds with 20-25 % margin
    _, m = _fly(tmp_path_factory, "gust-uncompensated")
    assert m["rms_xy_m"] <= 1.0 and m["max_xy_m"] <= 2.4
    assert m["rms_image_px"] <= 14.5
    assert m["rms_xy_m"] >= 0.5   # the gust really pushes: what compensation takes away


def test_gust_with_wind_compensation(tmp_path_factory):
    # flying on the estimate (docs/flying.md): the estimator's force (and its rate) compensated, the paper's gains kept:
    # <= 0.1 m RMS on the truth state; measured 0.062 m RMS, 0.130 m max with the paper's law
    # alone (control.rejoin false), 0.049 m and 0.083 m with the transitions of the default
    _, m = _fly(tmp_path_factory, "gust")
    assert m["phase"] == "done" and m["estimate_invalid"] == 0
    assert m["rms_xy_m"] <= 0.1 and m["max_xy_m"] <= 0.2
    assert m["estimate_rms_xy_m"] <= 0.05   # measured 0.025 m


def test_landing_ends_over_the_target(tmp_path_factory):
    _, m = _fly(tmp_path_factory, "landing")
    assert m["phase"] == "done"
    assert math.isclose(m["final_altitude_m"], 1.0, abs_tol=0.01)
    assert m["final_target_xy_m"] <= 0.05
    assert m["final_target_xy_m"] <= 0.002   # regression: measured 0.49 mm, 4x margin
    assert m["out_of_view_frames_after_plan"] == 0


def test_paper_descent_keeps_the_cartesian_reference(tmp_path_factory):
    _, m = _fly(tmp_path_factory, "paper-descent")
    assert m["phase"] == "done" and m["rms_xy_m"] <= 0.05
    assert m["rms_xy_m"] <= 2e-4   # regression: measured 0.076 mm, 2.6x margin
    assert math.isclose(m["final_altitude_m"], 1.0, abs_tol=0.01)


def test_experiment_aborts_and_hovers(tmp_path_factory):
    _, m = _fly(tmp_path_factory, "paper-experiment")
    assert m["phase"] == "abort" and m["feasible"] is False
    assert "singular column" in m["phase_detail"]


@pytest.mark.parametrize("name", ["ground-gravel", "gust-field"])
def test_the_local_detector_flies_photographed_ground_to_its_end(tmp_path_factory, name):
    # the robot at its real size on photographed gravel, the drone's shadow in view: the
    # missions timed out in the search from 2026-12-22 to 2026-12-25 (the ground's shift,
    # measured across the climb's zoom, dropped the robot and refused its place; no test flew
    # them). Measured 2026-12-25: gravel 0.010 mm RMS, every detection within 3.6 px;
    # gust-field 0.048 m RMS, within 3.4 px
    # Since 2026-12-25 (session 5) the ground's rotation is measured too: under the
    # unicycle's turn the target had slipped, was dropped and its place refused, and went
    # 130 frames (gravel) and 30 (gust-field) without a detection while the plan was flown
    # (detected in 23 % and 82 % of the frames in view; now 2 and 6 frames, 92 %)
    _, m = _fly(tmp_path_factory, name)
    assert m["phase"] == "done", m["phase_detail"]
    assert m["vision_max_px"] <= 5.0    # no wrong detection went out: the shadow never
    assert m["rms_xy_m"] <= 0.1
    assert m["plan_target_m"] <= 0.5    # the plan made for the robot
    assert m["max_missed_run_tracking_frames"] <= 15   # never 1 s without it (sweep's rule)
