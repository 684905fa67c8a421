"""``flatnav phantom``: a stand-in for the DJI Phantom 1 beyond the RN42, to fly
``flatnav run --endpoint radio`` with no hardware and see the truth.

What the flight stack meets is what the real vehicle gives it:

- the radio link: a serial port (by default a new pseudo-terminal, whose path is printed;
  ``--port URL``: any pyserial URL), read through the card emulator's own ports
  (services/card/ports.py) in a thread of its own. Its bytes go to the joystick card's
  firmware (flatnav/card.py), whose outputs are the thrusts;
- the video link: the camera's frames as an MJPEG stream over HTTP on the loopback
  (``http://127.0.0.1:PORT/camera.mjpg``), which OpenCV's ``VideoCapture`` (the camera
  service) opens like the video receiver's stream;
- the vehicle: eq. 1 on those thrusts, on wall time, one simulator step (``sim.dt_s``) at a
  time on the card's latest output (flatnav/sim/simulation.py, the scenario's vehicle, target
  and ground), rendered by flatnav/sim/render.py at ``camera.rate_hz``.

The truth goes to ``OUT/phantom.mcap`` (``sim/state`` every control period, the target's
true projection, the card's outputs, on the phantom's clock) and ``OUT/phantom.json``
(counts, and ``t0_monotonic``: the system's monotonic clock at the phantom's t = 0). It
runs until SIGINT/SIGTERM or ``--duration``, at a real-time priority above every flight
service's (services/priority.py): it is the vehicle, which on the real Phantom has its own
processor, and a loop that stands still while the ground station is busy is a vehicle
that stops in the air, which none does. ``stalls`` in ``phantom.json`` counts the times it
fell behind all the same.

``flatnav phantom --compare FLIGHT`` then gives the radio flight the figures a simulated
flight has (flatnav/metrics.py: tracking against the reference, altitude, the estimate
against the truth): the phantom's states, moved to the flight's clock (the camera service
logs the monotonic time of its t = 0) and interpolated at the flight's command times, stand
in for ``sim/state``. The camera's latency (encoding, the stream, decoding) is part of what
is measured, as on the real link. Two delays are measured on the flight's clock:
``command_delay_s``, from a command's stamp to the card driving it (the link's, and the
estimator's clock against the camera's), and ``video_latency_s``, from a frame's render to
its capture stamp. The estimator's log gives the command's arrival there, and what is left
from it to the card plus the video's latency is what ``estimator.command_arrival_delay_s``
must know; ``control.lead_s`` is the two delays plus half a control period (``suggested``;
services/scenarios/phantom.toml).
"""

from __future__ import annotations

import http.server
import json
import logging
import os
import queue
import re
import threading
import time
from pathlib import Path

import cv2
import numpy as np
from msgspec.structs import replace

from flatnav.card import Card
from flatnav.config import Config, config_from_dict, config_to_dict
from flatnav.control import hold_lead_s
from flatnav.messages import (CARD_OUTPUT, CONTROL_COMMAND, SIM_STATE, SIM_TARGET_TRUTH,
                              VISION_TARGET, CardOutput, Message, encode)
from flatnav.metrics import compute_metrics
from flatnav.radio_link import driven_thrusts
from flatnav.sim.simulation import Simulation
from flatnav.state import VehicleState
from services.manifest import load_manifest
from services.card.ports import READ_TIMEOUT_S, RETRY_S, FdPort, SerialPort
from services.launcher import SerialPair
from services.mcap_log import McapLog, load_messages, read_log, recorded_config
from services.priority import router_priority, set_priority
from services.signing import load_key

CAMERA_PATH = "/camera.mjpg"
JPEG_QUALITY = 95                # the video link's compression (the receiver's MJPEG)
CLIENT_WAIT_S = 0.5              # a stream client checks this often whether the phantom stopped
ABOVE_THE_FLIGHT = 10            # priority over every flight service: the vehicle is not theirs
STALL_S = 0.005                  # the loop this far behind its step: the vehicle stalled
PREFIX = "phantom"               # the recording's key prefix: not a flight's
_TIME_BASE = re.compile(r"time base: t = 0 at CLOCK_MONOTONIC ([0-9.]+) s")
_ESTIMATOR_BASE = re.compile(r"wall clock started at .*t = 0 at CLOCK_MONOTONIC ([0-9.]+) s")
_COMMAND_LAG = re.compile(r"commands arrived ([0-9.]+) ms after their time")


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


class PtyLink(FdPort):
    """A new pseudo-terminal, as hardware in the loop makes it (``SerialPair``): the flight's
    radio opens ``path``; the phantom reads the other side, as the card's process reads its
    own (services/card/ports.py)."""

    def __init__(self):
        self.pair = SerialPair()
        super().__init__(self.pair.master)
        self.path = self.pair.device

    def close(self) -> None:
        self.pair.close()


class LinkReader:
    """The radio link read in a thread of its own, each read stamped with the phantom's time
    of its arrival. A pseudo-terminal's bytes are moved by the kernel's tty worker, which a
    machine busy with real-time processes can hold back for hundreds of milliseconds; the
    reader waits for them, the vehicle's loop never does (a vehicle does not stop in the
    air while its link is late)."""

    def __init__(self, link, clock):
        self.link, self.clock = link, clock
        self.stop = threading.Event()
        self.arrivals: queue.Queue[tuple[float, bytes]] = queue.Queue()
        self.thread = threading.Thread(target=self._read, name="radio-link", daemon=True)
        self.thread.start()

    def _read(self) -> None:
        while not self.stop.is_set():
            try:
                data = self.link.read()
            except (OSError, EOFError):   # a lost port (a serial device gone): reopened
                self.link.lost()          # after RETRY_S, as the card's process does
                self.stop.wait(RETRY_S)
                continue
            if data:
                self.arrivals.put((self.clock(), data))

    def next(self, timeout: float) -> tuple[float, bytes] | None:
        """The next arrival (its time, its bytes), waiting up to ``timeout`` s; None."""
        try:
            return self.arrivals.get(timeout=max(0.0, timeout))
        except queue.Empty:
            return None

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5 * READ_TIMEOUT_S)
        self.link.close()


class Phantom:
    """The vehicle: the card's firmware on the link's bytes, eq. 1 on the thrusts it drives,
    the camera; the messages of its truth, to record."""

    def __init__(self, cfg: Config, key: bytes | None = None):
        # eq. 1 steps at the simulator's own step (1 ms), each on the card's latest output:
        # the joystick voltages change when the card writes its DAC, whenever that is, not
        # on a control period of the flight's (the two clocks are not in step)
        self.period = cfg.sim.dt_s
        self.sim = Simulation(replace(cfg, control=replace(cfg.control,
                                                           rate_hz=1.0 / self.period)))
        self.card = Card(cfg.radio, key)
        self.output: CardOutput | None = None
        self._record_every = max(1, round(1.0 / (cfg.control.rate_hz * self.period)))
        self._steps = 0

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
        """The step ending at ``t``: (messages to record, rendered frames); the state is
        recorded once per control period of the scenario."""
        record: list[Message] = []
        self._drive(self.card.tick(t), record)
        thrust = self.output.thrust if self.output is not None else (0.0,) * 4
        frames = [self.sim.frame(slot) for slot in self.sim.advance(thrust)]
        self._steps += 1
        if self._steps % self._record_every == 0:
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
    set_priority(router_priority(load_manifest()) + ABOVE_THE_FLIGHT, os.environ,
                 logging.getLogger("phantom"))
    link = PtyLink() if port is None else SerialPort(port, cfg.radio.baud)
    where = port or link.path
    feed = FrameFeed()
    server = http.server.ThreadingHTTPServer(("127.0.0.1", camera_port), _handler(feed))
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, name="camera-stream", daemon=True).start()
    url = f"http://127.0.0.1:{server.server_address[1]}{CAMERA_PATH}"
    log = McapLog(out / "phantom.mcap", PREFIX, config=config_to_dict(cfg))
    phantom = Phantom(cfg, load_key(cfg.radio, os.environ))
    by_type = {SIM_STATE.type: SIM_STATE, SIM_TARGET_TRUTH.type: SIM_TARGET_TRUTH,
               CARD_OUTPUT.type: CARD_OUTPUT}
    frames = stalls = 0
    longest_stall, in_stall = 0.0, False
    t0 = time.monotonic()
    reader = LinkReader(link, lambda: time.monotonic() - t0)
    report(f"radio port: {where}")
    report(f"camera: {url}")
    report(f"fly it: flatnav run --endpoint radio --port {where} --camera {url}", flush=True)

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
                behind = now - tick * phantom.period   # the vehicle's time stood still
                stalls += behind > STALL_S and not in_stall
                in_stall = behind > STALL_S
                longest_stall = max(longest_stall, behind)
                msgs, images = phantom.step(tick * phantom.period)
                write(msgs)
                for image in images:
                    ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
                    feed.publish(jpeg.tobytes())
                    frames += 1
                tick += 1
                continue
            arrival = reader.next(tick * phantom.period - now)   # until the step, or bytes
            if arrival is not None:
                write(phantom.feed(arrival[1], arrival[0]))
    finally:
        feed.close()
        server.shutdown()
        server.server_close()
        reader.close()
        log.close()
    s = phantom.sim.state
    summary = {"t0_monotonic": t0, "sim_s": s.t, "frames": frames, "card": phantom.card.summary(),
               "stalls": {"over_s": STALL_S, "count": stalls, "longest_s": longest_stall},
               "final": {"x": s.x, "y": s.y, "z": s.z}, "diverged": phantom.sim.diverged}
    (out / "phantom.json").write_text(json.dumps(summary, indent=2) + "\n")
    report(f"phantom: {s.t:.2f} s flown, {frames} frames served, {stalls} stalls over "
           f"{1e3 * STALL_S:.0f} ms (longest {1e3 * longest_stall:.0f} ms), "
           f"card {phantom.card.summary()}; "
           f"wrote {out / 'phantom.mcap'}")
    return summary


class CompareError(ValueError):
    pass


def truth_metrics(flight: Path, phantom: Path) -> dict:
    """The radio flight in ``flight`` measured against the phantom's truth in ``phantom``."""
    log = flight / "camera.log"
    base = _TIME_BASE.search(log.read_text()) if log.is_file() else None
    if base is None:
        raise CompareError(f"{log}: no camera time base (not a radio endpoint flight?)")
    try:
        t0 = json.loads((phantom / "phantom.json").read_text())["t0_monotonic"]
        wall = json.loads((flight / "metrics.json").read_text())["wall_s"]
    except (OSError, ValueError, KeyError) as exc:
        raise CompareError(f"incomplete recordings: {exc}") from None
    log = read_log(flight / "flight.mcap")
    recorded = recorded_config(log)
    if recorded is None:
        raise CompareError(f"{flight / 'flight.mcap'}: no config recorded")
    cfg = config_from_dict(recorded[0])
    msgs = load_messages(log, recorded[1])
    phantom_msgs = load_messages(phantom / "phantom.mcap", PREFIX)
    truth = phantom_msgs[SIM_STATE.key]
    if not truth or not msgs.get(CONTROL_COMMAND.key):
        raise CompareError("nothing to compare: no truth or no commands recorded")
    offset = float(base.group(1)) - t0          # phantom time of the flight's t = 0
    tp = np.array([s.t for s in truth]) - offset
    x = np.array([s.vector() for s in truth])
    x[:, 8] = np.unwrap(x[:, 8])                # yaw, interpolated across +-pi
    times = [c.t for c in msgs[CONTROL_COMMAND.key] if tp[0] <= c.t <= tp[-1]]
    at = np.array([np.interp(times, tp, x[:, i]) for i in range(12)]).T
    at[:, 8] = (at[:, 8] + np.pi) % (2 * np.pi) - np.pi
    msgs[SIM_STATE.key] = [VehicleState.from_vector(t, s) for t, s in zip(times, at)]
    out = compute_metrics(cfg, msgs, wall)
    out["clock_offset_s"] = offset
    delays = command_delays(cfg, msgs[CONTROL_COMMAND.key], phantom_msgs[CARD_OUTPUT.key],
                            offset)
    out["command_delay_s"] = float(np.median(delays)) if delays else None
    out["command_delay_max_s"] = max(delays, default=None)   # a link late under load
    out["video_latency_s"] = video_latency([f.t - offset for f in
                                            phantom_msgs[SIM_TARGET_TRUTH.key]],
                                           [v.t for v in msgs.get(VISION_TARGET.key, [])])
    out.update(estimator_timing(flight, float(base.group(1)), out["command_delay_s"]))
    out["suggested"] = suggested_settings(cfg, out["command_delay_s"], out["video_latency_s"],
                                          out["command_arrival_to_card_s"])
    return out


def estimator_timing(flight: Path, camera_t0: float, command_delay: float | None) -> dict:
    """The hops the estimator's log gives (services/estimator/driver.py): its clock's offset
    from the camera's (its t = 0 is the least latency of the first targets, so its ticks run
    that much after the camera's), the median from a command's stamp to its arrival there,
    on its clock, and what is left to the card driving it (medians subtracted)."""
    text = (flight / "estimator.log").read_text() if (flight / "estimator.log").is_file() else ""
    base, lag = _ESTIMATOR_BASE.search(text), _COMMAND_LAG.search(text)
    offset = float(base.group(1)) - camera_t0 if base else None
    lag_s = float(lag.group(1)) * 1e-3 if lag else None
    rest = (command_delay - offset - lag_s
            if None not in (command_delay, offset, lag_s) else None)
    return {"estimator_clock_offset_s": offset, "command_arrival_lag_s": lag_s,
            "command_arrival_to_card_s": rest}


SUGGESTED_WHY = {"estimator.command_delay_s": "none: each command acts from its arrival",
                 "estimator.command_arrival_delay_s": "a command's arrival at the estimator -> "
                                                      "the card, plus the video's latency",
                 "control.lead_s": "the link's delay plus the video's, plus half a control "
                                   "period"}


def suggested_settings(cfg: Config, link_s: float | None, video_s: float | None,
                       arrival_to_card_s: float | None = None) -> dict:
    """The settings a flight on this link needs: a frame stamped t shows the vehicle at
    t - video latency, and a command acts on it when the card drives it, so against its
    frames a command acts the video's latency after that (services/estimator/node.py). The
    estimator sees each command's arrival, which follows the machine's load as the card
    does, so it applies each from there (``arrival_to_card_s`` on, plus the video's) rather
    than at a fixed delay from its stamp; control leads by the link's delay plus the video's."""
    if link_s is None or video_s is None:
        return {}
    out = {"control.lead_s": link_s + video_s + hold_lead_s(cfg.control)}
    if arrival_to_card_s is not None:
        out |= {"estimator.command_delay_s": 0.0,
                "estimator.command_arrival_delay_s": arrival_to_card_s + video_s}
    return out


def video_latency(rendered: list[float], stamps: list[float]) -> float | None:
    """Median time from a frame's render to its capture stamp, on the flight's clock: each
    stamp matched to the latest render at or before it (the stream's latency is well under
    a frame period)."""
    rendered = np.sort(np.asarray(rendered, float))
    stamps = np.asarray(stamps, float)
    i = np.searchsorted(rendered, stamps, side="right") - 1
    lat = stamps[i >= 0] - rendered[i[i >= 0]]
    return float(np.median(lat)) if lat.size else None


def command_delays(cfg: Config, commands: list, outputs: list, offset: float) -> list[float]:
    """Each command's time from its stamp to the phantom's card driving it, on the flight's
    clock (their median is ``estimator.command_delay_s``): each command matched to the first
    output after it with the very thrusts the link's codes give it."""
    driven: dict[tuple, list[float]] = {}
    for o in outputs:
        driven.setdefault(tuple(o.thrust), []).append(o.t - offset)
    delays = []
    for c in commands:
        later = [t for t in driven.get(driven_thrusts(cfg.radio, c.thrust), ()) if t >= c.t]
        if later:
            delays.append(later[0] - c.t)
    return delays
