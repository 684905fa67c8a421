"""``flatnav run --endpoint radio``: the real Phantom's chain with no simulator (the ``hardware``
profile), and its parts: the estimator's wall clock, the planner on ``state/estimate``, the
manifest without a sim, the metrics without ``sim/state``.

The flight test is real: a pseudo-terminal pair is the radio's port (the radio writes to the
slave device, the test reads the master and decodes what arrives with the card emulator,
flatnav/card.py), and a video file written here with OpenCV from rendered frames
(flatnav/sim/render.py) is the camera."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import msgspec
import numpy as np
import pytest

from conftest import ROOT, processes_with, unique_prefix, wait_until
from ptys import PtyPair
from flatnav.card import Card
from flatnav.config import Config
from flatnav.messages import (CAMERA_TIME_BASE, CONTROL_COMMAND, MISSION_STATUS, MISSION_PHASES,
                              STATE_ESTIMATE, VISION_TARGET, CameraTimeBase, ControlCommand,
                              MissionStatus, RefPoint, StateEstimate, VisionTarget)
from flatnav.metrics import compute_metrics
from flatnav.radio_link import neutral_codes
from flatnav.reference import climb_profile, climb_reference
from flatnav.sim.render import Renderer
from flatnav.state import VehicleState
from services.bus import InprocBus
from services.estimator.driver import SYNC_TARGETS, EstimatorDriver
from services.estimator.node import EstimatorNode
from services.host_clock import boot_id
from services.manifest import ManifestError, load_manifest
from services.mcap_log import load_messages, read_log
from services.planner.node import PlannerNode
from services.processes import clean_env, stop_process

FPS = 15.0
PERIOD = 0.01   # 1 / control.rate_hz of the default config


# -- the manifest --------------------------------------------------------------------------

def test_the_hardware_profile_flies_without_the_sim():
    m = load_manifest(profile="hardware")
    assert "sim" not in m.names and m.leader is None
    assert {"camera", "vision", "estimator", "planner", "control", "radio", "recorder"} <= set(m.names)
    assert m.nodes["estimator"].args["clock"] == "wall"
    assert m.nodes["planner"].args["state"] == STATE_ESTIMATE.key
    assert m.nodes["control"].args["state"] == "estimate"
    assert m.nodes["vision"].args["image"] == "camera/image"
    assert m.nodes["camera"].restart == 0   # its first frame is t = 0: never started over
    for profile in (None, "hil"):   # the simulated endpoints keep their sim and defaults
        m = load_manifest(profile=profile)
        assert m.leader == "sim" and m.nodes["estimator"].args["clock"] == "sim"
        assert m.nodes["planner"].args["state"] == "sim/state"


def test_the_whole_manifest_still_needs_its_one_leader(tmp_path):
    text = (ROOT / "services" / "dataflow.yml").read_text()
    path = tmp_path / "dataflow.yml"
    path.write_text(text.replace("    lockstep: leader\n", ""))
    with pytest.raises(ManifestError, match="exactly one node must be the lockstep leader"):
        load_manifest(path)


# -- the estimator's wall clock -----------------------------------------------------------

class _Ctx:
    def __init__(self, cfg):
        self.cfg = cfg


def _target(t: float) -> VisionTarget:
    return VisionTarget(t=t, detected=False, u=None, v=None, area=None, est_u=None,
                        est_v=None, est_area=None)


class _Clock:
    """The monotonic clock the driver stamps arrivals with, set by the test."""
    def __init__(self, now: float = 0.0):
        self.now = now

    def __call__(self) -> float:
        return self.now


def _wall_estimator(cfg: Config):
    bus = InprocBus()
    node = EstimatorNode(cfg, bus, mode="realtime", clock="wall")
    got: list[StateEstimate] = []
    bus.subscribe(STATE_ESTIMATE, got.append)
    clock = _Clock()
    return bus, node, EstimatorDriver(_Ctx(cfg), bus, node, clock=clock), got, clock


def _arrive(bus, clock, t: float, at: float) -> None:
    clock.now = at
    bus.publish(VISION_TARGET, _target(t))
    bus.spin()


FRAME = 1.0 / 15.0


def test_the_wall_clock_starts_from_the_fastest_of_the_first_targets():
    cfg = Config()
    bus, node, driver, got, clock = _wall_estimator(cfg)
    w0 = 1000.0   # monotonic seconds: the camera's t = 0
    for k in range(5):   # no frame yet: nothing estimated, whatever the wall time
        assert driver.poll(w0 - 1.0 + 0.05 * k) == pytest.approx(PERIOD)
    bus.spin()
    assert got == []
    latency = [0.030, 0.004, 0.003, 0.005, 0.004]   # the first frame is the slowest
    for k in range(SYNC_TARGETS - 1):
        _arrive(bus, clock, k * FRAME, w0 + k * FRAME + latency[k])
        assert driver.poll(clock.now) == pytest.approx(PERIOD)   # not started yet
    assert node.loop.first_target_t == 0.0
    k = SYNC_TARGETS - 1
    _arrive(bus, clock, k * FRAME, w0 + k * FRAME + latency[k])
    assert driver.origin is None
    wall = clock.now
    while wall < w0 + 0.9:
        wait = driver.poll(wall)
        bus.spin()
        wall += max(wait, 1e-4)
    assert driver.origin == pytest.approx(w0 + 0.003)   # the least latency, not the first's
    ts = [e.t for e in got]
    first = round((w0 + k * FRAME + latency[k] - driver.origin) / PERIOD + 0.5)
    assert ts == pytest.approx([(first + i) * PERIOD for i in range(len(ts))])   # on the grid
    assert ts[-1] == pytest.approx(0.9 - 0.003, abs=PERIOD)
    assert node.loop.restarted_at is None and all(e.valid for e in got)


@pytest.mark.parametrize("same_boot", [True, False])
def test_the_wall_clock_takes_the_cameras_own_t0_on_the_same_boot(same_boot):
    """The camera's published t = 0 is exact, the arrivals' bound late by the least latency:
    the driver takes the camera's on this boot's clock, and the bound on another's."""
    bus, node, driver, got, clock = _wall_estimator(Config())
    w0 = 1000.0
    boot = boot_id() if same_boot else "another-host"
    bus.publish(CAMERA_TIME_BASE, CameraTimeBase(0.0, w0, boot))
    for k in range(SYNC_TARGETS):
        _arrive(bus, clock, k * FRAME, w0 + k * FRAME + 0.003)   # 3 ms at least, every one
    _first_tick(bus, driver, clock.now)
    assert driver.origin == pytest.approx(w0 if same_boot else w0 + 0.003)


def _first_tick(bus, driver, now: float) -> float:
    """Poll from ``now`` until the driver ticks once; the wall time it ticked at."""
    ticks = driver.ticks
    while driver.ticks == ticks:
        now += driver.poll(now)
        bus.spin()
    return now


def test_the_wall_clock_slips_rather_than_bursts_after_a_stall():
    bus, node, driver, got, clock = _wall_estimator(Config())
    for k in range(SYNC_TARGETS):
        _arrive(bus, clock, k * FRAME, 10.0 + k * FRAME)
    wall = _first_tick(bus, driver, clock.now)
    driver.poll(wall + 0.5)  # stalled for half a second: one estimate, then from the next due
    bus.spin()
    k0 = round(got[0].t / PERIOD)
    assert [e.t for e in got] == pytest.approx([k0 * PERIOD, (k0 + 1) * PERIOD])
    assert driver.slips == 1
    assert driver.k * PERIOD == pytest.approx(wall + 0.5 - 10.0, abs=PERIOD)


def test_the_wall_clock_applies_a_late_command_from_its_arrival():
    """A command control was slow to send acts from its arrival plus
    ``command_arrival_delay_s``, not its stamp plus ``command_delay_s``; before the camera's
    t = 0 is known, from its stamp."""
    cfg = Config()
    cfg = msgspec.structs.replace(cfg, estimator=msgspec.structs.replace(
        cfg.estimator, command_delay_s=0.010, command_arrival_delay_s=0.006))
    bus, node, driver, got, clock = _wall_estimator(cfg)

    def command(t: float, at: float) -> float:
        clock.now = at
        bus.publish(CONTROL_COMMAND, ControlCommand(t=t, u=[9.81, 0.0, 0.0, 0.0],
                                                    thrust=[1.6] * 4, ref=RefPoint(
                                                        x=0.0, y=0.0, z=0.0, yaw=0.0),
                                                    mode="hover", saturated=False))
        bus.spin()
        return node.loop._pending[-1].t   # when the filter will apply it
    assert command(0.1, 5.0) == pytest.approx(0.110)   # no time base yet: its stamp
    assert list(node.command_lags) == [] and node.commands_timed == 0
    for k in range(SYNC_TARGETS):
        _arrive(bus, clock, k * FRAME, 10.0 + k * FRAME)
    assert command(0.5, 10.502) == pytest.approx(0.510)   # on time: stamp + 10 ms
    assert command(0.51, 10.527) == pytest.approx(0.533)  # 17 ms late: arrival + 6 ms
    assert list(node.command_lags) == pytest.approx([0.002, 0.017])
    assert node.command_lag_max == pytest.approx(0.017) and node.commands_timed == 2


def test_a_first_target_long_after_the_start_means_a_restarted_estimator():
    bus, node, driver, got, clock = _wall_estimator(Config())
    for k in range(SYNC_TARGETS):
        _arrive(bus, clock, 30.0 + k * FRAME, 5.0 + k * FRAME)
    _first_tick(bus, driver, clock.now)
    assert node.loop.restarted_at is not None and got and not got[0].valid
    assert got[0].t == pytest.approx(30.0 + (SYNC_TARGETS - 1) * FRAME, abs=PERIOD)


def test_the_wall_clock_needs_real_time():
    from services.manifest import ManifestError, load_manifest

    with pytest.raises(ManifestError, match="estimator.args: the wall clock .* needs mode "
                                            "realtime"):
        load_manifest().build_node("estimator", Config(), InprocBus(),
                                   {"mode": "lockstep", "clock": "wall"})


# -- the planner on the estimate ----------------------------------------------------------

def _estimate(t: float, z: float = 15.0, valid: bool = True) -> StateEstimate:
    s = VehicleState.at_rest(t, 0.0, 0.0, z)
    return StateEstimate(t, *s.values(), std=[0.1] * 12, force=[0.0] * 3, force_std=[0.0] * 3,
                         force_rate=[0.0] * 3, valid=valid)


def _phases(state_topic: str):
    cfg = Config()
    bus = InprocBus()
    PlannerNode(cfg, bus, state=state_topic)
    status: list[MissionStatus] = []
    bus.subscribe(MISSION_STATUS, status.append)
    for k in range(0, 700, 10):   # 0 to 7 s of estimates
        bus.publish(STATE_ESTIMATE, _estimate(k * PERIOD, valid=k % 20 != 0))
        bus.spin()
    return status


def test_the_planner_runs_the_mission_on_the_estimate_when_told():
    status = _phases(STATE_ESTIMATE.key)
    assert [s.phase for s in status][:2] == ["climb", "search"]
    assert status[1].t == pytest.approx(Config().mission.search_after_s)
    assert _phases("sim/state") == []   # by default it reads sim/state only


def test_the_planner_refuses_an_unknown_state_topic():
    with pytest.raises(ValueError, match="planner state"):
        PlannerNode(Config(), InprocBus(), state="control/command")


# -- metrics without sim/state -------------------------------------------------------------

def test_metrics_without_the_simulator_are_n_a_not_a_crash():
    cfg = Config()
    msgs = {STATE_ESTIMATE.key: [_estimate(k * PERIOD) for k in range(300)],
            MISSION_STATUS.key: [MissionStatus(t=0.0, phase="climb", detail="")]}
    m = compute_metrics(cfg, msgs, 3.5)
    assert m["sim_s"] is None and m["realtime_factor"] is None
    assert m["flight_s"] == pytest.approx(2.99)
    assert m["rms_xy_m"] is None and m["estimate_rms_xy_m"] is None
    assert m["estimate_invalid"] == 0


# -- the flight ----------------------------------------------------------------------------

def _video(path: Path, cfg: Config, seconds: float) -> int:
    """A 640 x 480 MJPG file of rendered frames: the take-off's climb above the start, then
    the hover at the search altitude (the target comes into view at ~12 m)."""
    renderer = Renderer(cfg.camera, cfg.target, cfg.sim, cfg.vehicle)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (640, 480))
    assert writer.isOpened()
    profile = climb_profile(cfg.mission)
    n = int(seconds * FPS)
    for k in range(n):
        t = k / FPS
        z = max(0.05, climb_reference(cfg.mission, profile, t).z[0])
        grey = renderer.render(VehicleState.at_rest(t, *cfg.mission.start_xy, z),
                               np.random.default_rng(k))
        writer.write(cv2.cvtColor(cv2.resize(grey, (640, 480)), cv2.COLOR_GRAY2BGR))
    writer.release()
    return n


class PtyReader:
    """The far end of the radio's port: reads the pty's master, decodes with the card."""

    def __init__(self, cfg: Config):
        self.pty = PtyPair()
        self.device = self.pty.path
        self.card = Card(cfg.radio)
        self.outputs = []
        self.stopping = threading.Event()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        while not self.stopping.is_set():
            try:
                data = self.pty.read_raw(0.05)
            except OSError:
                return
            if data:
                self.outputs.extend(self.card.feed(data, time.monotonic()))

    def close(self) -> None:
        self.stopping.set()
        self.thread.join(5.0)
        self.pty.close()


def _fly(tmp_path: Path, seconds: float, interrupt_after: int | None = None):
    """The flight on a video of ``seconds``; ``interrupt_after``: SIGINT (Ctrl-C) once the card
    has accepted this many frames after the estimator's clock started (at most the control
    rate: a flight that many periods under way, at least)."""
    cfg = Config()
    video = tmp_path / "camera.avi"
    _video(video, cfg, seconds)
    out = tmp_path / "flight"
    prefix = unique_prefix()
    env = {**clean_env(os.environ), "FLATNAV_PREFIX": prefix}
    reader = PtyReader(cfg)
    proc = subprocess.Popen([sys.executable, "-m", "flatnav_app.cli", "run", "--endpoint",
                             "radio", "--port", reader.device, "--camera", str(video),
                             "--out", str(out), "--quiet", "--no-report"],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        if interrupt_after is not None:
            estimator_log = out / "estimator.log"
            assert wait_until(lambda: estimator_log.exists() and "wall clock started"
                              in estimator_log.read_text(), 120.0, 0.1)
            started = len(reader.outputs)
            assert wait_until(lambda: len(reader.outputs) - started >= interrupt_after, 120.0,
                              0.1), reader.card.summary()
            proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            stop_process(proc)
        reader.close()
    assert wait_until(lambda: processes_with(prefix) == [], 15.0)
    return cfg, out, prefix, reader, proc.returncode, stdout, stderr


def _check_flight(cfg, out, prefix, reader):
    log = read_log(out / "flight.mcap")
    assert not log.truncated
    msgs = load_messages(out / "flight.mcap", prefix)
    assert "sim/state" not in msgs   # no simulator
    estimates = msgs[STATE_ESTIMATE.key]
    assert len(estimates) > 100
    phases = [s.phase for s in msgs[MISSION_STATUS.key]]
    assert phases[0] == "climb" and any(MISSION_PHASES.index(p) > 0 for p in phases), phases
    commands = msgs[CONTROL_COMMAND.key]
    assert commands and {c.t for c in commands} <= {e.t for e in estimates}
    # what reached the far end of the port: valid frames, thrusts not all neutral
    applied = [o for o in reader.outputs if not o.failsafe]
    assert len(applied) > 100, reader.card.summary()
    assert any(tuple(o.codes) != neutral_codes(cfg.radio) for o in applied)
    assert sum(reader.card.rejected.values()) == 0, reader.card.rejected
    return msgs, phases


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_a_flight_on_a_video_file_and_a_serial_port_stops_when_the_video_ends(tmp_path):
    cfg, out, prefix, reader, code, stdout, stderr = _fly(tmp_path, 10.0)
    # 10 s of video end the flight in the search, long before the path is done: exit 3
    assert code == 3, stderr
    assert "the camera's source ended" in stderr, stderr
    msgs, phases = _check_flight(cfg, out, prefix, reader)
    assert "search" in phases and "done" not in phases
    # one time base: the camera played the file at its timing, and the estimator's wall
    # clock, started at the first frame, ran alongside it to the end
    frames = [m.time_s() for m in msgs["camera/image"]]
    assert len(frames) == 150 and frames[-1] == pytest.approx(149 / FPS, abs=1e-3)
    assert msgs[STATE_ESTIMATE.key][-1].t == pytest.approx(frames[-1], abs=0.6)
    # the last frames the card saw were failsafe ones (level and descend), then nothing
    assert reader.outputs[-1].failsafe, reader.card.summary()
    assert "sim_s" in stdout and "n/a" in stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["ended_by"] == "the camera's source ended" and m["sim_s"] is None
    assert m["frames"] == 150 and m["flight_s"] == pytest.approx(frames[-1], abs=0.6)
    print(stdout, phases)   # the figures of the README (pytest -s)


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_ctrl_c_ends_a_flight_cleanly_with_a_readable_recording(tmp_path):
    cfg, out, prefix, reader, code, stdout, stderr = _fly(tmp_path, 40.0, interrupt_after=800)
    assert code == 3, stderr   # the mission was not done: interrupted
    assert "interrupted" in stderr, stderr
    msgs, phases = _check_flight(cfg, out, prefix, reader)
    assert reader.outputs[-1].failsafe, reader.card.summary()
    assert json.loads((out / "metrics.json").read_text())["ended_by"].startswith("interrupted")
    print(stdout, phases)


@pytest.mark.flight
@pytest.mark.parametrize("extra, message", [
    ([], "needs --port"),
    (["--port", "/dev/no-such-port"], "needs --camera"),
    (["--port", "/dev/no-such-port", "--camera", "0"], "the radio port /dev/no-such-port"),
    (["--port", "loop://", "--camera", "/no/such/video.avi"], "the camera cannot be used"),
    (["--port", "loop://", "--camera", "x", "--state", "truth"], "drop --state truth"),
    (["--port", "loop://", "--camera", "x", "--inproc"], "drop --inproc"),
])
def test_the_radio_endpoint_refuses_with_one_line(extra, message, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "flatnav_app.cli", "run", "--endpoint", "radio",
                           "--out", str(tmp_path), *extra], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and message in lines[0], proc.stderr
