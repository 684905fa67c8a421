"""The joystick card (flatnav/card.py) and its emulator service (services/card/): accepted
frames, every rejection reason, signing (forged and replayed frames), the watchdog, the
wrapping sequence number, random bytes; then the service on the in-process bus reading
a real pseudo-terminal, and as its own process on Zenoh."""
from __future__ import annotations

import logging
import struct
import time
from contextlib import contextmanager

import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import hover_state, service_argv, spin_until, stop_process
from ptys import PtyPair
from flatnav.card import NEUTRAL_SEQ, Card
from flatnav.config import RadioConfig, config_from_dict
from flatnav.messages import CARD_OUTPUT, SIM_STATE
from flatnav.radio_link import (COUNTER_MAX, DELIMITER, VERSION, Frame, cobs_decode, cobs_encode,
                                code_to_thrust, crc16, dac_words, encode_frame, neutral_codes,
                                thrust_to_code)
from services.bus import InprocBus
from services.card.driver import CardDriver
from services.card.node import CardNode
from services.manifest import load_manifest
from services.runtime import ServiceContext

KEY = "000102030405060708090a0b0c0d0e0f"
CAL = RadioConfig()
SIGNED = bytes.fromhex(KEY)   # the key in the card's flash (None: unsigned frames only)
WINDOW = (thrust_to_code(CAL, 0, CAL.thrust_min_n), thrust_to_code(CAL, 0, CAL.thrust_max_n))
CODES = (32768, 34078, 35389, 36700)
PROFILE = "hil"   # the endpoint the card flies with (services/dataflow.yml)


def frame(seq: int = 1, codes=CODES, counter: int | None = None, key: str | None = None,
          armed: bool = True, failsafe: bool = False) -> bytes:
    return encode_frame(Frame(seq, tuple(codes), armed, failsafe, counter),
                        bytes.fromhex(key) if key else None)


def wire(body: bytes) -> bytes:
    """A body with its CRC appended, as sent (to build frames the radio never would)."""
    return DELIMITER + cobs_encode(body + struct.pack("<H", crc16(body))) + DELIMITER


def powered(key: bytes | None = None, now: float = 0.0, cfg: RadioConfig = CAL) -> Card:
    card = Card(cfg, key)
    assert card.tick(now).seq == NEUTRAL_SEQ   # the power-on neutral
    return card


# -- accepted frames -------------------------------------------------------------------

def test_power_on_drives_neutral_once():
    card = Card(CAL)
    out = card.tick(3.0)
    assert (out.t, out.seq, out.failsafe, out.armed) == (3.0, NEUTRAL_SEQ, True, False)
    assert tuple(out.codes) == neutral_codes(CAL) and out.words == dac_words(out.codes)
    assert out.thrust == pytest.approx([CAL.neutral_thrust_n] * 4, abs=1e-4)
    assert card.tick(3.1) is None and card.tick(100.0) is None   # once, however long


def test_an_accepted_frame_drives_its_codes_words_and_thrusts():
    card = powered()
    [out] = card.feed(frame(seq=7, failsafe=True), 1.25)
    assert (out.t, out.seq, out.armed, out.failsafe) == (1.25, 7, True, True)
    assert out.codes == list(CODES)
    assert out.words == [0x008000, 0x02851E, 0x048A3D, 0x268F5C]
    assert out.thrust == [code_to_thrust(CAL, i, c) for i, c in enumerate(CODES)]
    assert out.thrust == pytest.approx([1.5, 1.6, 1.7, 1.8], abs=1e-4)
    assert card.accepted == 1 and card.rejected == {} and card.lost == 0


def test_frames_split_anywhere_across_reads_are_the_same_frames():
    stream = b"".join(frame(seq=s) for s in range(20))
    whole = powered().feed(stream, 1.0)
    card = powered()
    pieces = [card.feed(stream[i:i + 5], 1.0) for i in range(0, len(stream), 5)]
    assert [o for p in pieces for o in p] == whole and [o.seq for o in whole] == list(range(20))


def test_codes_outside_the_window_are_clamped_and_counted():
    card = powered()
    [out] = card.feed(frame(codes=(0, 65535, WINDOW[0], WINDOW[1])), 1.0)
    assert out.codes == [WINDOW[0], WINDOW[1], WINDOW[0], WINDOW[1]]
    assert out.thrust == pytest.approx([0.0, 3.0, 0.0, 3.0], abs=1e-4)
    assert card.clamped == 2 and card.accepted == 1


# -- rejections ------------------------------------------------------------------------

def _head(version=VERSION, flags=0x01) -> bytes:
    return struct.pack("<BBH4H", version, flags, 1, *CODES)


def _corrupt_crc(w: bytes) -> bytes:
    w = bytearray(w)
    w[-2] ^= 0x01                         # a data byte of the CRC: COBS still valid
    return bytes(w)


REJECTIONS = {
    "framing": (None, b"\x00\x09\x01\x02\x03\x00"),                   # block runs past the end
    "length": (None, wire(_head()[:-1])),                              # a 13-byte body
    "crc": (None, _corrupt_crc(frame())),
    "version": (None, wire(_head(version=2))),
    "length-flag": (None, wire(_head(flags=0x05))),                    # signed flag, 14 bytes
    "unexpected_signature": (None, frame(counter=1, key=KEY)),
    "mac": (SIGNED, frame(counter=1, key="ff" * 16)),
    "unsigned": (SIGNED, frame()),
    "overrun": (None, b"\x00" + b"\x01" * 40 + b"\x00"),
}


@pytest.mark.parametrize("name", sorted(REJECTIONS))
def test_each_rejection_is_counted_by_reason_and_changes_nothing(name):
    key, bad = REJECTIONS[name]
    card = powered(key)
    good = frame(seq=9, counter=5, key=key.hex()) if key else frame(seq=9)
    assert card.feed(bad, 0.1) == []
    assert card.rejected == {name.split("-")[0]: 1} and card.accepted == 0
    assert card.tick(0.4) is None                          # the power-on neutral still holds
    [out] = card.feed(good, 0.2)                           # and the next frame is taken
    assert out.seq == 9 and card.accepted == 1


def test_replayed_and_forged_frames_are_refused_with_a_key():
    card = powered(SIGNED)
    assert [o.seq for o in card.feed(frame(seq=1, counter=10, key=KEY), 0.1)] == [1]
    for stale in (10, 9, 0):                               # the same counter, or an older one
        assert card.feed(frame(seq=2, counter=stale, key=KEY), 0.2) == []
    assert card.rejected == {"replay": 3}
    tampered = bytearray(cobs_decode(frame(seq=3, counter=1000, key=KEY)[1:-1])[:-2])
    tampered[6] ^= 0x40                                    # code B changed, the MAC kept...
    assert card.feed(wire(bytes(tampered)), 0.3) == []     # ...and a right CRC
    assert card.feed(frame(seq=3, counter=1000, key="ee" * 16), 0.3) == []   # another key
    assert card.rejected == {"replay": 3, "mac": 2}
    # refused frames did not move the counter: 11 is still news, and a replay of it is not
    assert [o.seq for o in card.feed(frame(seq=4, counter=11, key=KEY), 0.4)] == [4]
    assert card.feed(frame(seq=4, counter=11, key=KEY), 0.5) == []
    assert card.rejected["replay"] == 4 and card.last_counter == 11


def test_unsigned_frames_are_refused_when_a_key_is_set():
    card = powered(SIGNED)
    assert card.feed(b"".join(frame(seq=s) for s in range(5)), 0.1) == []
    assert card.rejected == {"unsigned": 5} and card.accepted == 0


# -- the watchdog ----------------------------------------------------------------------

def test_the_watchdog_drives_neutral_once_per_silence():
    card = powered(now=0.0)
    card.feed(frame(seq=1, codes=CODES), 1.0)
    assert card.tick(1.499) is None
    out = card.tick(1.5)                                   # card_timeout_s = 0.5 after 1.0
    assert (out.t, out.seq, out.failsafe, out.armed) == (1.5, NEUTRAL_SEQ, True, True)
    assert tuple(out.codes) == neutral_codes(CAL)
    assert card.tick(1.6) is None and card.tick(50.0) is None   # once
    card.feed(frame(seq=2), 51.0)
    assert card.tick(51.4) is None
    assert card.tick(51.5).seq == NEUTRAL_SEQ                # again after a valid frame


def test_the_watchdog_reads_its_timeout_from_the_config_and_ignores_refused_frames():
    card = powered(cfg=RadioConfig(card_timeout_s=0.1))
    card.feed(frame(seq=1), 1.0)
    card.feed(_corrupt_crc(frame(seq=2)), 1.05)            # refused: does not feed it
    assert card.tick(1.099) is None and card.tick(1.1).seq == NEUTRAL_SEQ


def test_a_frame_after_a_silence_comes_after_the_watchdog_neutral():
    card = powered()
    card.feed(frame(seq=1), 1.0)
    outs = card.feed(frame(seq=2), 2.0)                    # nobody ticked in between
    assert [(o.seq, o.t) for o in outs] == [(NEUTRAL_SEQ, 2.0), (2, 2.0)]


# -- the sequence number ---------------------------------------------------------------

def test_lost_frames_are_counted_across_the_wrap():
    card = powered()
    for seq in (65533, 65534, 65535, 0, 1):                 # wraps: nothing lost
        card.feed(frame(seq=seq), 0.1)
    assert card.lost == 0
    card.feed(frame(seq=65535), 0.2)                         # backwards: the radio restarted
    assert (card.lost, card.seq_restarts) == (0, 1)
    card.feed(frame(seq=2), 0.3)                             # across the wrap: 0 and 1 lost
    assert (card.lost, card.seq_restarts) == (2, 1)
    card.feed(frame(seq=2), 0.4)                             # repeated: a restart too
    assert (card.lost, card.seq_restarts, card.accepted) == (2, 2, 8)


# -- random bytes ----------------------------------------------------------------------

chunks = st.one_of(
    st.binary(max_size=64),
    st.builds(lambda s, c: frame(seq=s, codes=c), st.integers(0, 65535),
              st.tuples(*[st.integers(0, 65535)] * 4)),
    st.builds(lambda s, c, n: frame(seq=s, codes=c, counter=n, key=KEY), st.integers(0, 65535),
              st.tuples(*[st.integers(0, 65535)] * 4), st.integers(0, COUNTER_MAX)),
)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.lists(chunks, min_size=1, max_size=30), st.booleans())
def test_random_bytes_never_crash_and_never_drive_a_code_outside_the_window(parts, keyed):
    card = Card(CAL, SIGNED if keyed else None)
    outs = []
    for i, data in enumerate(parts):
        outs += card.feed(data, 0.1 * i)
        tick = card.tick(0.1 * i + 0.05)
        outs += [tick] if tick is not None else []
    assert outs and outs[0].seq == NEUTRAL_SEQ
    for o in outs:
        assert len(o.codes) == 4 and all(WINDOW[0] <= c <= WINDOW[1] for c in o.codes)
        assert o.words == dac_words(o.codes)
        assert all(-1e-4 <= t <= CAL.thrust_max_n + 1e-4 for t in o.thrust)


# -- the service: node, driver, process ------------------------------------------------

def _node(clock: str):
    bus = InprocBus()
    node = CardNode(config_from_dict({}), bus, clock)
    got = []
    bus.subscribe(CARD_OUTPUT, got.append)
    return bus, node, got


def test_a_sim_clocked_card_is_off_until_the_first_state_then_runs_on_sim_time():
    bus, node, got = _node("sim")
    node.feed(frame(seq=1), 3.0)                            # no vehicle yet: the card is off
    node.tick(3.0)
    bus.publish(SIM_STATE, hover_state(1.0))
    bus.spin()
    node.tick(3.1)                                           # powers on, at sim time
    node.feed(frame(seq=2), 3.2)
    node.tick(100.0)                                         # the wall does not count
    bus.publish(SIM_STATE, hover_state(1.5))
    bus.spin()
    node.tick(100.0)
    bus.spin()
    assert [(o.seq, o.t) for o in got] == [(-1, 1.0), (2, 1.0), (-1, 1.5)]
    assert node.unpowered_bytes == len(frame(seq=1)) and bus.drops.total == 0


def test_a_wall_clocked_card_ignores_sim_time():
    bus, node, got = _node("wall")
    node.feed(frame(seq=1), 3.0)
    bus.publish(SIM_STATE, hover_state(50.0))
    bus.spin()
    node.feed(frame(seq=2), 3.25)
    node.tick(3.75)
    bus.spin()
    assert [(o.seq, o.t) for o in got] == [(-1, 3.0), (1, 3.0), (2, 3.25), (-1, 3.75)]


def test_an_unknown_clock_is_refused():
    with pytest.raises(ValueError, match="card clock 'gps'"):
        _node("gps")


class Pty(PtyPair):
    """The card reads the master; the radio's side is the slave, opened by path with
    pyserial as the radio does, and closed to make the master see EIO."""

    def __init__(self):
        super().__init__(keep_slave=False)
        self.ser: serial.Serial | None = None

    def radio_opens(self) -> None:
        self.ser = serial.Serial(self.path, 115200)

    def radio_writes(self, data: bytes) -> None:
        self.ser.write(data)
        self.ser.flush()

    def radio_closes(self) -> None:
        if self.ser is not None:
            self.ser.close()
            self.ser = None


@pytest.fixture
def pty():
    p = Pty()
    try:
        yield p
    finally:
        p.radio_closes()
        p.close()   # the master too, unless the driver closed it


@contextmanager
def card_in_process(port: str, cfg=None):
    manifest = load_manifest(profile=PROFILE)
    bus = InprocBus()
    got = []
    bus.subscribe(CARD_OUTPUT, got.append)
    ctx = ServiceContext("card", cfg or config_from_dict({}), manifest.nodes["card"], manifest,
                         {"port": port, "clock": "wall"})
    driver = CardDriver(ctx, bus)

    def pump(until, timeout_s: float = 2.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            time.sleep(driver.poll(time.monotonic()))
            bus.spin()
            if until(got):
                return True
        return False

    try:
        yield bus, got, pump, driver
    finally:
        driver.finish()


def _seqs(got) -> list[int]:
    return [o.seq for o in got if o.seq != NEUTRAL_SEQ]


def test_driver_reads_a_pseudo_terminal_and_survives_its_other_side_closing(pty, caplog):
    caplog.set_level(logging.INFO, "flatnav.card")
    with card_in_process(f"fd:{pty.master}") as (bus, got, pump, driver):
        assert pump(lambda g: g) and got[0].seq == NEUTRAL_SEQ     # power-on neutral
        pty.radio_opens()
        pty.radio_writes(b"".join(frame(seq=s) for s in range(1, 11)))
        assert pump(lambda g: len(_seqs(g)) == 10), _seqs(got)
        assert _seqs(got) == list(range(1, 11)) and got[-1].codes == list(CODES)
        pty.radio_closes()                                     # the master now reads EIO
        errors = driver.port_errors
        assert pump(lambda g: g[-1].seq == NEUTRAL_SEQ)    # the watchdog, 0.5 s later
        assert pump(lambda g: driver.port_errors > errors)
        pty.radio_opens()                                      # the radio is back
        pty.radio_writes(b"%CONNECT,000666A1B2C3,0\r\n" + frame(seq=11))
        assert pump(lambda g: _seqs(g)[-1:] == [11]), _seqs(got)
    assert driver.node.card.rejected == {"framing": 1}     # the RN42 status string
    finish = [r.getMessage() for r in caplog.records if "bytes read" in r.getMessage()]
    assert len(finish) == 1 and "'accepted': 11" in finish[0] and "'framing': 1" in finish[0]
    assert any("lost" in r.getMessage() for r in caplog.records if r.levelno == logging.WARNING)


def test_driver_opens_a_pyserial_url():
    with card_in_process("loop://") as (_, got, pump, driver):
        driver.port.ser.write(frame(seq=5) + frame(seq=6))   # loop:// reads back what it writes
        assert pump(lambda g: _seqs(g) == [5, 6])


@pytest.mark.integration
def test_service_process_on_zenoh_runs_on_sim_time(harness, tmp_path, pty):
    bus = harness.bus
    got = []
    bus.subscribe(CARD_OUTPUT, got.append)
    log = tmp_path / "card.log"
    proc = harness.spawn(service_argv("card", "--profile", PROFILE, "--port", f"fd:{pty.master}"),
                         log_path=log, pass_fds=(pty.master,))

    def check():
        assert proc.poll() is None, log.read_text()

    harness.wait_alive(["card"], timeout_s=30.0, check=check)
    pty.radio_opens()
    early = frame(seq=1)
    pty.radio_writes(early)                                    # no vehicle yet: the card is off
    time.sleep(0.3)
    bus.publish(SIM_STATE, hover_state(12.0))
    assert spin_until(bus, lambda: got, 5.0), log.read_text()
    assert [(o.seq, o.t) for o in got] == [(NEUTRAL_SEQ, 12.0)]   # power-on, at sim time
    pty.radio_writes(b"".join(frame(seq=s) for s in range(2, 52)))
    assert spin_until(bus, lambda: _seqs(got)[-1:] == [51], 5.0), log.read_text()
    assert _seqs(got) == list(range(2, 52)) and {o.t for o in got} == {12.0}
    bus.publish(SIM_STATE, hover_state(12.6))               # 0.6 s of sim time, no frame
    assert spin_until(bus, lambda: got[-1].seq == NEUTRAL_SEQ, 5.0)
    assert got[-1].t == 12.6
    assert stop_process(proc) == 0
    text = log.read_text()
    assert f"({len(early)} before the card was on)" in text and "'accepted': 50" in text
