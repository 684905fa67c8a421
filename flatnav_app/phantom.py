"""``flatnav phantom``: a stand-in for the DJI Phantom 1 beyond the RN42, to fly
``flatnav run --endpoint radio`` with no hardware and see the truth.

What the flight stack meets is what the real vehicle gives it:

- the radio link: a serial port (by default a new pseudo-terminal, whose path is printed;
  ``--port URL``: any pyserial URL). Its bytes go to the joystick card's firmware
  (flatnav/card.py), whose outputs are the thrusts;
- the video link: the camera's frames as an MJPEG stream over HTTP on the loopback
  (``http://127.0.0.1:PORT/camera.mjpg``), which OpenCV's ``VideoCapture`` (the camera
  service) opens like the video receiver's stream;
- the vehicle: eq. 1 on those thrusts, on wall time (flatnav/simulation.py, the scenario's
  vehicle, target and ground), rendered by flatnav/render.py at ``camera.rate_hz``.

The truth goes to ``OUT/phantom.mcap`` (``sim/state`` every control period, the target's
true projection, the card's outputs, on the phantom's clock) and ``OUT/phantom.json``
(counts, and ``t0_monotonic``: the system's monotonic clock at the phantom's t = 0, to
line its recording up with the flight's). It runs until SIGINT/SIGTERM or ``--duration``.
"""

from __future__ import annotations

import http.server
import json
import os
import select
import threading
import time
import tty
from pathlib import Path

import cv2
import numpy as np
import serial

from flatnav.card import Card
from flatnav.config import Config, config_to_dict
from flatnav.messages import (CARD_OUTPUT, SIM_STATE, SIM_TARGET_TRUTH, CardOutput, Message,
                              encode)
from flatnav.simulation import Simulation
from services.mcap_log import McapLog

CAMERA_PATH = "/camera.mjpg"
JPEG_QUALITY = 95                # the video link's compression (the receiver's MJPEG)
CLIENT_WAIT_S = 0.5              # a stream client checks this often whether the phantom stopped
READ_SIZE = 4096
PREFIX = "phantom"               # the recording's key prefix: not a flight's


class FrameFeed:
    """The latest JPEG frame, for every stream client (each gets every frame it can)."""

    def __init__(self):
        self._cond = threading.Condition()
        self._jpeg: bytes | None = None
        self._seq = 0
        self.closed = False

    def publish(self, jpeg: bytes) -> None:
        with self._cond:
            self._jpeg, self._seq = jpeg, self._seq + 1
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify_all()

    def next(self, seen: int) -> tuple[int, bytes | None]:
        """The frame after ``seen``, waiting for it; (seen, None) once closed."""
        with self._cond:
            while self._seq == seen and not self.closed:
                self._cond.wait(CLIENT_WAIT_S)
            return (seen, None) if self.closed else (self._seq, self._jpeg)


def _handler(feed: FrameFeed) -> type[http.server.BaseHTTPRequestHandler]:
    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            if self.path != CAMERA_PATH:
                self.send_error(404, f"the camera is at {CAMERA_PATH}")
                return
            self.send_response(200)
            self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
            self.end_headers()
            seen = 0
            try:
                while True:
                    seen, jpeg = feed.next(seen)
                    if jpeg is None:
                        return
                    self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: "
                                     + str(len(jpeg)).encode() + b"\r\n\r\n" + jpeg + b"\r\n")
                    self.wfile.flush()
            except (BrokenPipeError, ConnectionResetError):
                return   # the viewer went away

        def log_message(self, *args):   # no line per request
            pass
    return Handler


class PtyPort:
    """A new pseudo-terminal: the flight's radio opens ``path``; the phantom reads the other
    side (raw: no line discipline rewrites a byte)."""

    def __init__(self):
        self.master, self._slave = os.openpty()
        tty.setraw(self.master)
        tty.setraw(self._slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self._slave)

    def read(self, timeout: float) -> bytes:
        """What has arrived, waiting up to ``timeout`` s for it."""
        ready, _, _ = select.select([self.master], [], [], max(0.0, timeout))
        if not ready:
            return b""
        try:
            return os.read(self.master, READ_SIZE)
        except (BlockingIOError, OSError):   # EIO: nobody holds the other side
            return b""

    def close(self) -> None:
        os.close(self.master)
        os.close(self._slave)


class UrlPort:
    def __init__(self, url: str, baud: int):
        self.path = url
        self.ser = serial.serial_for_url(url, baudrate=baud, timeout=0)

    def read(self, timeout: float) -> bytes:
        """What has arrived, waiting up to ``timeout`` s for a first byte."""
        self.ser.timeout = max(0.0, timeout)
        data = self.ser.read(1)
        return data + self.ser.read(self.ser.in_waiting) if data else b""

    def close(self) -> None:
        self.ser.close()


class Phantom:
    """The vehicle: the card's firmware on the link's bytes, eq. 1 on the thrusts it drives,
    the camera; the messages of its truth, to record."""

    def __init__(self, cfg: Config):
        self.sim = Simulation(cfg)
        self.card = Card(cfg.radio)
        self.output: CardOutput | None = None
        self.period = 1.0 / cfg.control.rate_hz

    def _drive(self, out: CardOutput | None, record: list[Message]) -> None:
        if out is not None:
            self.output = out
            record.append(out)

    def feed(self, data: bytes, t: float) -> list[Message]:
        record: list[Message] = []
        for out in self.card.feed(data, t):
            self._drive(out, record)
        return record

    def step(self, t: float) -> tuple[list[Message], list]:
        """The control period ending at ``t``: (messages to record, rendered frames)."""
        record: list[Message] = []
        self._drive(self.card.tick(t), record)
        thrust = self.output.thrust if self.output is not None else (0.0,) * 4
        frames = [self.sim.frame(slot) for slot in self.sim.advance(thrust)]
        record.append(self.sim.state)
        record += [f.truth for f in frames]
        return record, [np.frombuffer(f.image.data, np.uint8).reshape(f.image.height,
                                                                      f.image.width)
                        for f in frames if f.image is not None]   # None: lost on the link


def run_phantom(cfg: Config, out: Path, port: str | None = None, camera_port: int = 0,
                duration_s: float | None = None, stop: threading.Event | None = None,
                report=print) -> dict:
    stop = stop or threading.Event()
    out.mkdir(parents=True, exist_ok=True)
    link = PtyPort() if port is None else UrlPort(port, cfg.radio.baud)
    feed = FrameFeed()
    server = http.server.ThreadingHTTPServer(("127.0.0.1", camera_port), _handler(feed))
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, name="camera-stream", daemon=True).start()
    url = f"http://127.0.0.1:{server.server_address[1]}{CAMERA_PATH}"
    log = McapLog(out / "phantom.mcap", PREFIX, config=config_to_dict(cfg))
    phantom = Phantom(cfg)
    by_type = {SIM_STATE.type: SIM_STATE, SIM_TARGET_TRUTH.type: SIM_TARGET_TRUTH,
               CARD_OUTPUT.type: CARD_OUTPUT}
    frames = 0
    t0 = time.monotonic()
    report(f"radio port: {link.path}")
    report(f"camera: {url}")
    report(f"fly it: flatnav run --endpoint radio --port {link.path} --camera {url}", flush=True)

    def write(msgs: list[Message]) -> None:
        for m in msgs:
            log.write(by_type[type(m)].full_key(PREFIX), encode(m), m.time_s())

    try:
        tick = 1
        while not stop.is_set():
            now = time.monotonic() - t0
            if duration_s is not None and now >= duration_s:
                break
            if now >= tick * phantom.period:
                msgs, images = phantom.step(tick * phantom.period)
                write(msgs)
                for image in images:
                    ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
                    feed.publish(jpeg.tobytes())
                    frames += 1
                tick += 1
                continue
            data = link.read(tick * phantom.period - now)   # until the step, or the bytes
            if data:
                write(phantom.feed(data, time.monotonic() - t0))
    finally:
        feed.close()
        server.shutdown()
        server.server_close()
        link.close()
        log.close()
    s = phantom.sim.state
    summary = {"t0_monotonic": t0, "sim_s": s.t, "frames": frames, "card": phantom.card.summary(),
               "final": {"x": s.x, "y": s.y, "z": s.z}, "diverged": phantom.sim.diverged}
    (out / "phantom.json").write_text(json.dumps(summary, indent=2) + "\n")
    report(f"phantom: {s.t:.2f} s flown, {frames} frames served, card {phantom.card.summary()}; "
           f"wrote {out / 'phantom.mcap'}")
    return summary
