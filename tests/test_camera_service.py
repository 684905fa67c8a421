"""The camera service (services/camera/): a video file written here with OpenCV from rendered
frames, played as its own process on Zenoh: every frame once, in order, at the file's timing;
an unopenable source exits 2 with one line."""
from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest

from conftest import ROOT, service_argv, spin_until
from flatnav.config import Config
from flatnav.messages import CAMERA_IMAGE
from flatnav.mission import start_state
from flatnav.sim.render import Renderer
from services.camera.capture import to_mono8
from services.vision.node import frame_from_message

FPS, FRAMES = 10.0, 12


def _video(path, cfg: Config) -> list[np.ndarray]:
    """A 640 x 480 MJPG file of rendered frames (the target moving across), and the frames."""
    renderer = Renderer(cfg.camera, cfg.target, cfg.sim, cfg.vehicle)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (640, 480))
    assert writer.isOpened()
    frames = []
    s0 = start_state(cfg)
    for k in range(FRAMES):
        s = type(s0).at_rest(k / FPS, 6.0 + 0.1 * k, -4.0, 12.0)
        grey = renderer.render(s, np.random.default_rng(k))
        frames.append(grey)
        writer.write(cv2.cvtColor(cv2.resize(grey, (640, 480)), cv2.COLOR_GRAY2BGR))
    writer.release()
    return frames


def test_to_mono8_resizes_and_greys():
    bgr = np.zeros((480, 640, 3), np.uint8)
    bgr[:, 320:] = (0, 0, 255)   # red right half
    grey = to_mono8(bgr, 320, 240)
    assert grey.shape == (240, 320) and grey.dtype == np.uint8
    assert grey[:, :150].max() == 0 and abs(int(grey[:, 170:].mean()) - 76) <= 1   # 0.299 R


@pytest.mark.timeout(120)
def test_a_video_file_is_published_frame_by_frame_at_its_timing(harness, tmp_path):
    cfg = Config()
    video = tmp_path / "flight.avi"
    rendered = _video(video, cfg)
    bus = harness.bus
    got = []
    bus.subscribe(CAMERA_IMAGE, got.append)
    log = tmp_path / "camera.log"
    proc = harness.spawn(service_argv("camera", "--profile", "hardware", "--source", str(video)),
                         log_path=log)
    harness.wait_alive(["camera"], timeout_s=30.0,
                       check=lambda: proc.poll() is None or pytest.fail(log.read_text()))
    assert spin_until(bus, lambda: len(got) >= FRAMES, 30.0), log.read_text()
    # the file's end stops the service: nothing more comes than it counted publishing
    assert proc.wait(timeout=30) == 0, log.read_text()
    assert f"{FRAMES} frames published" in log.read_text()
    bus.spin()
    assert len(got) == FRAMES, log.read_text()
    times = [m.time_s() for m in got]
    assert times == pytest.approx([k / FPS for k in range(FRAMES)], abs=1e-3)
    for m, frame in zip(got, rendered):
        assert (m.width, m.height, m.encoding) == (320, 240, "mono8")
        diff = np.abs(frame_from_message(m).astype(int) - frame.astype(int))
        assert diff.mean() < 6.0          # MJPG is lossy; a wrong or shifted frame is not


@pytest.mark.parametrize("source", ["/no/such/video.avi", "9"])
def test_an_unopenable_source_exits_2_with_one_line(source):
    proc = subprocess.run([sys.executable, "-m", "services.camera", "--source", source],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot open video source" in lines[0], proc.stderr


class _FakeLive:
    """A live source: ``buffered`` frames already waiting, then one per period; ``dies_after``
    grabs and it stops delivering."""

    def __init__(self, buffered: int, period: float, dies_after: int = 10 ** 9):
        self.buffered, self.period, self.left = buffered, period, dies_after
        self.grabs = 0

    def get(self, prop):
        return 1.0 / self.period if prop == cv2.CAP_PROP_FPS else 0.0

    def grab(self):
        self.grabs += 1
        self.left -= 1
        if self.left < 0:
            return False
        if self.buffered:
            self.buffered -= 1
        else:
            import time
            time.sleep(self.period)
        return True

    def retrieve(self):
        return True, np.full((240, 320, 3), self.grabs, np.uint8)

    def release(self):
        pass


def _driver(monkeypatch, caps):
    from types import SimpleNamespace

    import services.camera.driver as driver
    from services.bus import InprocBus
    from services.camera.capture import SourceError

    def fake_open(source):
        cap = caps.pop(0)
        if cap is None:
            raise SourceError("cannot open video source '0'")
        return cap

    monkeypatch.setattr(driver, "open_source", fake_open)
    bus = InprocBus()
    got = []
    bus.subscribe(CAMERA_IMAGE, got.append)
    ctx = SimpleNamespace(cfg=Config(), args={"source": "0"})
    return driver.CameraDriver(ctx, bus), bus, got


def test_a_live_source_drops_and_counts_the_frames_it_fell_behind_on(monkeypatch):
    cam, bus, got = _driver(monkeypatch, [_FakeLive(buffered=3, period=0.02)])
    cam.poll(0.0)
    while bus.spin():
        pass
    assert cam.dropped == 3 and cam.published == 1 and len(got) == 1
    assert frame_from_message(got[0])[0, 0] == 4   # the fresh (4th) grab, not a stale one


def test_a_lost_device_is_reopened_with_back_off(monkeypatch):
    import services.camera.driver as driver

    caps = [_FakeLive(0, 0.01, dies_after=1), None, None, _FakeLive(0, 0.01)]
    cam, bus, got = _driver(monkeypatch, caps)
    assert cam.poll(0.0) == 0.0 and cam.published == 1
    wait = cam.poll(1.0)                       # stops delivering: first wait
    assert cam.cap is None and wait == driver.BACKOFF_MIN_S
    waits = [cam.poll(1.0 + wait)]             # still unopenable: the wait doubles
    waits.append(cam.poll(1.0 + wait + waits[0]))
    assert waits == [2 * wait, 4 * wait] and cam.cap is None
    assert cam.poll(10.0) == 0.0 and cam.reopens == 1   # back
    cam.poll(10.0)
    assert cam.published == 2


def test_a_live_source_publishes_its_t0_on_this_hosts_clock_once(monkeypatch):
    """The estimator on wall time takes the camera's own t = 0 when it is on its boot's
    CLOCK_MONOTONIC (services/estimator/driver.py): the capture time of the first frame."""
    import time

    from flatnav.messages import CAMERA_TIME_BASE
    from services.host_clock import boot_id

    cam, bus, got = _driver(monkeypatch, [_FakeLive(buffered=0, period=0.001)])
    bases = []
    bus.subscribe(CAMERA_TIME_BASE, bases.append)
    before = time.monotonic()
    for _ in range(3):
        cam.poll(time.monotonic())
        while bus.spin():
            pass
    assert len(got) == 3 and len(bases) == 1
    (base,) = bases
    assert base.t == 0.0 and base.boot_id == boot_id() != ""
    assert before <= base.monotonic_s <= time.monotonic()
    assert got[0].time_s() == pytest.approx(0.0)   # the first frame is t = 0 there
