"""Monte-Carlo campaigns: the draws (flatnav/campaign.py), the success rule, the summary,
and a small ``flatnav sweep`` whose runs ``flatnav run --seed`` reproduces alone."""
from __future__ import annotations

import csv
import json
import math

import pytest

from flatnav.campaign import perturbed, success
from flatnav_app import cli
from flatnav_app.sweep import summarize, sweep
from services.scenarios import load_scenario


@pytest.fixture(scope="module")
def gust():
    return load_scenario("gust")[1]


def test_draws_are_repeatable_and_within_the_stated_bounds(gust):
    sw = gust.sweep
    seen_grounds = set()
    for seed in range(60):
        cfg, d = perturbed(gust, seed)
        assert perturbed(gust, seed) == (cfg, d)
        assert cfg.sim.seed == seed
        shift = math.hypot(cfg.target.xy[0] - gust.target.xy[0],
                           cfg.target.xy[1] - gust.target.xy[1])
        assert shift <= sw.target_shift_px * gust.mission.altitude_m / gust.camera.focal_px + 1e-12
        assert math.hypot(d["start_dx_m"], d["start_dy_m"]) <= sw.start_shift_m + 1e-12
        fx, fy, fz = cfg.sim.gust.force_n
        assert sw.gust_force_n[0] <= math.hypot(fx, fy) <= sw.gust_force_n[1] + 1e-12
        assert sw.gust_vertical_n[0] <= fz <= sw.gust_vertical_n[1]
        assert sw.gust_start_s[0] <= cfg.sim.gust.start_s <= sw.gust_start_s[1]
        assert sw.gust_duration_s[0] <= cfg.sim.gust.duration_s <= sw.gust_duration_s[1]
        assert sw.image_noise_std[0] <= cfg.sim.image_noise_std <= sw.image_noise_std[1]
        assert sw.drop_rate[0] <= cfg.sim.drop_rate <= sw.drop_rate[1]
        seen_grounds.add(cfg.sim.ground)
        # what is not drawn is the scenario's
        assert cfg.vision == gust.vision and cfg.path == gust.path
        assert cfg.sim.corrupt_rate == gust.sim.corrupt_rate
    assert seen_grounds == set(sw.grounds)
    assert perturbed(gust, 1)[0] != perturbed(gust, 2)[0]


def test_success_needs_done_final_error_no_long_gap_and_the_right_target(gust):
    ok = {"phase": "done", "final_xy_m": 0.05, "max_missed_run_tracking_frames": 15,
          "plan_target_m": 0.3}
    assert success(gust, ok)
    assert not success(gust, {**ok, "plan_target_m": 0.51})   # a plan from a wrong blob
    assert not success(gust, {**ok, "plan_target_m": None})   # no plan's target to check
    assert not success(gust, {**ok, "phase": "abort"})
    assert not success(gust, {**ok, "final_xy_m": 0.11})
    assert not success(gust, {**ok, "final_xy_m": None})
    assert not success(gust, {**ok, "max_missed_run_tracking_frames": 16})   # > 1 s at 15 Hz
    assert success(gust, {**ok, "max_missed_run_frames": 45})   # lost in the climb: no matter


def test_summary_has_the_wilson_interval():
    rows = [{"seed": i, "success": i < 8, "phase": "done", "final_xy_m": 0.01 * i,
             "rms_xy_m": 0.1, "vision_max_px": 1.0, "max_missed_run_tracking_frames": 0}
            for i in range(10)]
    s = summarize(rows, "gust", 2, 60.0)
    assert s["success_rate"] == 0.8
    assert s["success_ci95_wilson"] == pytest.approx([0.4902, 0.9433], abs=1e-3)
    assert s["final_xy_m"]["p100"] == pytest.approx(0.09)
    assert s["runs_per_minute"] == 10.0
    assert [w["seed"] for w in s["worst"][:2]] == [9, 8]   # failures first, largest error first
    assert s["worst"][0]["reproduce"] == "flatnav run --inproc --scenario gust --seed 9"


def wilson95(k: int, n: int) -> tuple[float, float]:
    """Wilson's score interval, written out (z of the 95 % two-sided normal quantile)."""
    z, p = 1.959963984540054, k / n
    centre, half = p + z * z / (2 * n), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (centre - half) / (1 + z * z / n), (centre + half) / (1 + z * z / n)


@pytest.mark.timeout(600)
def test_small_sweep_and_a_run_reproduced_alone(tmp_path, capsys):
    summary = sweep("gust", 2, 2, 41, tmp_path / "sw", progress=False)
    with open(tmp_path / "sw" / "runs.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["seed"]) for r in rows] == [41, 42]
    successes = sum(r["success"] == "True" for r in rows)
    assert summary["runs"] == 2 and summary["successes"] == successes
    assert summary["success_ci95_wilson"] == pytest.approx(wilson95(successes, 2), abs=1e-9)
    assert json.loads((tmp_path / "sw" / "summary.json").read_text())["runs"] == 2
    for name in ("histograms.png", "error_vs_disturbance.png"):
        assert (tmp_path / "sw" / name).stat().st_size > 1000
    out = tmp_path / "alone"
    code = cli.main(["run", "--inproc", "--scenario", "gust", "--seed", "42", "--out", str(out),
                     "--quiet", "--no-report"])
    metrics = json.loads((out / "metrics.json").read_text())
    # run 42 alone ends as it did in the sweep, and the exit code says how
    assert metrics["phase"] == rows[1]["phase"]
    assert code == (0 if rows[1]["phase"] == "done" else 3)
    assert float(rows[1]["final_xy_m"]) == metrics["final_xy_m"]
    assert float(rows[1]["rms_xy_m"]) == metrics["rms_xy_m"]
    # the services of a Zenoh flight load this file: the same configuration
    assert load_scenario(str(out / "scenario.json"))[1] == perturbed(load_scenario("gust")[1], 42)[0]


def test_bad_counts_are_usage_errors(capsys):
    assert cli.main(["sweep", "--scenario", "gust", "--runs", "0"]) == 2
    assert "at least 1" in capsys.readouterr().err
    assert cli.main(["sweep", "--scenario", "nope", "--runs", "2"]) == 2


def test_the_ground_scale_and_clutter_are_drawn_when_their_ranges_are_set():
    import msgspec
    _, clutter = load_scenario("ground-clutter")
    cfg, d = perturbed(clutter, 3)   # no ranges: the scenario's
    assert (cfg.sim.ground_photo_m, cfg.sim.ground_clutter) == (20.0, 1.0)
    sw = msgspec.structs.replace(clutter.sweep, ground_photo_m=(4.0, 40.0),
                                 ground_clutter=(0.0, 1.0))
    drawn, e = perturbed(msgspec.structs.replace(clutter, sweep=sw), 3)
    assert 4.0 <= drawn.sim.ground_photo_m <= 40.0 and 0.0 <= drawn.sim.ground_clutter <= 1.0
    assert drawn.sim.ground_photo_m != 20.0
    assert {k: e[k] for k in d if not k.startswith("ground_")} == {
        k: v for k, v in d.items() if not k.startswith("ground_")}   # drawn last
