"""`flatnav plan` as a user runs it: exit codes, files, one-line errors."""
import json
import subprocess
import sys

import pytest


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "flatnav_app.cli", *args], capture_output=True,
                          text=True, timeout=120, cwd=cwd)


def test_paper_plan_exits_0_and_writes_files(tmp_path):
    r = run("plan", "--scenario", "paper", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    msg = json.loads((tmp_path / "plan.json").read_text())
    assert {"t", "feasible", "checks", "virtual_robot", "image_path", "robot_image_path",
            "reference"} <= set(msg)
    assert (tmp_path / "plan.png").stat().st_size > 1000
    assert "singularity" in r.stdout and "tilt" in r.stdout


def test_experiment_exits_3_naming_the_reasons(tmp_path):
    r = run("plan", "--scenario", "paper-experiment", "--out", str(tmp_path))
    assert r.returncode == 3
    err = r.stderr
    assert "singular column" in err and "-24.0" in err and "tilt" in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_landing_exits_0(tmp_path):
    assert run("plan", "--scenario", "landing", "--out", str(tmp_path)).returncode == 0


@pytest.mark.parametrize("toml", [
    "[planner\nrobot = 1",                          # malformed
    "[planner]\nspeed = 3\n",                       # unknown key
    "[path]\nt_i = 5.0\nt_f = 4.0\n",               # t_f <= t_i
    "[path]\nstart_px = [500.0, 100.0]\n",          # start outside the frame
    "[path]\nend_px = [100.0, 300.0]\n",            # end outside the frame
    "[mission]\naltitude_m = -15.0\n",              # negative altitude
])
def test_bad_input_exits_2_with_one_line(tmp_path, toml):
    f = tmp_path / "s.toml"
    f.write_text(toml)
    r = run("plan", "--scenario", str(f), "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and r.stderr.startswith("flatnav: error:")
    assert r.stderr.strip().count("\n") == 0


def test_unknown_scenario_and_usage(tmp_path):
    r = run("plan", "--scenario", "nope", "--out", str(tmp_path))
    assert r.returncode == 2 and "available" in r.stderr
    assert run("frobnicate").returncode == 2
