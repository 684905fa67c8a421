"""The recorder's driver (services/recorder/driver.py) on a stand-in bus: what goes in the file."""
import threading
from types import SimpleNamespace

from conftest import hover_state
from flatnav.config import Config
from flatnav.messages import (LOCKSTEP_ACK, SIM_CAMERA, SIM_STATE, VISION_TARGET, LockstepAck,
                              RawImage, Time, VisionTarget, encode)
from flatnav.lockstep import Barrier
from services.manifest import load_manifest
from services.mcap_log import read_log
from services.recorder.driver import RESEND_WINDOW_S, RecorderDriver

PREFIX = "rec"


class _Bus:
    prefix = PREFIX

    def __init__(self):
        self.handler = self.on_arrival = None
        self.published = []    # (topic, message) the recorder sent: its acks
        self.queued = []       # arrived, not yet handed to the handler (as zenoh's queue)

    def publish(self, topic, msg):
        self.published.append((topic, msg))

    def serve_store(self, latest):
        pass

    def subscribe_raw(self, handler, on_arrival=None, on_miss=None):
        self.handler, self.on_arrival, self.on_miss = handler, on_arrival, on_miss

    def fetch_latest(self, topic, timeout_s=2.0):
        return None

    def settle_misses(self, timeout_s):
        pass

    def send(self, topic, msg, handled: bool = True):
        """``handled``: the recorder's thread takes it at once (else it stays queued)."""
        key, payload = topic.full_key(PREFIX), msg if isinstance(msg, bytes) else encode(msg)
        self.queued.append((key, payload, self.on_arrival(key, payload)))
        if handled:
            self.spin()

    def spin(self, timeout=0.0):
        items, self.queued = self.queued, []
        for item in items:
            self.handler(*item)
        return len(items)


def _recorder(path, bus=None):
    manifest = load_manifest()
    ctx = SimpleNamespace(args={"out": str(path), "mode": "lockstep"}, cfg=Config(),
                          manifest=manifest,
                          name="recorder", entry=manifest.nodes["recorder"])
    bus = bus or _Bus()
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
    """A key's payloads are remembered for RESEND_WINDOW_S of sim time, however many: a
    state lost and recovered late (a second try, 3 s of wall time on: thousands of lockstep
    states later) after the sim's resend of it is recorded once; an older one again."""
    rec, bus = _recorder(tmp_path / "f.mcap")
    ts = [0.01 * i for i in range(2000)] + [RESEND_WINDOW_S + 1.0]
    for t in ts + ts[100:101] + ts[:1]:
        bus.send(SIM_STATE, hover_state(t))
    rec.finish()
    states = [p for k, p, _, _ in read_log(tmp_path / "f.mcap").records if "/view/" not in k]
    assert states == [encode(hover_state(t)) for t in ts + ts[:1]]
    assert rec.resent == 1


def test_a_sample_recovered_late_does_not_replace_a_newer_one_in_memory(tmp_path):
    """The bus's memory (what a restarted node catches up from) keeps each key's newest."""
    rec, bus = _recorder(tmp_path / "f.mcap")
    for t in (0.1, 0.3, 0.2):   # 0.2 recovered late
        bus.send(SIM_STATE, hover_state(t))
    rec.finish()
    assert rec.latest[SIM_STATE.full_key(PREFIX)] == encode(hover_state(0.3))
    states = [p for k, p, _, _ in read_log(tmp_path / "f.mcap").records if "/view/" not in k]
    assert states == [encode(hover_state(t)) for t in (0.1, 0.3, 0.2)]   # as they came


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


def test_a_killed_recorders_messages_are_taken_from_its_journal_into_the_next_part(tmp_path):
    """Killed (never closed) with messages it had received and not written, and some only
    queued: the next recorder of the flight writes exactly those into its part, each once,
    resends included only once, then removes the dead one's journal; a recorder that
    finishes its part removes its own."""
    from services.recorder.driver import FLUSH_EVERY_MESSAGES

    first = tmp_path / "flight.mcap"
    rec, bus = _recorder(first)
    n = 3 * FLUSH_EVERY_MESSAGES + 11
    sent = [hover_state(0.01 * i) for i in range(n)]
    for i, st in enumerate(sent):
        bus.send(SIM_STATE, st, handled=i < n - 5)   # the last 5 still in zenoh's queue
    bus.send(SIM_STATE, sent[-8], handled=False)     # a resend of one it has
    in_first = [p for k, p, _, _ in read_log(first).records if k.endswith("/sim/state")]
    assert len(in_first) < n - 5                     # the unflushed chunk, as a SIGKILL leaves it
    second = tmp_path / "flight.part1.mcap"
    rec2, bus2 = _recorder(second)                   # the restart, while the first is dead
    assert rec2.recovered == n - len(in_first)
    assert not (tmp_path / "flight.mcap.journal").exists()
    bus2.send(SIM_STATE, sent[-1])                   # the sim sends its waiting state again
    bus2.send(SIM_STATE, sent[len(in_first) - 2])    # and a frame's, in the first part
    bus2.send(SIM_STATE, hover_state(0.01 * n))
    rec2.finish()
    in_second = [p for k, p, _, _ in read_log(second).records if k.endswith("/sim/state")]
    assert in_first + in_second == [encode(st) for st in sent + [hover_state(0.01 * n)]]
    assert list(tmp_path.glob("*.journal")) == []


class _RacingBus(_Bus):
    """A resend that arrives on zenoh's thread the moment the subscription is declared,
    before the restarted recorder has read the dead one's journal."""

    def __init__(self, resend):
        super().__init__()
        self.resend, self.arrival = resend, None

    def subscribe_raw(self, handler, on_arrival=None, on_miss=None):
        super().subscribe_raw(handler, on_arrival, on_miss)
        key, payload = SIM_STATE.full_key(PREFIX), encode(self.resend)
        arrived = lambda: self.queued.append((key, payload, on_arrival(key, payload)))
        self.arrival = threading.Thread(target=arrived)
        self.arrival.start()
        self.arrival.join(0.5)   # without a wait in on_arrival, it is taken here, first


def test_a_resend_arriving_while_a_restarted_recorder_takes_over_is_recorded_once(tmp_path):
    """The sim sends its waiting state again as the recorder restarts (lockstep): if it
    arrives before the dead recorder's journal is read, it must still be known as held."""
    from services.recorder.driver import FLUSH_EVERY_MESSAGES

    first = tmp_path / "flight.mcap"
    rec, bus = _recorder(first)
    sent = [hover_state(0.01 * i) for i in range(FLUSH_EVERY_MESSAGES)]
    for st in sent:
        bus.send(SIM_STATE, st)
    # killed right after a flush: every state in its part, and in its journal
    assert sum(k.endswith("/sim/state") for k, _, _, _ in read_log(first).records) == len(sent)
    rec2, bus2 = _recorder(tmp_path / "flight.part1.mcap", _RacingBus(sent[-1]))
    bus2.arrival.join(5.0)
    bus2.spin()
    rec2.finish()
    states = [p for part in ("flight.mcap", "flight.part1.mcap")
              for k, p, _, _ in read_log(tmp_path / part).records if k.endswith("/sim/state")]
    assert states == [encode(st) for st in sent]


def test_the_journal_reads_back_whole_records_only(tmp_path):
    from services.recorder.journal import Journal, earlier_journals, read_journal

    j = Journal(tmp_path / "flight.part2.mcap")
    assert [j.append("a/b", b"x" * k) for k in (0, 3, 70000)] == [1, 2, 3]
    whole = j.path.read_bytes()
    j.path.write_bytes(whole[:-10])   # a record cut short (a full disk)
    assert [(s, k, len(p)) for s, k, p in read_journal(j.path)] == [(1, "a/b", 0), (2, "a/b", 3)]
    for name in ("flight.mcap", "flight.part1.mcap", "flight.part10.mcap", "other.mcap"):
        (tmp_path / (name + ".journal")).write_bytes(b"")
    assert [p.name for p in earlier_journals(tmp_path / "flight.part2.mcap")] == [
        "flight.mcap.journal", "flight.part1.mcap.journal", "flight.part10.mcap.journal"]
