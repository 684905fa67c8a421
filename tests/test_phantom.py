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

from conftest import flatnav_argv
from flatnav.config import Config
from flatnav.messages import CARD_OUTPUT, SIM_STATE
from flatnav.radio_link import Frame, codes_for, encode_frame, key_bytes
from flatnav_app.phantom import PREFIX, FrameFeed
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


@pytest.mark.timeout(120)
def test_link_frames_fly_it_and_the_camera_streams(tmp_path, spawn):
    cfg = Config()
    proc = spawn(flatnav_argv("phantom", "--out", str(tmp_path)), dict(os.environ),
                 stdout=__import__("subprocess").PIPE, text=True)
    where = _announced(proc)
    assert set(where) == {"radio port", "camera"}, where
    lift = 1.3 * cfg.vehicle.m * cfg.vehicle.g / 4.0    # 30 % above the weight: it climbs
    codes = codes_for(cfg.radio, [lift] * 4)
    key = key_bytes(cfg.radio)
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
    assert states[-1].t == pytest.approx(summary["sim_s"])
    assert max(s.z for s in states) > 0.5                # it took off on those thrusts
