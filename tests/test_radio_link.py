"""The card link (flatnav/radio_link.py, docs/radio-protocol.md): CRC, COBS, calibration,
DAC8564 words, frames and their worked examples, every single-byte corruption; then 10 000
frames with random corruption, forgeries and replays through a real pseudo-terminal pair
into the card (flatnav/card.py)."""
from __future__ import annotations

import random
import threading

import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import ROOT
from ptys import PtyPair
from flatnav.card import NEUTRAL_SEQ, Card
from flatnav.config import RadioConfig
from flatnav.radio_link import (CODE_MAX, COUNTER_MAX, DAC_CONTROL, Deframer, Frame, Rejected,
                                cobs_decode, cobs_encode, code_to_thrust, codes_for, crc16,
                                dac_words, encode_frame, neutral_codes, parse_frame,
                                thrust_to_code)

CAL = RadioConfig()
KEY = bytes.fromhex("000102030405060708090a0b0c0d0e0f")
DOC = (ROOT / "docs" / "radio-protocol.md").read_text()
EXAMPLE_THRUSTS = (1.50, 1.60, 1.70, 1.80)
EXAMPLE_CODES = (32768, 34078, 35389, 36700)


# -- CRC and COBS ----------------------------------------------------------------------

def test_crc16_ccitt_false_check_value():
    assert crc16(b"123456789") == 0x29B1
    assert crc16(b"") == 0xFFFF                              # the initial value, no final xor


@settings(max_examples=500, deadline=None, derandomize=True)
@given(st.binary(max_size=600))
def test_cobs_round_trip_without_zeros(data):
    enc = cobs_encode(data)
    assert 0 not in enc and cobs_decode(enc) == data
    if len(data) < 254:
        assert len(enc) == len(data) + 1


@pytest.mark.parametrize("bad", [b"", b"\x00", b"\x05\x01\x02", b"\x03\x01\x00"])
def test_cobs_refuses_what_is_not_an_encoding(bad):
    if bad:
        with pytest.raises(ValueError, match="not COBS"):
            cobs_decode(bad)
    else:
        assert cobs_decode(bad) == b""                      # empty: the Deframer never passes it


# -- calibration -----------------------------------------------------------------------

def test_calibration_clamps_to_each_channels_voltage_window():
    cal = RadioConfig(volts_min=(0.5, 0.4, 0.5, 0.5), volts_max=(2.0, 2.0, 2.1, 2.0))
    lo = [thrust_to_code(cal, i, -10.0) for i in range(4)]
    hi = [thrust_to_code(cal, i, 99.0) for i in range(4)]
    assert lo == [round(v / 2.5 * CODE_MAX) for v in cal.volts_min] == [13107, 10486, 13107, 13107]
    assert hi == [round(v / 2.5 * CODE_MAX) for v in cal.volts_max] == [52428, 52428, 55049, 52428]
    assert [thrust_to_code(cal, i, cal.thrust_min_n) for i in range(4)] == lo
    assert [thrust_to_code(cal, i, cal.thrust_max_n) for i in range(4)] == hi


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.integers(0, 3), st.floats(0.0, 3.0))
def test_code_to_thrust_inverts_thrust_to_code_to_half_a_code(channel, thrust):
    code = thrust_to_code(CAL, channel, thrust)
    half_code_n = 0.5 / CODE_MAX * 2.5 / 1.5 * 3.0             # half a code, in newtons
    assert abs(code_to_thrust(CAL, channel, code) - thrust) <= half_code_n + 1e-12
    assert thrust_to_code(CAL, channel, code_to_thrust(CAL, channel, code)) == code


def test_default_neutral_and_example_codes():
    assert neutral_codes(CAL) == (33554,) * 4
    assert codes_for(CAL, EXAMPLE_THRUSTS) == EXAMPLE_CODES
    for bad in ((1.0, 1.0, 1.0), (1.0, 1.0, float("nan"), 1.0), (float("inf"),) * 4):
        with pytest.raises(ValueError, match="four finite thrusts"):
            codes_for(CAL, bad)


def test_dac_words_control_bytes_then_codes():
    assert DAC_CONTROL == (0x00, 0x02, 0x04, 0x26)
    assert dac_words(EXAMPLE_CODES) == [0x008000, 0x02851E, 0x048A3D, 0x268F5C]
    assert "00 80 00    02 85 1E    04 8A 3D    26 8F 5C" in DOC


# -- frames ----------------------------------------------------------------------------

frames = st.builds(Frame, st.integers(0, 0xFFFF), st.tuples(*[st.integers(0, CODE_MAX)] * 4),
                   st.booleans(), st.booleans(), st.integers(0, COUNTER_MAX))


@settings(max_examples=300, deadline=None, derandomize=True)
@given(frames, st.booleans())
def test_encode_then_parse_gives_the_frame_back(frame, signed):
    key = KEY if signed else None
    wire = encode_frame(frame, key)
    assert wire[0] == 0 == wire[-1] and 0 not in wire[1:-1]
    assert len(wire) == (29 if signed else 17)
    back = parse_frame(wire[1:-1], key, frame.counter - 1)
    expected = frame if signed else Frame(frame.seq, frame.codes, frame.armed, frame.failsafe)
    assert back == expected


def _hex(b: bytes) -> str:
    return b.hex(" ").upper()


def test_the_worked_examples_of_the_document():
    unsigned = encode_frame(Frame(0x0102, EXAMPLE_CODES, True, False))
    signed = encode_frame(Frame(0x0103, EXAMPLE_CODES, True, False, 1_000_000), KEY)
    failsafe = encode_frame(Frame(0x0104, neutral_codes(CAL), True, True))
    assert _hex(unsigned) == "00 05 01 01 02 01 0A 80 1E 85 3D 8A 5C 8F 74 98 00"
    assert _hex(cobs_decode(signed[1:-1])) == ("01 05 03 01 00 80 1E 85 3D 8A 5C 8F 40 42 0F 00 "
                                               "00 00 00 95 46 5C 9F 63 A9 D9")
    for wire in (unsigned, signed, failsafe):
        assert f"wire ({len(wire)}): {_hex(wire)}" in DOC
    assert _hex(cobs_decode(unsigned[1:-1])) in DOC and "CRC = 0xD9A9" in DOC


def _card_outcome(stream: bytes, key: bytes | None) -> list[int]:
    card = Card(CAL, key)
    return [o.seq for o in card.feed(stream, 0.0) if o.seq != NEUTRAL_SEQ]


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_every_single_byte_substitution_of_a_frame_is_refused(signed):
    """Any one byte of frame 2, its delimiters included, changed to any other value: frame 2
    is refused, frames 1 and 3 are taken (the card is back in step at once)."""
    key = KEY if signed else None
    a, b, c = (encode_frame(Frame(s, EXAMPLE_CODES, True, False, 100 + s), key) for s in (1, 2, 3))
    assert _card_outcome(a + b + c, key) == [1, 2, 3]
    tried = 0
    for i in range(len(b)):
        for value in range(256):
            if value != b[i]:
                bad = b[:i] + bytes([value]) + b[i + 1:]
                assert _card_outcome(a + bad + c, key) == [1, 3], (i, value)
                tried += 1
    assert tried == len(b) * 255


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_every_deleted_or_inserted_byte_inside_a_frame_is_refused(signed):
    key = KEY if signed else None
    a, b, c = (encode_frame(Frame(s, EXAMPLE_CODES, True, False, 100 + s), key) for s in (1, 2, 3))
    for i in range(1, len(b) - 1):
        assert _card_outcome(a + b[:i] + b[i + 1:] + c, key) == [1, 3], ("delete", i)
    for i in range(1, len(b)):
        for value in range(1, 256):
            assert _card_outcome(a + b[:i] + bytes([value]) + b[i:] + c, key) == [1, 3], (i, value)


def test_a_lost_or_extra_delimiter_costs_nothing():
    a, b = encode_frame(Frame(1, EXAMPLE_CODES, True, False)), encode_frame(Frame(2, EXAMPLE_CODES,
                                                                                   True, False))
    assert _card_outcome(a[:-1] + b, None) == [1, 2]          # the next frame's 0x00 ends it
    assert _card_outcome(a + b"\x00\x00" + b, None) == [1, 2]


def test_noise_longer_than_a_frame_is_an_overrun_and_the_next_frame_is_taken():
    d = Deframer()
    runs = list(d.feed(b"\x01" * 100 + encode_frame(Frame(1, EXAMPLE_CODES, True, False))))
    assert d.overruns == 1 and len(runs) == 1
    assert parse_frame(runs[0]).seq == 1


@pytest.mark.parametrize("status", [b"%CONNECT,000666A1B2C3,0\r\n", b"%DISCONNECT\r\n"])
def test_rn42_status_strings_are_not_frames(status):
    frame = encode_frame(Frame(1, EXAMPLE_CODES, True, False))
    card = Card(CAL)
    assert [o.seq for o in card.feed(frame + status + frame, 0.0)] == [NEUTRAL_SEQ, 1, 1]
    assert sum(card.rejected.values()) == 1 and set(card.rejected) <= {"framing", "length"}
    with pytest.raises(Rejected):
        parse_frame(status.rstrip(b"\r\n"))


# -- 10 000 frames through a real pseudo-terminal pair -----------------------------------

N_FRAMES = 10_000
CORRUPT_RATE = 0.05
BYTE_S = 10 / 115200           # one byte at 115200 8N1: the card's clock follows the bytes


def _corrupt(rng: random.Random, wire: bytes) -> bytes:
    """Flip (possibly to 0x00), insert (non-zero) or delete 1..3 bytes between the delimiters."""
    body = bytearray(wire[1:-1])
    kind = rng.choice(("flip", "insert", "delete"))
    for _ in range(rng.randint(1, 3)):
        if kind == "flip":
            body[rng.randrange(len(body))] ^= rng.randint(1, 255)
        elif kind == "insert":
            body.insert(rng.randint(0, len(body)), rng.randint(1, 255))
        elif len(body) > 1:
            del body[rng.randrange(len(body))]
    return wire[:1] + bytes(body) + wire[-1:]


def _through_pty(stream: bytes, key: bytes | None) -> tuple[Card, list]:
    """Write ``stream`` into the slave side (pyserial, as the radio does), read the master
    side into a card; the card and every output it drove."""
    pty = PtyPair()
    writer = serial.Serial(pty.path, 115200)
    card, outputs, received = Card(CAL, key), [], 0

    def write():
        for i in range(0, len(stream), 4096):
            writer.write(stream[i:i + 4096])
        writer.flush()

    thread = threading.Thread(target=write, daemon=True)
    thread.start()
    try:
        while received < len(stream):
            data = pty.read_raw(5.0)
            assert data, f"the pseudo-terminal stalled after {received} bytes"
            received += len(data)
            outputs += card.feed(data, received * BYTE_S)
        thread.join(5.0)
    finally:
        writer.close()
        pty.close()
    return card, outputs


def _link_stream(signed: bool, seed: int):
    """The bytes of N_FRAMES frames, ~5 % corrupted; signed: also forged frames (another
    key) and replays of frames already taken. (stream, intact seqs, corrupted seqs,
    forged, replayed)."""
    rng = random.Random(seed)
    key = KEY if signed else None
    chunks, intact, corrupted, sent = [], [], [], {}
    forged = replayed = 0
    for seq in range(N_FRAMES):
        codes = tuple(rng.randint(13107, 52428) for _ in range(4))
        sent[seq] = wire = encode_frame(Frame(seq, codes, True, False, 1000 + 2 * seq), key)
        if rng.random() < CORRUPT_RATE:
            chunks.append(_corrupt(rng, wire))
            corrupted.append(seq)
        else:
            chunks.append(wire)
            intact.append(seq)
        if signed and rng.random() < 0.01:
            chunks.append(encode_frame(Frame(seq, codes, True, False, 1001 + 2 * seq), bytes(16)))
            forged += 1
        if signed and intact and rng.random() < 0.01:
            chunks.append(sent[rng.choice(intact[-10:])])
            replayed += 1
    return b"".join(chunks), intact, corrupted, forged, replayed


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_ten_thousand_frames_through_a_pty_with_corruption_forgeries_and_replays(signed):
    stream, intact, corrupted, forged, replayed = _link_stream(signed, seed=20240 + signed)
    card, outputs = _through_pty(stream, KEY if signed else None)
    accepted = [o.seq for o in outputs if o.seq != NEUTRAL_SEQ]
    assert accepted == intact                                 # every intact frame, in order
    assert not set(accepted) & set(corrupted)                 # no corrupted one
    after_bad = [s for s in intact if s - 1 in set(corrupted)]
    assert after_bad and set(after_bad) <= set(accepted)      # back in step within one frame
    rejected = card.rejected
    assert rejected.get("mac", 0) == forged and rejected.get("replay", 0) == replayed
    assert sum(n for r, n in rejected.items() if r not in ("mac", "replay")) >= len(corrupted)
    assert card.lost == sum(intact[0] < s < intact[-1] for s in corrupted)
    assert card.seq_restarts == 0 and card.clamped == 0
    print(f"\n{'signed' if signed else 'unsigned'}: {N_FRAMES} frames ({len(stream)} bytes), "
          f"{len(corrupted)} corrupted, {forged} forged, {replayed} replayed; accepted "
          f"{card.accepted}, rejected {rejected}, intact frames lost "
          f"{len(intact) - len(accepted)}, lost by seq {card.lost}")


def test_reserved_flag_bits_are_refused():
    import struct

    from flatnav import radio_link as rl

    for flags in (0x08, 0x80, 0x01 | 0x10):
        body = struct.pack("<BBH4H", rl.VERSION, flags, 1, 100, 200, 300, 400)
        body += struct.pack("<H", rl.crc16(body))
        with pytest.raises(rl.Rejected) as err:
            rl.parse_frame(rl.cobs_encode(body))
        assert err.value.reason == "flags"
