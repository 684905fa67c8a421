"""The in-process flight's recording, written on a thread of its own (services/log_writer.py):
the same bytes as a write on the loop's thread, nothing dropped when the writer is behind, a
failed write raised to the loop; and what the services import after their token imported
before the in-process flight's clock starts."""

import threading
import time

import numpy as np
import pytest
from msgspec.structs import replace

from flatnav.config import Config
from flatnav.messages import SIM_CAMERA, SIM_STATE, RawImage, encode
from flatnav.state import VehicleState
from services.foxglove.convert import FoxgloveView
from services.log_writer import QUEUE_MESSAGES, BackgroundLog
from services.manifest import load_manifest
from services.mcap_log import McapLog


def _messages(n: int):
    rng = np.random.default_rng(7)
    for k in range(n):
        t = 0.002 * k
        s = VehicleState.from_vector(t, list(rng.normal(size=12)))
        yield SIM_STATE.full_key(), encode(s), t
        if k % 15 == 0:   # camera frames, recorded as PNG, and their views
            frame = rng.integers(0, 255, (24, 32), dtype=np.uint8)
            yield SIM_CAMERA.full_key(), encode(RawImage.mono8(t, frame)), t


def test_the_file_is_the_bytes_of_a_write_on_the_loops_thread(tmp_path):
    cfg = Config()
    direct = McapLog(tmp_path / "direct.mcap", config={"a": 1}, view=FoxgloveView(cfg),
                     chunk_size=4096)
    background = BackgroundLog(McapLog(tmp_path / "bg.mcap", config={"a": 1},
                                       view=FoxgloveView(cfg), chunk_size=4096))
    n = 0
    for key, payload, t in _messages(3 * QUEUE_MESSAGES):   # more than the queue holds
        direct.write(key, payload, t)
        background.write(key, payload, t)
        n += 1
    direct.close()
    background.close()
    assert background.log.closed and background.log.messages == n
    assert (tmp_path / "bg.mcap").read_bytes() == (tmp_path / "direct.mcap").read_bytes()


class _SlowLog:
    """A log that takes its time, and may fail at one write."""

    def __init__(self, fail_at: int | None = None):
        self.written: list[float] = []
        self.fail_at, self.closed = fail_at, False
        self.threads: set[str] = set()

    def write(self, key, payload, t):
        self.threads.add(threading.current_thread().name)
        if len(self.written) == self.fail_at:
            self.fail_at = None
            raise OSError(28, "No space left on device")
        time.sleep(1e-5)
        self.written.append(t)

    def close(self):
        self.closed = True


def test_a_writer_behind_holds_the_loop_back_and_drops_nothing():
    slow = _SlowLog()
    log = BackgroundLog(slow)
    ts = [0.001 * k for k in range(4 * QUEUE_MESSAGES)]
    for t in ts:
        log.write("k", b"x", t)
    log.close()
    assert slow.written == ts and slow.closed
    assert slow.threads == {"mcap-writer"}   # off the loop's thread


def test_a_failed_write_is_raised_to_the_loop_and_the_file_still_closed():
    slow = _SlowLog(fail_at=5)
    log = BackgroundLog(slow)
    with pytest.raises(OSError, match="No space"):
        for k in range(10 * QUEUE_MESSAGES):
            log.write("k", b"x", float(k))
    log.close()   # raised once, not again
    assert slow.closed and len(slow.written) < 10 * QUEUE_MESSAGES

    late = _SlowLog(fail_at=2)
    log = BackgroundLog(late)
    for k in range(3):
        log.write("k", b"x", float(k))
    with pytest.raises(OSError):   # no write came after the failure: close raises it
        log.close()
    assert late.closed


def test_warm_modules_are_each_nodes_once():
    manifest = load_manifest()
    nodes = manifest.in_process()
    warm = manifest.warm_modules(nodes)
    assert "filterpy.kalman" in warm and len(warm) == len(set(warm))
    assert set(warm) == {m for n in nodes for m in manifest.nodes[n].warm}


@pytest.mark.flight
def test_an_inproc_flight_imports_the_warm_modules_before_it_flies(tmp_path):
    from services.inproc import run_inproc

    manifest = load_manifest()
    manifest.nodes["vision"] = replace(manifest.nodes["vision"], warm=["flatnav_no_such_module"])
    with pytest.raises(ModuleNotFoundError, match="flatnav_no_such_module"):
        run_inproc(Config(), tmp_path, progress=False, manifest=manifest)
    assert not (tmp_path / "metrics.json").exists()
