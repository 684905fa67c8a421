"""Whole missions flown on the state estimate (docs/flying.md), measured from the recording against
``sim/state``: the paper's mission with the IMU and altimeter, camera only, the gust on the
estimate, over Zenoh (deterministic lockstep) and in hardware in the loop; replay of the
estimator. Bounds: the issue's, and regression bounds near the values measured 2026-12-15
(margins beside them)."""
import os

import msgspec
import pytest

from conftest import FIXTURES, Fault, unique_prefix
from flatnav.messages import SIM_STATE
from flatnav_app.cli import _with_state
from services.inproc import run_inproc
from services.mcap_log import iter_payloads
from services.replay import replay
from services.scenarios import load_scenario

_flown: dict = {}


def _env() -> dict:
    from services.processes import clean_env
    return {**clean_env(os.environ), "FLATNAV_PREFIX": unique_prefix()}


def _fly(tmp_path_factory, name: str, state=None, sensors=None):
    key = (name, state, sensors)
    if key not in _flown:
        cfg = load_scenario(name)[1]
        if state or sensors:
            cfg = _with_state(cfg, state, sensors)
        out = tmp_path_factory.mktemp(name)
        _flown[key] = out, run_inproc(cfg, out, progress=False)
    return _flown[key]


def test_state_flag_turns_the_sensors_on_unless_told():
    cfg = load_scenario("paper")[1]
    assert not cfg.sensors.imu and cfg.control.state == "truth"
    on = _with_state(cfg, "estimate", None)
    assert on.control.state == "estimate" and on.sensors.imu and on.sensors.altimeter
    off = _with_state(cfg, "estimate", "none")
    assert not (off.sensors.imu or off.sensors.altimeter)
    with pytest.raises(ValueError, match="--sensors gps"):
        _with_state(cfg, "estimate", "gps")


@pytest.mark.integration
@pytest.mark.timeout(600)
def test_paper_on_the_estimate_with_imu_and_altimeter(tmp_path_factory):
    _, m = _fly(tmp_path_factory, "paper-estimate")
    assert m["phase"] == "done"
    assert (m["failsafe_commands"], m["saturated_commands"], m["estimate_invalid"]) == (0, 0, 0)
    # the targets; measured 0.020 m RMS, 0.042 m max with the estimate's gains,
    # (s + 1.5)^4 (2026-12-25; 0.036 m and 0.069 m with Table 1's), 0.011 m altitude RMS
    assert m["rms_xy_m"] <= 0.05 and m["max_xy_m"] <= 0.15 and m["rms_z_m"] <= 0.1
    assert m["max_xy_m"] <= 0.06                             # regression, 45 % margin
    # the estimate itself: measured 0.019 m horizontal, 0.011 m altitude RMS
    assert m["estimate_rms_xy_m"] <= 0.03 and m["estimate_rms_z_m"] <= 0.03


@pytest.mark.integration
@pytest.mark.timeout(600)
def test_paper_on_the_estimate_camera_only(tmp_path_factory):
    """No IMU, no altimeter: the commanded thrusts through eq. 1 and the frames."""
    _, m = _fly(tmp_path_factory, "paper", state="estimate", sensors="none")
    assert m["phase"] == "done" and m["failsafe_commands"] == 0
    # measured 0.017 m RMS, 0.042 m max with the estimate's gains, (s + 1.5)^4 (2026-12-25;
    # with Table 1's 0.059 m and 0.136 m, docs/flying.md): bounds with 50 % margin
    assert m["rms_xy_m"] <= 0.03 and m["max_xy_m"] <= 0.065 and m["rms_z_m"] <= 0.1


@pytest.mark.integration
@pytest.mark.timeout(600)
def test_gust_on_the_estimate_with_compensation(tmp_path_factory):
    _, m = _fly(tmp_path_factory, "gust", state="estimate")
    assert m["phase"] == "done" and m["estimate_invalid"] == 0
    assert m["rms_xy_m"] <= 0.15                 # the bound on the estimate
    assert m["estimate_track_rms_xy_m"] <= 0.15


@pytest.mark.integration
@pytest.mark.timeout(600)
def test_the_estimator_replays_exactly(tmp_path_factory):
    out, _ = _fly(tmp_path_factory, "paper-estimate")
    result = replay(out / "flight.mcap", "estimator", tol=0.0)
    assert result.ok, result.summary()
    assert {d.key.split("/", 1)[1]: d.identical for d in result.topics}["state/estimate"] > 2000


@pytest.mark.integration
@pytest.mark.timeout(900)
def test_on_zenoh_the_estimate_flight_is_the_in_process_one(tmp_path_factory, tmp_path):
    """Lockstep determinism with the estimator in the loop: every service its own process."""
    from services.launcher import run_zenoh
    from services.scenarios import scenario_path

    out, _ = _fly(tmp_path_factory, "paper-estimate")
    cfg = load_scenario("paper-estimate")[1]
    metrics = run_zenoh(cfg, str(scenario_path("paper-estimate")), tmp_path / "z",
                        progress=False, env=_env())
    assert metrics["phase"] == "done"

    def states(path):
        return [p for k, p, _, _ in iter_payloads(path / "flight.mcap")
                if k.endswith("/" + SIM_STATE.key)]   # each flight its own prefix

    a, b = states(out), states(tmp_path / "z")
    assert len(a) > 2000 and a == b


@pytest.mark.integration
@pytest.mark.serial
@pytest.mark.timeout(900)
def test_hil_on_the_estimate_completes(tmp_path):
    """Hardware in the loop (real time, radio, pseudo-terminal, card emulator) on the estimate."""
    import json

    from services.launcher import run_zenoh

    cfg = _with_state(load_scenario(str(FIXTURES / "short.toml"))[1], "estimate", None)
    scenario = tmp_path / "scenario.json"
    from flatnav.config import config_to_dict
    scenario.write_text(json.dumps(config_to_dict(cfg)))
    m = run_zenoh(cfg, str(scenario), tmp_path / "hil", progress=False, env=_env(),
                  endpoint="hil")
    assert m["phase"] == "done" and m["estimate_invalid"] == 0
    # real time on a loaded machine: measured 0.15 m RMS on `paper`; a generous bound
    assert m["rms_xy_m"] <= 0.4 and m["estimate_rms_xy_m"] <= 0.1
    assert msgspec.json.decode(scenario.read_bytes())["control"]["state"] == "estimate"


@pytest.mark.integration
@pytest.mark.timeout(900)
def test_a_killed_estimator_goes_on_from_its_checkpoint(tmp_path, monkeypatch):
    """SIGKILL the estimator in mid-track of a lockstep flight on the estimate: the sim holds
    until it is back, and the restarted one goes on from the dead one's latest checkpoint
    (at most ``checkpoint_period_s`` old): its estimates are valid and control never goes
    to failsafe."""
    from services import launcher
    from services.mcap_log import load_messages
    from services.scenarios import scenario_path

    prefix = unique_prefix()
    monkeypatch.setenv("FLATNAV_PREFIX", prefix)
    # at the target truth of 10.067 s: between two checkpoints (10.0, 10.1)
    kill = Fault("estimator", 10.05)
    cfg = load_scenario("paper-estimate")[1]
    m = launcher.run_zenoh(cfg, str(scenario_path("paper-estimate")), tmp_path, progress=False,
                           on_progress=kill)
    assert [p for _, p in kill.fired] == ["track"]
    assert m["phase"] == "done" and m["restarts"].get("estimator") == 1
    log_text = (tmp_path / "estimator.log").read_text()
    assert "going on from the checkpoint" in log_text and "started mid-flight" not in log_text
    msgs = load_messages(tmp_path / "flight.mcap", prefix)
    assert not any(c.mode == "failsafe" for c in msgs["control/command"])
    assert all(e.valid for e in msgs["state/estimate"])
    # measured: the estimate 0.021 m RMS off the truth (no kill: 0.018 m). The restart puts
    # a 3 mm step in it, which the loop on the estimate amplifies as it does any estimation
    # error (docs/flying.md): the flight 0.065 m RMS from the plan (no kill: 0.039 m), within
    # the range of fault-free flights on held-out noise seeds (0.036-0.105 m)
    assert m["estimate_rms_xy_m"] <= 0.03 and m["estimate_invalid"] == 0
    assert m["rms_xy_m"] <= 0.1
