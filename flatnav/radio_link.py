"""The radio link to the joystick card: calibration, frames, framing (docs/radio-protocol.md).

Pure: bytes in, bytes out. The radio service builds frames with :func:`encode_frame`;
the card (flatnav/card.py, and the PIC18F2520 firmware it stands for) splits the byte
stream with :class:`Deframer` and checks each frame with :func:`parse_frame`.

Frame body (little-endian), before COBS:

    0  u8   version (VERSION)
    1  u8   flags: bit 0 armed, bit 1 failsafe, bit 2 signed
    2  u16  sequence number (wraps)
    4  4 x u16  DAC8564 codes, channels A..D (rotors 1..4)
   12  u48  counter (signed frames only): strictly increasing, refuses replays
   18  6    MAC (signed frames only): SHA-256(key || bytes 0..17), first 6 bytes
   ..  u16  CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of every byte before it

On the wire: 0x00, COBS of the body, 0x00. A receiver resynchronises at the next 0x00
after noise, and the leading 0x00 ends whatever noise came before a frame, so noise costs
at most the frame it falls in. Bodies are 14 bytes unsigned, 26 signed (17 and 29 on the
wire). Flag bits 3..7 are reserved: a frame with one set is refused.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import re
import struct
from dataclasses import dataclass
from typing import Iterator, Sequence

from flatnav.config import RadioConfig

VERSION = 1
FLAG_ARMED, FLAG_FAILSAFE, FLAG_SIGNED = 0x01, 0x02, 0x04
FLAGS_KNOWN = FLAG_ARMED | FLAG_FAILSAFE | FLAG_SIGNED
DELIMITER = b"\x00"
CODE_MAX = 0xFFFF
COUNTER_MAX = (1 << 48) - 1
MAC_LEN = 6
_HEAD = struct.Struct("<BBH4H")          # version, flags, seq, codes
_UNSIGNED_LEN = _HEAD.size + 2            # + CRC
_SIGNED_LEN = _HEAD.size + 6 + MAC_LEN + 2
MAX_WIRE_LEN = _SIGNED_LEN + 2   # the longest COBS run between two delimiters, and a margin

# DAC8564 control bytes (datasheet table 8; address pins A1 = A0 = 0): channels A, B, C
# are written to their buffers (LD = 00), D with LD = 10 loads all four at once.
DAC_CONTROL = (0x00, 0x02, 0x04, 0x26)


# -- calibration -----------------------------------------------------------------------

def thrust_to_code(cal: RadioConfig, channel: int, thrust_n: float) -> int:
    """The DAC code of one rotor thrust, clamped to the channel's voltage range."""
    lo, hi = cal.volts_min[channel], cal.volts_max[channel]
    x = (thrust_n - cal.thrust_min_n) / (cal.thrust_max_n - cal.thrust_min_n)
    volts = min(hi, max(lo, lo + x * (hi - lo)))
    return min(CODE_MAX, max(0, round(volts / cal.vref_v * CODE_MAX)))


def code_to_thrust(cal: RadioConfig, channel: int, code: int) -> float:
    """The thrust a code stands for (the inverse of :func:`thrust_to_code` on its range)."""
    lo, hi = cal.volts_min[channel], cal.volts_max[channel]
    volts = code / CODE_MAX * cal.vref_v
    return cal.thrust_min_n + (volts - lo) / (hi - lo) * (cal.thrust_max_n - cal.thrust_min_n)


def codes_for(cal: RadioConfig, thrusts: Sequence[float]) -> tuple[int, int, int, int]:
    if len(thrusts) != 4 or not all(math.isfinite(t) for t in thrusts):
        raise ValueError(f"expected four finite thrusts, got {list(thrusts)!r}")
    return tuple(thrust_to_code(cal, i, t) for i, t in enumerate(thrusts))


def driven_thrusts(cal: RadioConfig, thrusts: Sequence[float]) -> tuple[float, ...]:
    """The thrusts the card drives for commanded ``thrusts``: through the DAC's codes and the
    channels' windows (what a filter on the radio endpoint, with no card output to read,
    must assume: the codes' rounding, steady over a hover, biases the yaw torque)."""
    return tuple(code_to_thrust(cal, i, c) for i, c in enumerate(codes_for(cal, thrusts)))


def neutral_codes(cal: RadioConfig) -> tuple[int, int, int, int]:
    return codes_for(cal, (cal.neutral_thrust_n,) * 4)


def dac_words(codes: Sequence[int]) -> list[int]:
    """The four 24-bit words shifted into the DAC8564 (control byte, then 16 data bits)."""
    return [(c << 16) | code for c, code in zip(DAC_CONTROL, codes)]


def parse_key(text: str) -> bytes:
    """The 16-byte signing key written as 32 hex digits (ValueError otherwise)."""
    text = text.strip()
    if not re.fullmatch(r"[0-9a-fA-F]{32}", text):
        raise ValueError("expected 32 hex digits (a 16-byte key)")
    return bytes.fromhex(text)


# -- the signed stream's counter --------------------------------------------------------
# It counts from wall time (COUNTER_UNIT_S units since COUNTER_EPOCH_S, as MAVLink 2
# signing's timestamp), and from above the counters reserved by an earlier start: the
# radio writes a reserve COUNTER_RESERVE ahead before sending up to it, so a radio
# restarted with its clock set back (or before the epoch) still counts up.
COUNTER_EPOCH_S = 1420070400.0   # 2015-01-01 00:00:00 UTC
COUNTER_UNIT_S = 1e-5
COUNTER_RESERVE = 1_000_000      # counters reserved at a time: 10^4 s of frames at 100 Hz


def counter_start(wall_s: float, reserved: int | None) -> int:
    """The first counter of a signed stream started at Unix time ``wall_s``, above the
    ``reserved`` one of an earlier start (None: none known)."""
    from_clock = math.floor((wall_s - COUNTER_EPOCH_S) / COUNTER_UNIT_S)
    start = max(0, from_clock, reserved if reserved is not None else 0)
    if start + COUNTER_RESERVE > COUNTER_MAX:
        raise ValueError(f"counter {start} leaves no room below the 48-bit maximum")
    return start


def next_reserve(counter: int, reserved: int | None) -> int | None:
    """The reserve to write before the frame of ``counter`` goes out (None: the one written,
    ``reserved``, still covers it)."""
    return counter + COUNTER_RESERVE if reserved is None or counter >= reserved else None


# -- CRC and COBS ----------------------------------------------------------------------

def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor
    (check value of b"123456789": 0x29B1)."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def cobs_encode(data: bytes) -> bytes:
    out, block = bytearray(), bytearray()
    for byte in data:
        if byte == 0:
            out += bytes([len(block) + 1]) + block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out += b"\xff" + block
                block.clear()
    out += bytes([len(block) + 1]) + block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """ValueError when ``data`` is not a COBS encoding (a zero, or a block overrunning)."""
    out, i = bytearray(), 0
    while i < len(data):
        n = data[i]
        if n == 0 or i + n > len(data):
            raise ValueError("not COBS")
        block = data[i + 1:i + n]
        if 0 in block:
            raise ValueError("not COBS")
        out += block
        i += n
        if n < 0xFF and i < len(data):
            out.append(0)
    return bytes(out)


# -- frames ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Frame:
    seq: int
    codes: tuple[int, int, int, int]
    armed: bool
    failsafe: bool
    counter: int | None = None      # signed frames only


def _mac(key: bytes, signed_part: bytes) -> bytes:
    return hashlib.sha256(key + signed_part).digest()[:MAC_LEN]


def encode_frame(frame: Frame, key: bytes | None = None) -> bytes:
    """The frame as sent: 0x00 + COBS(body) + 0x00. With a key the frame is signed and
    ``frame.counter`` is required."""
    if not all(0 <= c <= CODE_MAX for c in frame.codes) or len(frame.codes) != 4:
        raise ValueError(f"codes out of range: {frame.codes!r}")
    flags = (FLAG_ARMED if frame.armed else 0) | (FLAG_FAILSAFE if frame.failsafe else 0)
    if key is not None:
        if frame.counter is None or not 0 <= frame.counter <= COUNTER_MAX:
            raise ValueError("a signed frame needs a 48-bit counter")
        flags |= FLAG_SIGNED
    body = _HEAD.pack(VERSION, flags, frame.seq & 0xFFFF, *frame.codes)
    if key is not None:
        body += frame.counter.to_bytes(6, "little")
        body += _mac(key, body)
    body += struct.pack("<H", crc16(body))
    return DELIMITER + cobs_encode(body) + DELIMITER


class Rejected(ValueError):
    """A frame the card refuses; ``reason`` is one word (counted per reason)."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


def parse_frame(raw: bytes, key: bytes | None = None, last_counter: int = -1) -> Frame:
    """Check one frame (COBS-encoded, without its delimiter); :class:`Rejected` if it is not
    one the card may apply. With a key, only signed frames with a valid MAC and a counter
    above ``last_counter`` pass."""
    try:
        body = cobs_decode(raw)
    except ValueError:
        raise Rejected("framing", "not COBS") from None
    if len(body) not in (_UNSIGNED_LEN, _SIGNED_LEN):
        raise Rejected("length", f"{len(body)} bytes")
    if crc16(body[:-2]) != struct.unpack_from("<H", body, len(body) - 2)[0]:
        raise Rejected("crc")
    version, flags, seq, *codes = _HEAD.unpack_from(body)
    if version != VERSION:
        raise Rejected("version", str(version))
    if flags & ~FLAGS_KNOWN:
        raise Rejected("flags", f"reserved bits set: {flags:#04x}")
    signed = bool(flags & FLAG_SIGNED)
    if signed != (len(body) == _SIGNED_LEN):
        raise Rejected("length", "signed flag and length disagree")
    counter = None
    if signed:
        counter = int.from_bytes(body[_HEAD.size:_HEAD.size + 6], "little")
        mac = body[_HEAD.size + 6:_HEAD.size + 6 + MAC_LEN]
        if key is None:
            raise Rejected("unexpected_signature")
        if not hmac.compare_digest(mac, _mac(key, body[:_HEAD.size + 6])):
            raise Rejected("mac")
        if counter <= last_counter:
            raise Rejected("replay", f"counter {counter} <= {last_counter}")
    elif key is not None:
        raise Rejected("unsigned")
    return Frame(seq, tuple(codes), bool(flags & FLAG_ARMED), bool(flags & FLAG_FAILSAFE),
                 counter)


class Deframer:
    """Splits a byte stream into frames at each 0x00 (what arrives between two delimiters).

    A run longer than any frame is noise: dropped, counted, and the next 0x00 starts over.
    """

    def __init__(self):
        self._buf = bytearray()
        self._overrun = False
        self.overruns = 0

    def feed(self, data: bytes) -> Iterator[bytes]:
        for byte in data:
            if byte == 0:
                if self._buf and not self._overrun:
                    yield bytes(self._buf)
                self._buf.clear()
                self._overrun = False
            elif self._overrun:
                continue
            elif len(self._buf) >= MAX_WIRE_LEN:
                self.overruns += 1
                self._overrun = True
            else:
                self._buf.append(byte)
