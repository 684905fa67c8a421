"""Integration over real Zenoh on loopback: the transport, one service, the recorder."""
import hashlib
import itertools
import json
import os
import signal
import subprocess
import threading
import time

import pytest

from conftest import (hover_state, service_argv, spin_until, stop_process, wait_matched,
                      wait_until)
from flatnav.messages import (CONTROL_COMMAND, LOCKSTEP_ACK, MAX_PAYLOAD_BYTES, MISSION_STATUS,
                              SIM_STATE, LockstepAck, MissionStatus, encode)
from services.mcap_log import read_log
from services.zenoh_bus import ZenohConfigError, ZenohSettings

pytestmark = pytest.mark.timeout(120)


def test_settings_from_the_environment(tmp_path):
    s = ZenohSettings.from_env({"ZENOH_CONNECT": "tcp/127.0.0.1:7447, tcp/127.0.0.1:7448",
                                "ZENOH_LISTEN": "tcp/127.0.0.1:0"})
    assert s.connect == ("tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448")
    assert s.listen == ("tcp/127.0.0.1:0",)
    conf = s.to_config()
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("connect/endpoints")) == list(s.connect)
    with pytest.raises(ZenohConfigError, match="ZENOH_CONNECT"):
        ZenohSettings.from_env({}).to_config()
    good = tmp_path / "zenoh.json5"
    good.write_text('{mode: "client", connect: {endpoints: ["tcp/127.0.0.1:7447"]},'
                    ' scouting: {multicast: {enabled: false}}}')
    conf = ZenohSettings.from_env({"ZENOH_CONFIG": str(good)}).to_config()
    assert json.loads(conf.get_json("mode")) == "client"
    bad = tmp_path / "bad.json5"
    bad.write_text("{mode: ")
    with pytest.raises(ZenohConfigError, match="bad.json5"):
        ZenohSettings.from_env({"ZENOH_CONFIG": str(bad)}).to_config()


@pytest.mark.timeout(20)
def test_spin_returns_when_a_signal_handler_outlasts_its_wait(bus_factory):
    """A SIGTERM handled during spin's wait, for longer than the wait, must not make the
    wait endless (a card stopping after its last message never exited: CPython 3.11's
    SimpleQueue.get(timeout) waits forever then)."""
    bus = bus_factory("idle")
    main = threading.get_ident()
    handled, done = threading.Event(), threading.Event()

    def slow_handler(*_):
        time.sleep(0.02)
        handled.set()

    def interrupt_the_waits():
        delays = itertools.cycle((0.001, 0.002, 0.003, 0.004))
        while not done.is_set():   # one signal at a time, at varied points of the waits
            time.sleep(next(delays))
            handled.clear()
            signal.pthread_kill(main, signal.SIGUSR1)
            handled.wait(1.0)

    previous = signal.signal(signal.SIGUSR1, slow_handler)
    kicker = threading.Thread(target=interrupt_the_waits)
    kicker.start()
    try:
        t0 = time.monotonic()
        for _ in range(40):
            bus.spin(timeout=0.005)
        took = time.monotonic() - t0
    finally:
        done.set()
        kicker.join()
        signal.signal(signal.SIGUSR1, previous)
    assert took < 5.0   # 40 waits of 5 ms and 20 ms handlers: about 1 s


def test_bus_delivers_in_order_and_drops_bad_input(bus_factory):
    a, b = bus_factory("a"), bus_factory("b")
    got, invalid = [], []
    b.subscribe(SIM_STATE, got.append, on_invalid=invalid.append)
    key = SIM_STATE.full_key(a.prefix)
    assert wait_matched(a, SIM_STATE)
    a.publish(SIM_STATE, hover_state(1.0))
    a.publish_raw(key, b"{not json")
    a.publish_raw(key, b'{"t": 1.5}')                                    # wrong schema
    nan_z = encode(hover_state(1.6)).replace(b'"z":15.0', b'"z":NaN')
    assert b'"z":NaN' in nan_z
    a.publish_raw(key, nan_z)
    a.publish_raw(key, b" " * (MAX_PAYLOAD_BYTES + 1))                   # oversized
    a.publish(SIM_STATE, hover_state(0.5))                              # time went backwards
    for t in (2.0, 3.0):
        a.publish(SIM_STATE, hover_state(t))
    assert spin_until(b, lambda: len(got) + len(invalid) >= 8)
    assert [m.t for m in got] == [1.0, 2.0, 3.0]
    assert len(invalid) == 5 and b.drops.counts["sim/state"] == 5


def test_messages_on_different_keys_arrive_in_publication_order(bus_factory):
    """The lockstep relies on it (zenoh-python reorders keys unless callbacks are direct)."""
    a, b = bus_factory("a"), bus_factory("b")
    got = []
    makers = ((SIM_STATE, hover_state),
              (MISSION_STATUS, lambda t: MissionStatus(t=t, phase="track", detail="")),
              (LOCKSTEP_ACK, lambda t: LockstepAck(t=t, service="planner", input="sim/state",
                                                   input_t=t, next_t=None)))
    for topic, _ in makers:
        b.subscribe(topic, lambda m, k=topic.key: got.append((k, m.t)))
    assert wait_matched(a, *(topic for topic, _ in makers))
    sent = []
    for i in range(3000):
        topic, make = makers[i % 3]
        a.publish(topic, make(float(i)))
        sent.append((topic.key, float(i)))
    assert spin_until(b, lambda: len(got) >= len(sent), 30.0)
    assert got == sent


def test_direct_delivery_keeps_order_and_reraises_a_handler_error(bus_factory):
    a, b = bus_factory("a"), bus_factory("b", direct=True)
    got = []

    def handler(msg):
        if msg.t == 13.0:
            raise RuntimeError("handler bug at t = 13")
        got.append(msg.t)

    b.subscribe(SIM_STATE, handler)
    b.subscribe(MISSION_STATUS, lambda m: got.append(("status", m.t)))
    assert wait_matched(a, SIM_STATE, MISSION_STATUS)
    for t in range(10):
        a.publish(SIM_STATE, hover_state(float(t)))
        a.publish(MISSION_STATUS, MissionStatus(t=float(t), phase="track", detail=""))
    assert wait_until(lambda: len(got) == 20, 10.0)
    assert got == [x for t in range(10) for x in (float(t), ("status", float(t)))]
    assert b.spin(timeout=0.01) == 0   # nothing queued: handled on zenoh's thread
    a.publish(SIM_STATE, hover_state(13.0))
    with pytest.raises(RuntimeError, match="handler bug"):
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            b.spin(timeout=0.05)


def test_liveliness_comes_and_goes(bus_factory):
    watcher, service = bus_factory("watcher"), bus_factory("service")
    alive = watcher.watch_alive()
    service.declare_alive("vision")
    assert wait_until(lambda: "vision" in alive, 10.0)
    service.close()
    assert wait_until(lambda: "vision" not in alive, 10.0)


def test_a_service_answers_survives_bad_input_and_stops_on_sigterm(router, bus_factory, spawn):
    _, prefix, env = router
    bus = bus_factory()
    alive = bus.watch_alive()
    commands = []
    bus.subscribe(CONTROL_COMMAND, commands.append)
    proc = spawn(service_argv("control"), env, stderr=subprocess.PIPE)
    assert wait_until(lambda: "control" in alive, 60.0), "control never came up"
    key = SIM_STATE.full_key(prefix)
    bus.publish_raw(key, b"\xff\xfe garbage")
    bus.publish_raw(key, b'{"t": NaN}')
    bus.publish(SIM_STATE, hover_state(5.0))
    assert spin_until(bus, lambda: commands, 10.0), "no command for a valid state"
    assert commands[-1].t == 5.0 and commands[-1].mode in ("hover", "failsafe")
    assert proc.poll() is None
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=10) == 0
    log = proc.stderr.read().decode()
    assert "SIGTERM received" in log and "dropped 2 invalid messages" in log
    assert wait_until(lambda: "control" not in alive, 10.0)


def test_service_exit_codes(tmp_path, spawn):
    env = {k: v for k, v in os.environ.items() if not k.startswith("ZENOH_")}
    no_router = spawn(service_argv("vision"), env, stderr=subprocess.DEVNULL)
    assert no_router.wait(timeout=60) == 4
    from services.processes import free_port
    unreachable = spawn(service_argv("control"),
                        {**env, "ZENOH_CONNECT": f"tcp/127.0.0.1:{free_port()}"},
                        stderr=subprocess.DEVNULL)
    assert unreachable.wait(timeout=60) == 4
    bad = tmp_path / "bad.toml"
    bad.write_text("[mission]\naltitude_m = -3.0\n")
    bad_config = spawn(service_argv("planner", "--scenario", str(bad)),
                       {**env, "ZENOH_CONNECT": "tcp/127.0.0.1:9"}, stderr=subprocess.DEVNULL)
    assert bad_config.wait(timeout=60) == 2


def _start_recorder(router, bus_factory, spawn, path):
    _, prefix, env = router
    bus = bus_factory()
    alive = bus.watch_alive()
    proc = spawn(service_argv("recorder", "--out", str(path)), env)
    assert wait_until(lambda: "recorder" in alive, 60.0)
    assert wait_matched(bus, SIM_STATE)   # the recorder's subscription (prefix/**)
    return bus, proc


def _publish_for(bus, seconds, period=0.01):
    """States with t = their index, every ``period`` s of wall time; (t, wall) of each."""
    sent, n, end = [], 0, time.monotonic() + seconds
    while time.monotonic() < end:
        bus.publish(SIM_STATE, hover_state(float(n)))
        sent.append((float(n), time.monotonic()))
        n += 1
        time.sleep(period)
    return sent


def _recorded_states(path, prefix):
    log = read_log(path)
    key = SIM_STATE.full_key(prefix)
    ts = []
    for k, payload, _, _ in log.records:
        if k == key and payload.startswith(b"{"):
            ts.append(json.loads(payload)["t"])
    return log, ts


def test_recorder_after_sigkill_keeps_everything_older_than_a_second(router, bus_factory, spawn,
                                                                    tmp_path):
    path = tmp_path / "killed.mcap"
    bus, proc = _start_recorder(router, bus_factory, spawn, path)
    sent = _publish_for(bus, 3.0)
    killed_at = time.monotonic()
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    log, ts = _recorded_states(path, router[1])
    assert log.truncated, "a killed recorder cannot have finished the file"
    expected = [t for t, wall in sent if wall <= killed_at - 1.0]
    assert ts[:len(expected)] == expected and len(expected) > 100
    assert ts == [t for t, _ in sent][:len(ts)]   # in order, nothing invented


def test_recorder_finishes_the_file_on_sigterm(router, bus_factory, spawn, tmp_path):
    path = tmp_path / "stopped.mcap"
    bus, proc = _start_recorder(router, bus_factory, spawn, path)
    sent = _publish_for(bus, 1.0)
    bus.publish_raw(SIM_STATE.full_key(router[1]), b"not json")   # recorded as it was
    # the last message in the file (chunks flush every 0.5 s): every one before it came in
    assert wait_until(lambda: b"not json" in {p for _, p, _, _ in read_log(path).records},
                      10.0, 0.05)
    assert stop_process(proc) == 0
    log, ts = _recorded_states(path, router[1])
    assert log.truncated is None
    assert ts == [t for t, _ in sent]
    raw = [p for k, p, _, _ in log.records if p == b"not json"]
    assert raw == [b"not json"]
    schemas = {k: s for k, _, _, s in log.records}
    assert schemas[SIM_STATE.full_key(router[1])] == "flatnav.SimState"


_HELD_SUBSCRIBER = """
import hashlib, json, os, sys, time
from services.zenoh_bus import ZenohBus, ZenohSettings, open_session
bus = ZenohBus(open_session(ZenohSettings.from_env(os.environ)), os.environ["FLATNAV_PREFIX"])
got = []
bus.subscribe_raw(lambda key, payload: got.append(payload))
print("ready", flush=True)
n = int(sys.stdin.readline())   # zenoh queues what arrives meanwhile, as for the recorder
end = time.monotonic() + 30
while len(got) < n and time.monotonic() < end:
    bus.spin(timeout=0.1)
print(json.dumps([hashlib.sha1(p).hexdigest() for p in got]), flush=True)
bus.close()
"""


def _frame(i: int) -> bytes:
    """A camera frame of the paper's size (320 x 240 mono8), its number in the stamp."""
    from flatnav.messages import RawImage, Time
    return encode(RawImage(timestamp=Time(i, 0), frame_id="camera", width=320, height=240,
                           encoding="mono8", step=320, data=bytes([i % 251]) * (320 * 240)))


def test_a_starved_subscriber_reads_every_frame_as_it_was_sent(router, bus_factory):
    """The recorder behind on a loaded machine: it holds queued frames while the sim goes on.
    With zenoh's shared memory, the sim's pool took the held buffers back and later frames
    overwrote them (a recording's frame that read back as another frame, or as bytes that
    are not JSON: services/zenoh_bus.py SHARED_MEMORY_OFF). Being stopped makes it certain."""
    pub = bus_factory("sim")
    key = f"{router[1]}/sim/camera"
    proc = subprocess.Popen([__import__("sys").executable, "-c", _HELD_SUBSCRIBER],
                            env=router[2], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, cwd=os.path.dirname(os.path.dirname(__file__)))
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.5)   # its subscription reaches the router
        n = 400           # 40 MB: more than zenoh's 16 MB pool
        for i in range(50):
            pub.publish_raw(key, _frame(i))
        time.sleep(0.5)
        proc.send_signal(signal.SIGSTOP)   # starved: confirms nothing it holds
        time.sleep(1.5)
        proc.send_signal(signal.SIGCONT)
        for i in range(50, n):
            pub.publish_raw(key, _frame(i))
            time.sleep(0.002)
        proc.stdin.write(f"{n}\n")
        proc.stdin.flush()
        got = json.loads(proc.stdout.readline())
        sent = [hashlib.sha1(_frame(i)).hexdigest() for i in range(n)]
        assert len(got) == n and [i for i in range(n) if got[i] != sent[i]] == []
        assert proc.wait(timeout=10) == 0
    finally:
        proc.send_signal(signal.SIGCONT)
        stop_process(proc)
