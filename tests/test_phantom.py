"""``flatnav phantom`` (flatnav_app/phantom.py), the stand-in for the Phantom beyond the RN42,
as its own process: link frames written to the pseudo-terminal it names drive its card and
its vehicle; its camera is an MJPEG stream OpenCV opens; SIGINT ends it with a complete
recording of the truth."""
from __future__ import annotations

import json
import os
import signal
import time

import cv2
import pytest
import serial

from conftest import ROOT, flatnav_argv
from flatnav.config import Config
from flatnav.messages import CARD_OUTPUT, SIM_STATE
from flatnav.radio_link import Frame, codes_for, encode_frame
from flatnav_app.phantom import PREFIX, FrameFeed, LinkReader
from services.card.ports import READ_TIMEOUT_S, RETRY_S
from services.mcap_log import load_messages

READY_S = 30.0


def _announced(proc) -> dict[str, str]:
    """The 'radio port: ...' and 'camera: ...' lines the phantom prints first."""
    out: dict[str, str] = {}
    deadline = time.monotonic() + READY_S
    while len(out) < 2 and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        name, _, value = line.partition(": ")
        if name in ("radio port", "camera"):
            out[name] = value.strip()
    return out


def test_a_stream_client_gets_the_next_frame_and_sees_the_end():
    feed = FrameFeed()
    feed.publish(b"a")
    assert feed.next(0) == (1, b"a")
    feed.publish(b"b")
    feed.publish(b"c")
    assert feed.next(1) == (3, b"c")        # latest wins: a slow viewer skips frames
    feed.close()
    assert feed.next(3) == (3, None)


class _SlowLink:
    """A link lost at first (a serial device gone: the reader used to die of it), then whose
    first read waits 0.3 s, as a pseudo-terminal's can when the kernel's tty worker is held
    back."""
    def __init__(self):
        self.reads = [OSError(5, "Input/output error"), b"late", b"next"]
        self.lost_calls = 0
        self.closed = False

    def read(self) -> bytes:
        if not self.reads:
            time.sleep(READ_TIMEOUT_S)
            return b""
        if isinstance(self.reads[0], OSError):
            raise self.reads.pop(0)
        if len(self.reads) == 2:
            time.sleep(0.3)
        return self.reads.pop(0)

    def lost(self) -> None:
        self.lost_calls += 1

    def close(self) -> None:
        self.closed = True


def test_the_link_is_read_beside_the_vehicle_and_each_read_stamped_on_arrival():
    """While a read waits, the vehicle's loop is not held: it gets nothing, at once; the
    bytes come with the time they arrived."""
    t0 = time.monotonic()
    link = _SlowLink()
    reader = LinkReader(link, lambda: time.monotonic() - t0)
    start = time.monotonic()
    assert reader.next(0.01) is None and time.monotonic() - start < 0.2
    first = reader.next(2.0)
    # the loss waited for (RETRY_S), not read again at once; then the slow read
    assert first is not None and first[1] == b"late" and first[0] >= 0.3 + RETRY_S
    assert reader.next(2.0)[1] == b"next"
    reader.close()
    assert link.closed and not reader.thread.is_alive() and link.lost_calls == 1



@pytest.mark.timeout(120)
def test_link_frames_fly_it_and_the_camera_streams(tmp_path, spawn):
    cfg = Config()
    proc = spawn(flatnav_argv("phantom", "--out", str(tmp_path)), dict(os.environ),
                 stdout=__import__("subprocess").PIPE, text=True)
    where = _announced(proc)
    assert set(where) == {"radio port", "camera"}, where
    lift = 1.3 * cfg.vehicle.m * cfg.vehicle.g / 4.0    # 30 % above the weight: it climbs
    codes = codes_for(cfg.radio, [lift] * 4)
    key = None   # unsigned: no FLATNAV_RADIO_KEY, no radio.key_file
    with serial.serial_for_url(where["radio port"], baudrate=cfg.radio.baud) as port:
        cap = cv2.VideoCapture(where["camera"], cv2.CAP_FFMPEG)
        try:
            assert cap.isOpened()
            for seq in range(150):                       # 1.5 s of frames at 100 Hz
                port.write(encode_frame(Frame(seq, codes, True, False, seq if key else None),
                                        key))
                time.sleep(0.01)
            frames = [cap.read() for _ in range(5)]
        finally:
            cap.release()
    assert all(ok and f.shape[:2] == (cfg.camera.height, cfg.camera.width)
               for ok, f in frames)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=20) == 0
    summary = json.loads((tmp_path / "phantom.json").read_text())
    assert summary["card"]["accepted"] >= 140 and not summary["card"]["rejected"]
    msgs = load_messages(tmp_path / "phantom.mcap", PREFIX)
    outputs = msgs[CARD_OUTPUT.key]
    assert any(not o.failsafe for o in outputs)       # the frames drove it
    states = msgs[SIM_STATE.key]
    assert 0.0 <= summary["sim_s"] - states[-1].t < cfg.sim.dt_s * 10 + 1e-9   # per period
    assert max(s.z for s in states) > 0.5                # it took off on those thrusts


def test_command_delay_matches_each_command_to_the_card_driving_it():
    from flatnav.messages import CardOutput, ControlCommand, RefPoint
    from flatnav.radio_link import driven_thrusts
    from flatnav_app.phantom import command_delays

    cfg = Config()
    ref = RefPoint(0.0, 0.0, 0.0, 0.0)
    cmds = [ControlCommand(t=0.01 * k, u=[0.0] * 4, thrust=[1.0 + 0.01 * k] * 4, ref=ref,
                           mode="track", saturated=False) for k in range(20)]
    offset = 100.0   # the phantom's clock is 100 s ahead of the flight's
    late = {7: 0.2}   # one held back 0.2 s more
    outs = [CardOutput(t=c.t + 0.021 + late.get(k, 0.0) + offset, seq=k, codes=[0] * 4,
                       words=[0] * 4, thrust=list(driven_thrusts(cfg.radio, c.thrust)),
                       armed=True, failsafe=False) for k, c in enumerate(cmds)]
    delays = command_delays(cfg, cmds, outs, offset)
    assert delays == pytest.approx([0.021] * 7 + [0.221] + [0.021] * 12)
    assert command_delays(cfg, cmds, [], offset) == []


def test_video_latency_matches_each_stamp_to_the_latest_render_before_it():
    from flatnav_app.phantom import suggested_settings, video_latency

    rendered = [k / 15.0 for k in range(30)]
    stamps = [r + 0.004 for r in rendered[3:]] + [0.0 - 0.001]   # one before any render
    assert video_latency(rendered, stamps) == pytest.approx(0.004)
    assert video_latency(rendered, []) is None
    cfg = Config()
    s = suggested_settings(cfg, 0.0055, 0.0036, 0.0005)
    assert s["estimator.command_delay_s"] == 0.0   # from the arrival, not the stamp
    assert s["estimator.command_arrival_delay_s"] == pytest.approx(0.0041)
    assert s["control.lead_s"] == pytest.approx(0.0091 + 0.5 / cfg.control.rate_hz)
    assert suggested_settings(cfg, 0.0055, 0.0036) == {"control.lead_s": s["control.lead_s"]}
    assert suggested_settings(cfg, None, 0.0036) == {}


def test_the_estimators_log_gives_its_clock_offset_and_the_commands_arrival(tmp_path):
    from flatnav_app.phantom import estimator_timing

    (tmp_path / "estimator.log").write_text(
        "x estimator INFO wall clock started at t = 0.280 s (5 targets in): t = 0 at "
        "CLOCK_MONOTONIC 100.002500 s\n"
        "x estimator INFO commands arrived 2.8 ms after their time (median of the last 9; "
        "max 9.0 ms, 9 commands)\n")
    got = estimator_timing(tmp_path, 100.0, 0.0058)
    assert got["estimator_clock_offset_s"] == pytest.approx(0.0025)
    assert got["command_arrival_lag_s"] == pytest.approx(0.0028)
    assert got["command_arrival_to_card_s"] == pytest.approx(0.0005)
    assert estimator_timing(tmp_path / "none", 100.0, 0.0058) == {
        "estimator_clock_offset_s": None, "command_arrival_lag_s": None,
        "command_arrival_to_card_s": None}


@pytest.mark.integration
@pytest.mark.timeout(400)
def test_the_radio_endpoint_flies_the_phantom_in_closed_loop(tmp_path, spawn):
    """flatnav run --endpoint radio against flatnav phantom: the whole chain on what a real
    vehicle gives (the link's bytes, an MJPEG stream), camera only; measured against the
    phantom's truth with flatnav phantom --compare."""
    import subprocess

    ph, flight = tmp_path / "phantom", tmp_path / "flight"
    phantom = spawn(flatnav_argv("phantom", "--scenario", "phantom", "--out", str(ph)),
                    dict(os.environ), stdout=subprocess.PIPE, text=True)
    where = _announced(phantom)
    assert set(where) == {"radio port", "camera"}, where
    run = subprocess.run(flatnav_argv("run", "--endpoint", "radio", "--scenario", "phantom",
                                      "--port", where["radio port"], "--camera",
                                      where["camera"], "--out", str(flight), "--quiet",
                                      "--no-report"),
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    phantom.send_signal(signal.SIGINT)
    assert phantom.wait(timeout=20) == 0
    assert run.returncode == 0, run.stderr[-2000:]          # mission done
    cmp = subprocess.run(flatnav_argv("phantom", "--compare", str(flight), "--out", str(ph)),
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert cmp.returncode == 0, cmp.stderr
    m = json.loads((flight / "truth-metrics.json").read_text())
    # on failure: the phantom's own stalls and the link's longest delay (docs/flying.md: a
    # link held back under load is an open defect)
    why = (f"{json.loads((ph / 'phantom.json').read_text())['stalls']}, longest command -> "
           f"card {m['command_delay_max_s']} s")
    assert m["phase"] == "done" and m["failsafe_commands"] == 0, \
        (why, (flight / "control.log").read_text()[-3000:])   # its changes of mode, with why
    # measured 2026-12-25 (session 4), the camera's t = 0 and each command from its arrival,
    # 9 runs alone: 0.010-0.024 m RMS (median 0.021 m), 0.021-0.054 m max, estimate
    # 0.009-0.021 m, command -> vehicle 3.8-6.1 ms, video 3.5-5.1 ms; before, with the
    # estimate's gains over 27 runs at load 2-8: 0.013-0.055 m RMS (median 0.027 m), 0.021-0.097
    # m max; Table 1's gains, 2026-12-24: 0.031-0.077 m on a quiet
    # machine. The bounds leave room for a late link under load (the passing loaded runs:
    # with Table 1's up to 0.18 m RMS, 0.28 m max; with the estimate's 0.10 m, 0.21 m
    # beside holds of 128-193 ms; the paper's settings, without the delays, flew at 0.30 m)
    assert m["rms_xy_m"] <= 0.25 and m["max_xy_m"] <= 0.5 and m["estimate_rms_xy_m"] <= 0.15, \
        (why, m)
    assert 0.0 < m["command_delay_s"] < 0.05 and 0.0 < m["video_latency_s"] < 0.05
