"""The radio (flatnav/radio.py, services/radio/): the pure link first, then the service
writing to a real pseudo-terminal pair, in process (InprocBus) and as its own process on
Zenoh; frames are read back from the master side with the card's Deframer/parse_frame."""
from __future__ import annotations

import logging
import math
import os
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from conftest import service_argv, spin_until
from ptys import PtyPair
from flatnav.config import Config, RadioConfig, config_from_dict
from flatnav.messages import CONTROL_COMMAND, RADIO_STATUS, ControlCommand, RefPoint
from flatnav.radio import RadioLink, Rn42Status, rn42_settings
from flatnav.card import Card
from flatnav.radio_link import (COUNTER_MAX, COUNTER_RESERVE, Deframer, Rejected, codes_for,
                                counter_start, encode_frame, neutral_codes, parse_frame)
from services.bus import InprocBus
from services.manifest import load_manifest
from services.radio.driver import RadioDriver
from services.runtime import ServiceContext
from services.signing import KEY_VARIABLE

PROFILE = "hil"   # an endpoint the radio flies with (services/dataflow.yml)
KEY = "00112233445566778899aabbccddeeff"
CAL = RadioConfig()
PERIOD = 1.0 / Config().control.rate_hz


def command(t: float, thrust, mode: str = "track") -> ControlCommand:
    return ControlCommand(t=t, u=[0.0] * 4, thrust=list(thrust),
                          ref=RefPoint(x=0.0, y=0.0, z=15.0, yaw=0.0), mode=mode,
                          saturated=False)


HOVER = (1.64, 1.64, 1.64, 1.64)


# -- the pure link -------------------------------------------------------------------

def test_a_valid_command_gives_a_frame_with_the_calibrated_codes():
    link = RadioLink(CAL)
    thrust = (0.5, 1.0, 2.0, 2.9)
    assert link.on_command(command(1.0, thrust), now=10.0)
    frame = link.next_frame(10.001)
    assert frame.codes == codes_for(CAL, thrust) != neutral_codes(CAL)
    assert frame.armed and not frame.failsafe and frame.counter is None
    assert link.frames == 1 and link.frames_sent == 0
    link.sent(10.004)
    assert link.latency_s == pytest.approx(0.004) and link.frames_sent == 1
    # a watchdog frame carries no command: the latency stays that of the last one
    link.next_frame(10.5)
    link.sent(10.6)
    assert link.latency_s == pytest.approx(0.004)


def test_before_any_command_frames_are_unarmed_failsafe_neutral():
    link = RadioLink(CAL)
    frame = link.next_frame(0.0)
    assert frame.failsafe and not frame.armed and frame.codes == neutral_codes(CAL)
    assert link.next_due(0.0, PERIOD) == pytest.approx(PERIOD)


@pytest.mark.parametrize("bad, reason", [
    ((math.nan, 1.0, 1.0, 1.0), "not finite"),
    ((1.0, math.inf, 1.0, 1.0), "not finite"),
    ((1.0, 1.0, -math.inf, 1.0), "not finite"),
    ((1.0, 1.0, 1.0, -0.01), "outside"),
    ((3.0001, 1.0, 1.0, 1.0), "outside"),
    ((1.0, 1.0, 1.0), "expected 4"),
    ((1.0,) * 5, "expected 4"),
])
def test_invalid_thrusts_are_never_forwarded_and_are_counted(bad, reason):
    link = RadioLink(CAL)
    assert not link.on_command(command(0.5, bad), now=0.5)     # before any valid command
    assert link.next_frame(0.51).codes == neutral_codes(CAL)
    assert link.on_command(command(1.0, HOVER), now=1.0)
    assert not link.on_command(command(1.01, bad), now=1.01)
    frame = link.next_frame(1.02)
    assert frame.codes == codes_for(CAL, HOVER) and not frame.failsafe
    assert link.rejected == 2 and reason in link.reject_reason


def test_the_calibration_range_itself_is_valid():
    link = RadioLink(CAL)
    edges = (CAL.thrust_min_n, CAL.thrust_max_n, CAL.thrust_min_n, CAL.thrust_max_n)
    assert link.on_command(command(0.0, edges), now=0.0) and link.rejected == 0


def test_a_failsafe_mode_command_is_forwarded_with_the_failsafe_flag():
    link = RadioLink(CAL)
    descend = (1.2, 1.2, 1.2, 1.2)
    assert link.on_command(command(1.0, descend, mode="failsafe"), now=1.0)
    frame = link.next_frame(1.0)
    assert frame.failsafe and frame.armed and frame.codes == codes_for(CAL, descend)


def test_failsafe_frames_once_no_valid_command_for_the_timeout():
    link = RadioLink(CAL)
    link.on_command(command(1.0, HOVER), now=5.0)
    assert link.next_due(5.0, PERIOD) == 5.0                  # a new command: at once
    link.next_frame(5.0)
    assert link.next_due(5.01, PERIOD) == pytest.approx(5.25)  # no repeats in between
    assert not link.next_frame(5.2499).failsafe
    assert link.next_due(5.2499, PERIOD) == pytest.approx(5.25)
    frame = link.next_frame(5.25)
    assert frame.failsafe and frame.armed and frame.codes == neutral_codes(CAL)
    assert link.failsafe
    assert link.next_due(5.25, PERIOD) == pytest.approx(5.25 + PERIOD)  # control rate


def test_the_failsafe_clears_only_on_a_fresh_valid_command():
    link = RadioLink(CAL)
    link.on_command(command(1.0, HOVER), now=0.0)
    assert link.next_frame(0.3).failsafe                        # began at 0.25
    assert not link.on_command(command(1.01, HOVER), now=0.2)   # stamped before: stale
    assert "stale" in link.reject_reason
    assert not link.on_command(command(1.02, (math.nan,) * 4), now=0.4)
    assert link.next_frame(0.41).failsafe                       # nothing clears it by itself
    assert link.next_frame(0.6).failsafe
    assert link.on_command(command(1.03, HOVER), now=0.7)
    frame = link.next_frame(0.7)
    assert not frame.failsafe and frame.codes == codes_for(CAL, HOVER)
    assert link.rejected == 2


def test_the_latest_valid_command_wins():
    link = RadioLink(CAL)
    link.on_command(command(1.0, (1.0,) * 4), now=1.0)
    link.on_command(command(1.01, (2.0,) * 4), now=1.01)
    assert link.next_frame(1.02).codes == codes_for(CAL, (2.0,) * 4)
    assert link.superseded == 1
    link.sent(1.03)
    assert link.latency_s == pytest.approx(0.02)


def test_the_sequence_number_wraps_at_16_bits():
    link = RadioLink(CAL)
    seqs = [link.next_frame(i * 1e-3).seq for i in range(65538)]
    assert seqs[:2] == [0, 1] and seqs[65535:] == [65535, 0, 1]


def test_signed_frames_count_strictly_up_from_the_base():
    key = bytes.fromhex(KEY)
    base = counter_start(time.time(), None)
    assert 0 < base < COUNTER_MAX
    link = RadioLink(CAL, counter_base=base, signed=True)
    last = base - 1
    for i in range(50):
        if i % 7 == 0:
            link.on_command(command(i, HOVER), now=i * 0.1)
        frame = parse_frame(encode_frame(link.next_frame(i * 0.1), key)[1:-1], key, last)
        assert frame.counter == last + 1
        last = frame.counter
    with pytest.raises(Rejected, match="replay"):   # the card refuses a counter used before
        parse_frame(encode_frame(RadioLink(CAL, base, signed=True).next_frame(0.0), key)[1:-1],
                    key, last)
    for bad in (-1, COUNTER_MAX + 1):
        with pytest.raises(ValueError):
            RadioLink(CAL, counter_base=bad)


def test_a_radio_restarted_with_its_clock_set_back_is_not_taken_for_a_replayer(pty, tmp_path):
    """The same card (not reset) across radio starts whose wall clocks go back an hour, then
    to 2001 (before the counter's 2015 epoch): every start's frames are accepted, because
    each starts above the counters the one before reserved in ``radio.counter_file``; a
    card reset takes the next start's too. (Without the reserve the second start's frames
    are all refused as replays.)"""
    key = bytes.fromhex(KEY)
    cfg = _cfg(counter_file=str(tmp_path / "state" / "radio-counter"))
    env = {KEY_VARIABLE: KEY}
    card = Card(cfg.radio, key)
    card.tick(time.monotonic())
    starts = []
    for wall in (1.8e9, 1.8e9 - 3600.0, 1.0e9, None):
        if wall is None:
            card, wall = Card(cfg.radio, key), 1.0e9   # a card reset, the clock still in 2001
            card.tick(time.monotonic())
        with radio_in_process(str(pty.link), cfg, wall_clock=lambda: wall, environ=env) as (
                _, driver, pump):
            starts.append(driver.writer.reserve.reserved - COUNTER_RESERVE)   # its first
            accepted, rejected = pty.card_takes(card, 10, 5.0)
            pump()
        assert accepted >= 10 and "replay" not in rejected, (wall, accepted, rejected)
        pty.card_takes(card, 1000, 0.05)   # what the stopping radio wrote last
    assert starts == sorted(starts) and len(set(starts)) == 4
    assert starts[0] == counter_start(1.8e9, None)   # the first start: from the clock


def test_the_reserve_is_on_disk_before_any_frame_beyond_it_goes_out(pty, tmp_path, monkeypatch):
    """With a reserve of 5 counters: whenever a frame is seen, the file already reserves
    its counter (the file is read after the frame arrives, and only grows)."""
    monkeypatch.setattr("flatnav.radio_link.COUNTER_RESERVE", 5)
    key_file = tmp_path / "radio.key"
    key_file.write_text(KEY + "\n")
    key_file.chmod(0o600)
    counter_file = tmp_path / "radio-counter"
    counter_file.write_text(f"{COUNTER_MAX // 2}\n")
    cfg = _cfg(counter_file=str(counter_file), key_file=str(key_file))
    counters: list[int] = []
    with radio_in_process(str(pty.link), cfg, environ={}):
        deadline = time.monotonic() + 5.0
        while len(counters) < 30 and time.monotonic() < deadline:
            counters += [f.counter for _, f in pty.frames(0.01, bytes.fromhex(KEY))]
            if counters:
                assert counters[-1] < int(counter_file.read_text())
    assert counters[:30] == list(range(COUNTER_MAX // 2, COUNTER_MAX // 2 + 30))
    assert int(counter_file.read_text()) >= counters[-1] + 1   # renewed 6 times or more


def test_rn42_status_strings_even_split_across_reads():
    status = Rn42Status()
    assert status.feed(b"\x00\x05garbage") is None
    assert status.feed(b"%DISCONN") is None
    assert status.feed(b"ECT\r\n") is False
    assert status.feed(b"\r\n") is None                  # not found twice
    assert status.feed(b"%CONNECT,000666A1B2C3,0\r\n%DISCONNECT\r\n%CONNECT,0") is True


def test_rn42_settings():
    assert rn42_settings(115200) == [b"SO,%", b"SU,11"]
    assert rn42_settings(9600) == [b"SO,%", b"SU,96"]
    assert rn42_settings(100000) == [b"SO,%"]            # no such RN42 rate: left as it is


# -- the service over a real pseudo-terminal pair ------------------------------------

class Pty(PtyPair):
    """A pseudo-terminal pair behind a stable path (a symlink, like /dev/rfcomm0), a new pair
    on each :meth:`open`: the radio opens the path; the test reads frames from the master."""

    def __init__(self, link: Path):
        self.link = link
        self.open()

    def open(self) -> None:
        super().__init__()
        tmp = self.link.with_suffix(".new")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(self.path)
        os.replace(tmp, self.link)
        self.deframer = Deframer()

    def frames(self, timeout_s: float = 0.0, key: bytes | None = None) -> list[tuple]:
        """(arrival time, frame) of what arrives within ``timeout_s`` (at least one read)."""
        out, deadline = [], time.monotonic() + timeout_s
        while True:
            data = self.read_raw(deadline - time.monotonic())
            now = time.monotonic()
            out += [(now, parse_frame(raw, key)) for raw in self.deframer.feed(data)]
            if now >= deadline:
                return out

    def until(self, predicate, timeout_s: float) -> list[tuple]:
        """(arrival time, frame) of what arrives up to the first frame ``predicate`` holds
        for (the last one), or all that arrived within ``timeout_s``."""
        out, deadline = [], time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for item in self.frames(0.01):
                out.append(item)
                if predicate(item[1]):
                    return out
        return out

    def take(self, n: int, timeout_s: float) -> list[tuple]:
        """The next ``n`` frames (fewer if ``timeout_s`` passes first)."""
        out, deadline = [], time.monotonic() + timeout_s
        while len(out) < n and time.monotonic() < deadline:
            out += self.frames(0.01)
        return out[:n]

    def card_takes(self, card: Card, n: int, timeout_s: float) -> tuple[int, dict]:
        """Feed what the radio writes to ``card`` until it accepted ``n`` frames (or
        ``timeout_s`` passed): the frames it accepted, and its rejections."""
        before, deadline = card.accepted, time.monotonic() + timeout_s
        while card.accepted - before < n and time.monotonic() < deadline:
            card.feed(self.read_raw(0.01), time.monotonic())
        return card.accepted - before, dict(card.rejected)

    def first(self, predicate, timeout_s: float) -> tuple | None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for item in self.frames(0.01):
                if predicate(item[1]):
                    return item
        return None


@pytest.fixture
def pty(tmp_path):
    p = Pty(tmp_path / "rfcomm")
    try:
        yield p
    finally:
        p.close()


def _cfg(**radio) -> Config:
    return config_from_dict({"radio": {"status_rate_hz": 20.0, **radio}})


@contextmanager
def radio_in_process(port: str, cfg: Config | None = None, **driver_kwargs):
    """The service's driver on an in-process bus; ``poll`` stands in for the runtime loop."""
    manifest = load_manifest(profile=PROFILE)
    bus = InprocBus()
    status = []
    bus.subscribe(RADIO_STATUS, status.append)
    ctx = ServiceContext("radio", cfg or _cfg(), manifest.nodes["radio"], manifest,
                         {"port": port})
    driver = RadioDriver(ctx, bus, **driver_kwargs)

    def pump():
        driver.poll(time.monotonic())
        bus.spin()
        return status

    try:
        yield bus, driver, pump
    finally:
        driver.finish()
    assert not driver.writer.is_alive()


def _thrusts(i: int) -> tuple[float, ...]:
    return tuple(0.5 + 0.01 * i + 0.1 * k for k in range(4))   # distinct codes per command


def _stream(bus, pty: Pty, n: int, pump=None, t0: float = 0.0) -> tuple[list, float]:
    """Publish ``n`` commands at the control rate, reading frames meanwhile; (frames, time
    of the last publication)."""
    frames, last = [], 0.0
    for i in range(n):
        bus.publish(CONTROL_COMMAND, command(t0 + i * PERIOD, _thrusts(i)))
        last = time.monotonic()
        if pump:
            pump()
        frames += pty.frames(PERIOD)
    return frames, last


def _assert_forwarded(frames, n: int) -> None:
    """The command frames carry the codes of commands 0..n-1 of :func:`_stream`, in order,
    each at most once, the last one included; one frame per command, bar a few that a
    newer command replaced before they were written (on a busy machine)."""
    expected = [codes_for(CAL, _thrusts(i)) for i in range(n)]
    indices = [expected.index(f.codes) for _, f in frames if not f.failsafe]
    assert indices == sorted(set(indices)) and indices[-1] == n - 1
    assert len(indices) >= 0.9 * n


def test_commands_come_out_as_frames_with_the_calibrated_codes(pty):
    with radio_in_process(str(pty.link)) as (bus, driver, pump):
        assert pty.first(lambda f: f.failsafe and not f.armed, 2.0)   # the port is open
        frames, _ = _stream(bus, pty, 30, pump)
        frames += pty.until(lambda f: f.codes == codes_for(CAL, _thrusts(29)), 1.0)
        _assert_forwarded(frames, 30)
        seqs = [f.seq for _, f in frames]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
        status = pump()[-1]
        assert status.connected and status.port == str(pty.link) and status.errors == 0
        assert status.frames_sent >= 30 and 0.0 <= status.latency_ms < 20.0
        assert status.t == pytest.approx(29 * PERIOD)


def test_failsafe_frames_within_0_3_s_when_commands_stop(pty):
    with radio_in_process(str(pty.link)) as (bus, driver, pump):
        assert pty.first(lambda f: True, 2.0)
        frames, _ = _stream(bus, pty, 20, pump)
        frames += pty.until(lambda f: f.failsafe, 1.0)
        arrival, frame = frames[-1]
        assert frame.failsafe and frame.armed and frame.codes == neutral_codes(CAL)
        # the timeout runs from the radio's receipt of the last command, which the frame of
        # that command follows (the test's publication comes earlier by its own delays)
        last = max(a for a, f in frames if not f.failsafe)
        assert arrival - last < 0.3, arrival - last
        n = round(0.5 / PERIOD)
        burst = pty.take(n, 2.0)
        assert len(burst) == n and all(f.failsafe for _, f in burst)
        span = burst[-1][0] - burst[0][0]
        assert 0.8 * PERIOD <= span / (n - 1) <= 1.2 * PERIOD, span   # at the control rate
        assert pump()[-1].failsafe
        bus.publish(CONTROL_COMMAND, command(5.0, HOVER))
        pump()
        assert pty.first(lambda f: not f.failsafe, 0.5)[1].codes == codes_for(CAL, HOVER)


def test_the_service_reconnects_when_the_port_vanishes_and_comes_back(pty):
    with radio_in_process(str(pty.link)) as (bus, driver, pump):
        assert pty.first(lambda f: True, 2.0)
        pty.close()                                     # the Bluetooth link drops
        # the lost write and 6 failed reopens: the back-off (0.05 s doubling) is at its cap,
        # reconnect_max_s, where uncapped it would wait 1.6 s
        assert spin_until_status(pump, lambda s: not s.connected and s.errors >= 7, 10.0)
        pty.open()                                      # and comes back
        back = time.monotonic()
        arrival, _ = pty.first(lambda f: True, 2.0)
        assert arrival - back < 1.0
        assert spin_until_status(pump, lambda s: s.connected and s.reconnects == 1, 1.0)
        frames, _ = _stream(bus, pty, 5, pump, t0=10.0)
        assert codes_for(CAL, _thrusts(4)) in [f.codes for _, f in frames + pty.frames(0.05)]


def spin_until_status(pump, predicate, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        status = pump()
        if status and predicate(status[-1]):
            return True
        time.sleep(0.01)
    return False


@pytest.mark.parametrize("url", ["/dev/does-not-exist", "nosuch://nowhere"])
def test_a_bad_port_url_is_logged_and_retried(caplog, url):
    caplog.set_level(logging.INFO, logger="flatnav.radio")
    with radio_in_process(url) as (bus, driver, pump):
        assert spin_until_status(pump, lambda s: s.errors >= 3, 10.0)   # retried, not given up
        status = pump()[-1]
        assert not status.connected and status.port == url
        assert driver.writer.is_alive()
    errors = [r.getMessage() for r in caplog.records if r.levelno == logging.ERROR]
    assert len(errors) == 1 and errors[0].startswith(f"cannot open {url}: ")


def test_a_writer_thread_that_dies_fails_the_service(pty, monkeypatch, caplog):
    def broken(frame, key=None):
        raise ValueError("a bug")

    monkeypatch.setattr("services.radio.driver.encode_frame", broken)
    with radio_in_process(str(pty.link)) as (bus, driver, pump):
        driver.writer.join(2.0)
        with pytest.raises(RuntimeError, match="writer thread died"):
            pump()
    assert "the writer thread failed" in caplog.text and "a bug" in caplog.text


def test_rn42_set_up_and_status_strings(pty):
    with radio_in_process(str(pty.link), _cfg(rn42_setup=True)) as (bus, _, pump):
        def expect(text: bytes, answer: bytes) -> None:
            got, deadline = b"", time.monotonic() + 2.0
            while text not in got and time.monotonic() < deadline:
                got += pty.read_raw(0.05)
            assert got == text                          # nothing else before it
            pty.write(answer)

        expect(b"$$$", b"CMD\r\n")
        for setting in rn42_settings(CAL.baud):
            expect(setting + b"\r", b"AOK\r\n")
        expect(b"---\r", b"END\r\n")
        assert pty.first(lambda f: True, 1.0)           # then frames
        pty.write(b"%DISCONNECT\r\n")
        assert spin_until_status(pump, lambda s: not s.connected, 1.0)
        pty.write(b"%CONNECT,000666A1B2C3,0\r\n")
        assert spin_until_status(pump, lambda s: s.connected, 1.0)


# -- the service as its own process, on Zenoh --------------------------------------------

def _spawn_radio(harness, tmp_path: Path, port: str):
    scenario = tmp_path / "radio.toml"
    scenario.write_text("[radio]\nstatus_rate_hz = 20.0\n")
    log = tmp_path / "radio.log"
    proc = harness.spawn(service_argv("radio", "--profile", PROFILE, "--scenario", str(scenario),
                                      "--port", port),
                         log_path=log)

    def check():
        assert proc.poll() is None, log.read_text()

    harness.wait_alive(["radio"], timeout_s=30.0, check=check)
    return proc, log


def _statuses(bus):
    got = []
    bus.subscribe(RADIO_STATUS, got.append)
    return got


@pytest.mark.integration
def test_service_process_frames_failsafe_and_reconnect(harness, tmp_path, pty):
    bus = harness.bus
    status = _statuses(bus)
    proc, log = _spawn_radio(harness, tmp_path, str(pty.link))
    assert spin_until(bus, lambda: status and status[-1].connected, 5.0), log.read_text()
    frames, _ = _stream(bus, pty, 50)
    frames += pty.until(lambda f: f.codes == codes_for(CAL, _thrusts(49)), 1.0)
    _assert_forwarded(frames, 50)
    # commands stop: failsafe frames within 0.3 s of the last command's frame
    frames, _ = _stream(bus, pty, 1, t0=1.0)
    frames += pty.until(lambda f: f.failsafe, 1.0)
    last = max(a for a, f in frames if not f.failsafe)
    assert frames[-1][1].failsafe and frames[-1][0] - last < 0.3, frames[-1][0] - last
    # the port goes and comes back, once the back-off is at its cap (as in process)
    pty.close()
    assert spin_until(bus, lambda: not status[-1].connected and status[-1].errors >= 7, 10.0)
    pty.open()
    back = time.monotonic()
    arrival, _ = pty.first(lambda f: True, 2.0)
    assert arrival - back < 1.0
    assert spin_until(bus, lambda: status[-1].connected and status[-1].reconnects == 1, 2.0)
    assert status[-1].errors >= 1 and status[-1].frames_sent > 50
    assert all(b.t >= a.t for a, b in zip(status, status[1:]))
    assert proc.poll() is None


@pytest.mark.integration
def test_service_process_with_a_missing_port_logs_and_stays_up(harness, tmp_path):
    bus = harness.bus
    status = _statuses(bus)
    proc, log = _spawn_radio(harness, tmp_path, "/dev/does-not-exist")
    assert spin_until(bus, lambda: len(status) >= 10, 5.0)
    assert not any(s.connected for s in status) and status[-1].port == "/dev/does-not-exist"
    assert proc.poll() is None
    text = log.read_text()
    assert "ERROR cannot open /dev/does-not-exist: " in text and "Traceback" not in text
