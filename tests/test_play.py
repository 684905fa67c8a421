"""``flatnav play``: the schedule (flatnav/playback.py, fast tier), the command's errors,
and a recording played over real Zenoh into a fresh vision service (integration)."""
import json
import signal
import subprocess
import termios
import threading

import pytest

from conftest import FIXTURES, ROOT, flatnav_argv, spin_until, wait_matched, wait_until
from ptys import PtyPair
from flatnav.messages import SIM_ALTIMETER, SIM_CAMERA, VIEW_ANNOTATIONS
from flatnav.playback import PlayError, PlayOptions, Recorded, schedule
from services.mcap_log import read_log
from services.play import Keys, read_recording

VISION = FIXTURES / "vision.mcap"
RECORDS = [Recorded("a", b"a0", 10.0), Recorded("b", b"b0", 10.5), Recorded("a", b"a1", 11.0),
           Recorded("b", b"b1", 12.0), Recorded("a", b"a2", 14.0)]


def plan(options: PlayOptions, records=RECORDS, n: int | None = None):
    sends = schedule(records, options)
    return [(s.at_s, s.topic, s.payload) for _, s in zip(range(n or 10**6), sends)]


def test_at_rate_one_each_message_goes_at_its_flight_time():
    assert plan(PlayOptions()) == [(0.0, "a", b"a0"), (0.5, "b", b"b0"), (1.0, "a", b"a1"),
                                   (2.0, "b", b"b1"), (4.0, "a", b"a2")]


def test_rate_two_halves_the_offsets_and_a_half_doubles_them():
    assert [s[0] for s in plan(PlayOptions(rate=2.0))] == [0.0, 0.25, 0.5, 1.0, 2.0]
    assert [s[0] for s in plan(PlayOptions(rate=0.5))] == [0.0, 1.0, 2.0, 4.0, 8.0]


def test_max_sends_everything_at_once_in_recorded_order():
    assert plan(PlayOptions(max_speed=True)) == [(0.0, r.topic, r.payload) for r in RECORDS]


def test_start_and_end_cut_a_window_of_flight_time():
    sends = list(schedule(RECORDS, PlayOptions(start_s=0.5, end_s=2.0)))
    assert [(s.at_s, s.flight_s, s.payload) for s in sends] == [
        (0.0, 0.5, b"b0"), (0.5, 1.0, b"a1"), (1.5, 2.0, b"b1")]


def test_topics_select_and_keep_the_flight_times():
    assert plan(PlayOptions(topics=("b",))) == [(0.5, "b", b"b0"), (2.0, "b", b"b1")]


def test_loop_repeats_the_window_one_window_length_later():
    sends = list(zip(range(7), schedule(RECORDS, PlayOptions(loop=True, start_s=1.0))))
    assert [(s.at_s, s.payload, s.lap) for _, s in sends] == [
        (0.0, b"a1", 0), (1.0, b"b1", 0), (3.0, b"a2", 0),
        (3.0, b"a1", 1), (4.0, b"b1", 1), (6.0, b"a2", 1), (6.0, b"a1", 2)]


def test_recorded_order_is_kept_when_a_time_steps_back():
    records = [Recorded("a", b"0", 0.0), Recorded("b", b"1", 2.0), Recorded("a", b"2", 1.5)]
    assert plan(PlayOptions(), records) == [(0.0, "a", b"0"), (2.0, "b", b"1"),
                                            (2.0, "a", b"2")]


@pytest.mark.parametrize("options, message", [
    (PlayOptions(rate=0.0), "--rate must be > 0"),
    (PlayOptions(rate=-1.0), "--rate must be > 0"),
    (PlayOptions(start_s=4.5), "--start 4.5 s is beyond the end of the recording (4.000 s"),
    (PlayOptions(start_s=-1.0), "--start must be >= 0"),
    (PlayOptions(start_s=2.0, end_s=1.0), "--end 1 s is before --start 2 s"),
    (PlayOptions(start_s=2.5, end_s=3.5), "no message of a, b between 2.5 and 3.5 s"),
    (PlayOptions(topics=("a", "sim/nope")), "not in the recording: sim/nope (it holds a, b)"),
    (PlayOptions(topics=()), "--topics names no topic"),
    (PlayOptions(start_s=4.0, loop=True), "--loop over 4 to 4 s: the window has no length"),
])
def test_bad_options_are_refused_before_anything_is_sent(options, message):
    with pytest.raises(PlayError, match=message.replace("(", r"\(").replace(")", r"\)")):
        schedule(RECORDS, options)


def test_no_messages_at_all():
    with pytest.raises(PlayError, match="holds no bus messages"):
        schedule([], PlayOptions())


def test_the_recording_reads_back_as_its_bus_payloads():
    records = read_recording(VISION)
    recorded = [(k, p) for k, p, _, _ in read_log(VISION).records]
    assert [(f"fixture/{r.topic}", r.payload) for r in records] == recorded
    assert {r.topic for r in records} == {"sim/camera", "sim/altimeter", "vision/target"}


@pytest.mark.parametrize("argv, message", [
    (["/no/such.mcap"], "/no/such.mcap: no such recording"),
    ([str(ROOT / "README.md")], "README.md: not an MCAP recording"),
    ([str(VISION), "--topics", "sim/camera,sim/nope"],
     "not in the recording: sim/nope (it holds sim/altimeter, sim/camera, vision/target)"),
    ([str(VISION), "--start", "7"], "--start 7 s is beyond the end of the recording (6.500 s"),
    ([str(VISION), "--rate", "0"], "--rate must be > 0 (got 0)"),
])
def test_the_command_says_what_is_wrong(argv, message, monkeypatch, capsys):
    from flatnav_app.cli import main

    monkeypatch.setenv("ZENOH_CONNECT", "tcp/127.0.0.1:1")   # never reached
    assert main(["play", *argv]) == 2
    assert message in capsys.readouterr().err


def test_the_command_needs_a_router(monkeypatch, capsys):
    from flatnav_app.cli import main

    for key in ("ZENOH_CONNECT", "ZENOH_CONFIG"):
        monkeypatch.delenv(key, raising=False)
    assert main(["play", str(VISION)]) == 2
    assert "no router to play to: set ZENOH_CONNECT" in capsys.readouterr().err


def test_on_a_terminal_space_pauses_and_resumes_and_q_quits():
    pair = PtyPair()
    stop = threading.Event()
    with open(pair.path, "rb", buffering=0) as terminal:
        before = termios.tcgetattr(terminal)
        with Keys(stop, terminal) as keys:
            pair.write(b" ")
            assert wait_until(keys.paused.is_set, 5.0)
            pair.write(b"x ")
            assert wait_until(lambda: not keys.paused.is_set(), 5.0) and not stop.is_set()
            pair.write(b"q")
            assert wait_until(stop.is_set, 5.0)
        assert termios.tcgetattr(terminal) == before
    pair.close()


def _vision_config(tmp_path):
    from flatnav.config import config_from_dict, config_to_dict, known_keys_only
    from services.mcap_log import recorded_config

    config, _ = recorded_config(read_log(VISION))
    path = tmp_path / "config.json"
    path.write_text(json.dumps(config_to_dict(config_from_dict(known_keys_only(config)[0]))))
    return path


@pytest.mark.integration
@pytest.mark.timeout(180)
def test_played_frames_make_a_fresh_vision_find_the_recorded_targets(harness, tmp_path):
    """Every recorded frame and altitude, played at --max into python -m services.node vision
    under the play's prefix: its targets are the recording's, byte for byte."""
    from services.processes import service_argv

    prefix = harness.bus.prefix
    targets = []
    harness.bus.subscribe_raw(lambda key, payload: targets.append(payload)
                              if key == f"{prefix}/vision/target" else None)
    harness.spawn(service_argv("services.node", "vision", "--scenario",
                               str(_vision_config(tmp_path)), "--prefix", prefix,
                               "--log-level", "WARNING"), cwd=ROOT)
    harness.wait_alive(["vision"])
    assert wait_matched(harness.bus, SIM_CAMERA, SIM_ALTIMETER)
    played = harness.spawn(flatnav_argv("play", str(VISION), "--max", "--quiet", "--prefix",
                                        prefix, "--topics", "sim/camera,sim/altimeter"),
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = played.communicate(timeout=60)
    assert played.returncode == 0, err.decode()
    assert out.decode().strip() == f"played: 66 messages under {prefix}"
    recorded = [p for k, p, _, _ in read_log(VISION).records if k == "fixture/vision/target"]
    spin_until(harness.bus, lambda: len(targets) >= len(recorded), timeout_s=60)
    spin_until(harness.bus, lambda: False, timeout_s=0.5)   # nothing more comes
    assert len(targets) == len(recorded) == 33
    assert targets == recorded


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_ctrl_c_ends_a_looping_play_cleanly(harness):
    prefix = harness.bus.prefix
    seen = []
    harness.bus.subscribe_raw(lambda key, payload: seen.append(key))
    played = harness.spawn(flatnav_argv("play", str(VISION), "--loop", "--rate", "1",
                                        "--prefix", prefix), cwd=ROOT,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert spin_until(harness.bus, lambda: len(seen) >= 3, timeout_s=60)
    played.send_signal(signal.SIGINT)
    out, err = played.communicate(timeout=20)
    assert played.returncode == 0, err.decode()
    assert out.decode().startswith("stopped: ") and "flight" in err.decode()
    assert set(seen) <= {f"{prefix}/{t}" for t in ("sim/camera", "sim/altimeter",
                                                   "vision/target")}


def _play_live(harness, prefix: str, *extra: str, user: str | None = None):
    """Play the vision fixture at its timing under ``prefix`` with its live view, watched by
    a WebSocket client; (the client, the key of the camera under ``prefix``)."""
    from foxglove_client import LiveClient
    from services.processes import free_port

    port = free_port()
    client = LiveClient(port)
    client.start()
    played = harness.spawn(flatnav_argv("play", str(VISION), "--rate", "1", "--quiet",
                                        "--prefix", prefix, "--live", str(port), *extra),
                           user=user, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = played.communicate(timeout=90)
    client.join(timeout=30)
    assert played.returncode == 0, err.decode()
    assert client.error is None, client.error
    camera = SIM_CAMERA.full_key(prefix)
    assert len(client.arrivals.get(camera, [])) >= 30, client.arrivals.keys()   # of the 33
    return client, camera


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_a_play_with_live_shows_the_recording_in_foxglove(harness):
    """--live: the bridge of flatnav run --live, under the play's prefix and with the
    recording's config, is up before the first frame; a WebSocket client sees the frames."""
    prefix = harness.bus.prefix
    client, camera = _play_live(harness, prefix)
    assert camera in {c["topic"] for c in client.channels.values()}
    assert client.arrivals.get(VIEW_ANNOTATIONS.full_key(prefix))   # the recorded targets


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_the_play_user_plays_with_its_live_view_under_its_own_prefix_only(harness):
    """docker compose's replay profile: ``flatnav play --live --live-host`` as the ``play``
    user of the router's access control (services/access.py): it puts under its own
    prefix, and its live view, run under the same user, reads it there."""
    _play_live(harness, f"play/{harness.bus.prefix}", "--live-host", "127.0.0.1", user="play")
