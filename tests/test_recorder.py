"""The recorder's driver (services/recorder/driver.py) on a stand-in bus: what goes in the file."""
from types import SimpleNamespace

from conftest import hover_state
from flatnav.config import Config
from flatnav.messages import (LOCKSTEP_ACK, SIM_CAMERA, SIM_STATE, VISION_TARGET, LockstepAck,
                              RawImage, Time, VisionTarget, encode)
from flatnav.lockstep import Barrier
from services.manifest import load_manifest
from services.mcap_log import read_log
from services.recorder.driver import RESEND_MEMORY, RecorderDriver

PREFIX = "rec"


class _Bus:
    prefix = PREFIX

    def __init__(self):
        self.handlers = []
        self.arrival = {}      # topic key -> handler of each message as it arrives
        self.published = []    # (topic, message) the recorder sent: its acks

    def on_arrival(self, topic, handler):
        self.arrival[topic.key] = handler

    def publish(self, topic, msg):
        self.published.append((topic, msg))

    def serve_store(self, latest):
        pass

    def subscribe_raw(self, handler):
        self.handlers.append(handler)

    def fetch_latest(self, topic, timeout_s=2.0):
        return None

    def spin(self, timeout=0.0):
        return 0

    def send(self, topic, msg):
        payload = msg if isinstance(msg, bytes) else encode(msg)
        if topic.key in self.arrival and not isinstance(msg, bytes):
            self.arrival[topic.key](msg)
        for h in self.handlers:
            h(topic.full_key(PREFIX), payload)


def _recorder(path):
    manifest = load_manifest()
    ctx = SimpleNamespace(args={"out": str(path), "mode": "lockstep"}, cfg=Config(),
                          manifest=manifest,
                          name="recorder", entry=manifest.nodes["recorder"])
    bus = _Bus()
    return RecorderDriver(ctx, bus), bus


def _frame(t_ns: int) -> RawImage:
    return RawImage(timestamp=Time(0, t_ns), frame_id="camera", width=2, height=1,
                    encoding="mono8", step=2, data=bytes([t_ns % 251, 7]))


def test_a_message_sent_again_is_recorded_once(tmp_path):
    """After a restart the lockstep sim sends the frames still awaited and its state again,
    and the planner its ack: in the file once each. A new payload at the same time, or a
    payload without a time, is recorded as it came."""
    rec, bus = _recorder(tmp_path / "f.mcap")
    ack = LockstepAck(t=0.2, service="planner", input="sim/state", input_t=0.2, next_t=None)
    flight = [(SIM_STATE, hover_state(0.1)), (SIM_CAMERA, _frame(100_000_000)),
              (SIM_CAMERA, _frame(133_000_000)), (SIM_STATE, hover_state(0.2)),
              (LOCKSTEP_ACK, ack)]
    for topic, msg in flight:
        bus.send(topic, msg)
    for topic, msg in flight[1:]:            # the resend after a restart
        bus.send(topic, msg)
    bus.send(SIM_STATE, hover_state(0.2, z=14.0))   # same time, other bytes
    bus.send(SIM_STATE, b"not json")
    bus.send(SIM_STATE, b"not json")
    rec.finish()
    got = [(k.split("/", 1)[1], p) for k, p, _, _ in read_log(tmp_path / "f.mcap").records
           if "/view/" not in k]   # the Foxglove views beside them
    expected = [(topic.key, encode(msg)) for topic, msg in flight]
    expected += [("sim/state", encode(hover_state(0.2, z=14.0))),
                 ("sim/state", b"not json"), ("sim/state", b"not json")]
    assert got == expected
    assert rec.resent == len(flight) - 1


def test_a_time_seen_long_ago_is_recorded_again(tmp_path):
    """Only the last RESEND_MEMORY payloads of a key are remembered."""
    rec, bus = _recorder(tmp_path / "f.mcap")
    ts = [0.01 * i for i in range(RESEND_MEMORY + 1)]
    for t in ts + ts[-RESEND_MEMORY:] + ts[:1]:
        bus.send(SIM_STATE, hover_state(t))
    rec.finish()
    states = [p for k, p, _, _ in read_log(tmp_path / "f.mcap").records if "/view/" not in k]
    assert states == [encode(hover_state(t)) for t in ts + ts[:1]]
    assert rec.resent == RESEND_MEMORY


def test_what_a_killed_recorder_loses_is_bounded_by_messages(tmp_path):
    """However fast the flight goes: the file as a SIGKILL would leave it, the recorder never
    polled (no wall time passed), holds all but the last FLUSH_EVERY_MESSAGES messages."""
    from services.recorder.driver import FLUSH_EVERY_MESSAGES

    rec, bus = _recorder(tmp_path / "f.mcap")
    n = 5 * FLUSH_EVERY_MESSAGES + 7
    for i in range(n):
        bus.send(SIM_STATE, hover_state(0.01 * i))
    log = read_log(tmp_path / "f.mcap")   # the file while the recorder still has it open
    states = [p for k, p, _, _ in log.records if k.endswith("/sim/state")]
    assert log.truncated is not None and len(states) >= n - FLUSH_EVERY_MESSAGES
    assert states == [encode(hover_state(0.01 * i)) for i in range(len(states))]


def test_in_lockstep_the_sim_steps_only_past_what_the_recorder_has(tmp_path):
    """The recorder is a member of the sim's barrier: it acknowledges each state and target as
    it arrives (and again when one is sent again), so a state lost on its way to the
    recorder (a router killed with it queued) holds the sim until it is sent again."""
    rec, bus = _recorder(tmp_path / "f.mcap")
    barrier = Barrier(["recorder"])
    barrier.state_published(0.0)
    bus.send(SIM_STATE, hover_state(0.0))
    target = VisionTarget(t=0.067, detected=False, u=None, v=None, area=None, est_u=None,
                          est_v=None, est_area=None)
    bus.send(VISION_TARGET, target)
    for _, ack in bus.published:
        barrier.on_ack(ack)
    assert barrier.open
    barrier.state_published(0.01)            # lost on its way: never reaches the recorder
    assert not barrier.open and barrier.waiting_on() == ["recorder"]
    bus.send(SIM_STATE, hover_state(0.01))   # sent again
    barrier.on_ack(bus.published[-1][1])
    assert barrier.open
    assert [(a.input, a.input_t, a.next_t) for _, a in bus.published] == [
        ("sim/state", 0.0, 0.0), ("vision/target", 0.067, 0.0), ("sim/state", 0.01, 0.01)]
    assert all(topic is LOCKSTEP_ACK and a.service == "recorder" for topic, a in bus.published)
