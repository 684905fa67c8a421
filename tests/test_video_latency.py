"""A scheduled video latency (``faults.video_latencies``, docs/recovery.md): ``paper-video-
latency`` in lockstep, on the estimate, against the same flight without it; the frames late
on the bus as scheduled; the same flight in process and over Zenoh."""

from __future__ import annotations

import json

import msgspec
import pytest

from conftest import fly_over_zenoh
from flatnav.messages import SIM_STATE, VISION_TARGET
from services.inproc import run_inproc
from services.mcap_log import read_log
from services.scenarios import load_scenario

SCENARIO = "paper-video-latency"
CFG = load_scenario(SCENARIO)[1]
(WINDOW,) = CFG.faults.video_latencies
# paper on the estimate's target (issue 20: <= 0.05 m RMS), and twice the max measured
# (2026-12-25: 0.019 m RMS, 0.051 m max late; 0.020 m, 0.042 m without the latency; with
# 0.6 s, past estimator.history_s, 0.054 m and 0.196 m)
BOUND_RMS_M, BOUND_MAX_M = 0.05, 0.1


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """The scenario, and the same flight without its latency, in process."""
    out = {}
    plain = msgspec.structs.replace(CFG, faults=msgspec.structs.replace(CFG.faults,
                                                                       video_latencies=()))
    for name, cfg in (("late", CFG), ("plain", plain)):
        d = tmp_path_factory.mktemp(name)
        out[name] = d, run_inproc(cfg, d, progress=False)
    return out


def _in_order(path) -> list[tuple[str, float]]:
    """(kind, t) of every state and target of an in-process recording, in its order."""
    keys = {SIM_STATE.full_key(): "state", VISION_TARGET.full_key(): "target"}
    return [(keys[k], json.loads(p)["t"]) for k, p, _, _ in read_log(path).records
            if k in keys]


@pytest.mark.flight
def test_frames_of_the_window_reach_vision_late_and_keep_their_time(flown):
    """Each target of a frame taken in the window comes after the states of its latency
    (0.2-0.3 s); before the window, each comes before the next state."""
    latest, lag = 0.0, {}
    for kind, t in _in_order(flown["late"][0] / "flight.mcap"):
        if kind == "state":
            latest = t
        else:
            lag[t] = latest - t
    inside = [g for t, g in lag.items() if WINDOW.start_s <= t < WINDOW.start_s + WINDOW.duration_s]
    before = [g for t, g in lag.items() if t < WINDOW.start_s]
    assert len(inside) >= 0.9 * WINDOW.duration_s * CFG.camera.rate_hz
    period = 1.0 / CFG.control.rate_hz
    assert min(inside) >= WINDOW.latency_s - 1e-9
    assert max(inside) <= WINDOW.latency_s + WINDOW.jitter_s + period + 1e-9
    assert max(inside) - min(inside) > 0.5 * WINDOW.jitter_s   # jittered
    assert max(before) < period


@pytest.mark.flight
def test_the_estimate_flight_goes_on_through_late_frames(flown):
    late, plain = flown["late"][1], flown["plain"][1]
    print(f"late: rms {late['rms_xy_m']:.4f} m, max {late['max_xy_m']:.4f} m, estimate "
          f"{late['estimate_rms_xy_m']:.4f} m; without: rms {plain['rms_xy_m']:.4f} m, "
          f"max {plain['max_xy_m']:.4f} m, estimate {plain['estimate_rms_xy_m']:.4f} m")
    assert late["phase"] == plain["phase"] == "done"
    assert late["rms_xy_m"] != plain["rms_xy_m"]   # the fault was flown
    assert late["rms_xy_m"] <= BOUND_RMS_M and late["max_xy_m"] <= BOUND_MAX_M


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_the_late_frames_are_the_same_flight_over_zenoh(flown, tmp_path):
    prefix, _ = fly_over_zenoh(SCENARIO, tmp_path, 250)
    for topic in (SIM_STATE, VISION_TARGET):
        zenoh = [p for k, p, _, _ in read_log(tmp_path / "flight.mcap").records
                 if k == topic.full_key(prefix)]
        inproc = [p for k, p, _, _ in read_log(flown["late"][0] / "flight.mcap").records
                  if k == topic.full_key()]
        assert len(zenoh) > 100 and zenoh == inproc, topic.key

