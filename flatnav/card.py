"""The joystick card: the reference implementation of its PIC18F2520 firmware
(docs/radio-protocol.md, sections 6 to 10).

Pure: bytes and the card's clock in, :class:`~flatnav.messages.CardOutput` out. The
card splits the byte stream with :class:`~flatnav.radio_link.Deframer`, checks each
frame with :func:`~flatnav.radio_link.parse_frame` (with the shared key of the config
and the last accepted counter: replays are refused), clamps the codes to each channel's
calibrated window and drives them (the four DAC8564 words). Its watchdog drives the
neutral codes from power-on until the first valid frame, and again whenever no valid
frame has arrived for ``card_timeout_s``; once per silence.

Counts: accepted frames, rejections per reason (the reasons of
:class:`~flatnav.radio_link.Rejected`, and ``overrun`` for noise longer than any frame),
frames lost between accepted ones (from the u16 sequence number, which wraps), sequence
restarts (the number went backwards or repeated: the radio restarted), clamped codes.
"""

from __future__ import annotations

from collections import Counter

from flatnav.config import RadioConfig
from flatnav.messages import CardOutput
from flatnav.radio_link import (Deframer, Frame, Rejected, code_to_thrust, dac_words,
                                neutral_codes, parse_frame, thrust_to_code)

SEQ_MOD = 1 << 16
NEUTRAL_SEQ = -1    # the seq of a CardOutput the watchdog drove


class Card:
    def __init__(self, cfg: RadioConfig, key: bytes | None = None):
        """``key``: the signing key in the card's flash (None: it takes unsigned frames)."""
        self.cfg = cfg
        self.key = key
        self.window = [(thrust_to_code(cfg, i, cfg.thrust_min_n),
                        thrust_to_code(cfg, i, cfg.thrust_max_n)) for i in range(4)]
        self.deframer = Deframer()
        self.last_counter = -1
        self.last_seq: int | None = None
        self.last_valid_t: float | None = None
        self.powered = False
        self.neutral = True       # driving the watchdog's neutral codes
        self.armed = False        # of the last accepted frame (the watchdog keeps it)
        self.accepted = 0
        self.lost = 0
        self.seq_restarts = 0
        self.clamped = 0
        self._rejected: Counter[str] = Counter()

    @property
    def rejected(self) -> dict[str, int]:
        """Rejections per reason, ``overrun`` included."""
        out = dict(self._rejected)
        if self.deframer.overruns:
            out["overrun"] = self.deframer.overruns
        return out

    def feed(self, data: bytes, now: float) -> list[CardOutput]:
        """The outputs the bytes ``data``, received at ``now``, make the card drive (the
        watchdog first, if it has expired before them)."""
        neutral = self.tick(now)
        out = [] if neutral is None else [neutral]
        for raw in self.deframer.feed(data):
            try:
                frame = parse_frame(raw, self.key, self.last_counter)
            except Rejected as exc:
                self._rejected[exc.reason] += 1
                continue
            out.append(self._apply(frame, now))
        return out

    def tick(self, now: float) -> CardOutput | None:
        """The watchdog: the neutral output at power-on, and once after each silence of
        ``card_timeout_s`` following a valid frame; None otherwise."""
        expired = not self.neutral and now - self.last_valid_t >= self.cfg.card_timeout_s
        if self.powered and not expired:
            return None
        self.powered = self.neutral = True
        return self._drive(now, NEUTRAL_SEQ, neutral_codes(self.cfg), failsafe=True)

    def _apply(self, frame: Frame, now: float) -> CardOutput:
        if frame.counter is not None:
            self.last_counter = frame.counter
        if self.last_seq is not None:
            step = (frame.seq - self.last_seq) % SEQ_MOD
            if 0 < step <= SEQ_MOD // 2:
                self.lost += step - 1
            else:
                self.seq_restarts += 1
        self.last_seq = frame.seq
        self.accepted += 1
        self.last_valid_t, self.neutral, self.armed = now, False, frame.armed
        codes = [min(hi, max(lo, c)) for c, (lo, hi) in zip(frame.codes, self.window)]
        self.clamped += sum(c != raw for c, raw in zip(codes, frame.codes))
        return self._drive(now, frame.seq, codes, frame.failsafe)

    def _drive(self, now: float, seq: int, codes, failsafe: bool) -> CardOutput:
        codes = list(codes)
        return CardOutput(t=now, seq=seq, codes=codes, words=dac_words(codes),
                          thrust=[code_to_thrust(self.cfg, i, c) for i, c in enumerate(codes)],
                          armed=self.armed, failsafe=failsafe)

    def summary(self) -> dict:
        """The counts, for a log line."""
        return {"accepted": self.accepted, "rejected": self.rejected, "lost": self.lost,
                "seq_restarts": self.seq_restarts, "clamped": self.clamped}
