"""flatnav_app/watch.py: what ``flatnav watch`` (docker compose's mission service) sees of a
flight: it is over exactly when ``flatnav run`` says so (done, or the hover after an abort),
and its summary is the one of the recording. The nodes fly on the in-process bus here; the
compose and several-hosts tests run it over Zenoh."""
import pytest

from flatnav.metrics import compute_metrics
from flatnav_app.watch import Watch
from services.bus import InprocBus
from services.inproc import run_inproc
from services.manifest import load_manifest
from services.mcap_log import load_messages
from services.scenarios import load_scenario
from services.sim.node import ABORT_HOVER_S

pytestmark = pytest.mark.timeout(240)
# the errors are against the planned path (planner/plan and sim/state), which the watcher sees
COMPARED = ("phase", "phase_detail", "sim_s", "frames", "detections", "vision_rms_px",
            "rms_image_px", "altitude_settle_s", "rms_xy_m", "max_xy_m")
# the command's figures: access control keeps control/command from the watcher
NOT_SEEN = ("max_abs_u1",)


@pytest.mark.parametrize("scenario, phase", [("paper", "done"), ("paper-experiment", "abort")])
def test_the_watch_ends_with_the_mission_and_summarises_the_recording(scenario, phase, tmp_path):
    _, cfg = load_scenario(scenario)
    manifest = load_manifest()
    bus = InprocBus()
    nodes = {n: manifest.build_node(n, cfg, bus) for n in manifest.in_process()}
    watch = Watch(cfg, bus)
    sim = nodes[manifest.leader]
    sim.start()
    over_at = None
    while bus.spin(max_messages=50):
        if over_at is None and watch.over():
            over_at = watch.sim_t
    assert sim.finished and watch.status.phase == phase
    assert over_at is not None, "the watch never saw the end"
    end = watch.status.t + (ABORT_HOVER_S if phase == "abort" else 0.0)
    assert end - watch.frame_period <= over_at <= end + 2 * watch.frame_period
    assert watch.joined_at() is None
    seen = compute_metrics(cfg, watch.msgs, 1.0)
    run_inproc(cfg, tmp_path, progress=False)
    recorded = compute_metrics(cfg, load_messages(tmp_path / "flight.mcap"), 1.0)
    assert {k: seen[k] for k in COMPARED} == {k: recorded[k] for k in COMPARED}
    assert all(seen[k] is None for k in NOT_SEEN) and recorded["max_abs_u1"] is not None


def test_watch_needs_a_router_to_join(monkeypatch, capsys):
    from flatnav_app.cli import main

    for key in ("ZENOH_CONNECT", "ZENOH_CONFIG"):
        monkeypatch.delenv(key, raising=False)
    assert main(["watch", "--quiet"]) == 2
    assert "no router to join: set ZENOH_CONNECT" in capsys.readouterr().err


def test_watch_fails_naming_the_services_that_did_not_come_up(harness, monkeypatch, capsys):
    from flatnav_app.cli import main

    monkeypatch.setenv("ZENOH_CONNECT", harness.endpoint)
    monkeypatch.setenv("FLATNAV_PREFIX", harness.bus.prefix)
    monkeypatch.setenv("FLATNAV_CREDENTIALS", str(harness.credentials.directory))  # as "watch"
    assert main(["watch", "--quiet", "--startup-timeout", "1"]) == 1
    err = capsys.readouterr().err
    assert "the flight failed: services not alive after 1 s: " in err
    assert all(name in err for name in load_manifest().names)
