"""Recovery after a scheduled command gap (docs/recovery.md): the figures of ``paper-gap``,
lockstep, against the planned path; the same flight in process and over Zenoh."""

from __future__ import annotations

import json

import msgspec
import pytest

from conftest import fly_over_zenoh
from flatnav.config import config_from_dict
from flatnav.messages import SIM_STATE
from flatnav.metrics import RECOVERED_M, gap_recovery
from services.inproc import run_inproc
from services.mcap_log import read_log
from services.scenarios import load_scenario

CFG = load_scenario("paper-gap")[1]


def test_gap_recovery_figures_from_an_error_trace():
    cfg = config_from_dict({"faults": {"command_gaps": [{"start_s": 1.0, "duration_s": 0.5},
                                                        {"start_s": 3.0, "duration_s": 0.5}]}})
    times = [0.5 + 0.25 * k for k in range(17)]          # 0.5 .. 4.5 s
    errs = [0.0, 0.0, 0.1, 0.2, 0.3, 0.2, 0.04, 0.0, 0.0, 0.0, 0.1, 0.1, 0.2, 0.2, 0.2, 0.2, 0.2]
    g = gap_recovery(cfg, times, errs)
    first, second = g["gaps"]
    assert first["return_t"] == 1.5 and first["return_xy_m"] == 0.3
    assert first["max_xy_m"] == 0.3 and first["growth_m"] == 0.0
    assert first["recovery_s"] == pytest.approx(0.25 + 1.0 / cfg.control.rate_hz)
    assert second["return_t"] == 3.5 and second["growth_m"] == 0.0
    assert second["recovery_s"] is None and g["gap_max_recovery_s"] is None
    assert RECOVERED_M == 0.05
    assert gap_recovery(config_from_dict({}), times, errs) == {}


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """paper-gap in process with the transition (control.rejoin) and with the paper's law."""
    out = {}
    for rejoin in (True, False):
        cfg = msgspec.structs.replace(CFG, control=msgspec.structs.replace(CFG.control,
                                                                          rejoin=rejoin))
        d = tmp_path_factory.mktemp(f"gap-rejoin-{rejoin}")
        out[rejoin] = d, run_inproc(cfg, d, progress=False)
    return out


def test_a_gap_in_the_turn_is_recovered_without_growth(flown):
    """The issue's targets, on the planned path: RMS <= 0.15 m, max <= 0.5 m, within 0.05 m
    of it <= 2.5 s after the return, never more than 0.1 m above the error at the return."""
    _, m = flown[True]
    assert m["phase"] == "done"
    (gap,) = m["gaps"]
    assert gap["return_t"] == pytest.approx(11.1)
    assert m["rms_xy_m"] <= 0.15 and m["max_xy_m"] <= 0.5
    assert m["gap_max_recovery_s"] is not None and m["gap_max_recovery_s"] <= 2.5
    assert m["gap_max_growth_m"] <= 0.1


def test_the_papers_law_alone_swings_out_by_metres(flown):
    """The same gap without the transition: Table 1's (s + 1)^4 free response."""
    _, m = flown[False]
    assert m["gap_max_growth_m"] > 1.0 and m["max_xy_m"] > 1.0
    assert flown[True][1]["max_xy_m"] < 0.2 * m["max_xy_m"]


@pytest.mark.integration
@pytest.mark.timeout(240)
def test_the_gap_is_the_same_flight_over_zenoh(flown, tmp_path):
    prefix, _ = fly_over_zenoh("paper-gap", tmp_path, 200)
    zkey = SIM_STATE.full_key(prefix)
    zenoh = [p for k, p, _, _ in read_log(tmp_path / "flight.mcap").records if k == zkey]
    inproc_dir = flown[True][0]
    inproc = [p for k, p, _, _ in read_log(inproc_dir / "flight.mcap").records
              if k == SIM_STATE.full_key()]
    assert len(zenoh) > 2000 and zenoh == inproc
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["gaps"] == flown[True][1]["gaps"]


def _gap(f) -> dict:
    assert 0.1 <= f.duration_s <= 1.0 and 6.0 <= f.start_s <= 19.0
    return {"command_gap_start_s": f.start_s, "command_gap_s": f.duration_s}


def _late(f) -> dict:
    assert 0.05 <= f.latency_s <= 0.4 and 0.0 <= f.jitter_s <= 0.1
    assert 6.0 <= f.start_s <= 19.0 and 1.0 <= f.duration_s <= 4.0
    return {"video_latency_start_s": f.start_s, "video_latency_duration_s": f.duration_s,
            "video_latency_s": f.latency_s, "video_jitter_s": f.jitter_s}


@pytest.mark.parametrize("scenario, switch, faults, drawn", [
    ("gap-campaign", "command_gap_s", "command_gaps", _gap),
    ("latency-campaign", "video_latency_s", "video_latencies", _late),
])
def test_a_fault_campaign_draws_one_window_and_leaves_the_other_draws_alone(
        scenario, switch, faults, drawn):
    """A campaign's fault (a command gap, late frames) is drawn after every other draw, which
    stay those of the same seed without it."""
    from flatnav.campaign import perturbed

    campaign = load_scenario(scenario)[1]
    plain = msgspec.structs.replace(campaign, sweep=msgspec.structs.replace(
        campaign.sweep, **{switch: (0.0, 0.0)}))
    for seed in range(20):
        cfg, draws = perturbed(campaign, seed)
        _, before = perturbed(plain, seed)
        (fault,) = getattr(cfg.faults, faults)
        assert draws == {**before, **drawn(fault)}
    assert getattr(perturbed(plain, 3)[0].faults, faults) == ()
