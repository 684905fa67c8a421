"""The schedule of ``flatnav play``: which recorded messages go out, and when.

Playing a recording back onto the bus (services/play.py) is a clock and a socket around
one pure function: :func:`schedule` turns the recorded messages (topic, payload, recorded
time) and the options (rate, ``--max``, start and end, topics, loop) into the messages to
send, each with its send time as an offset from the start of playing. Kept apart from the
clock so that every rule of the timing is tested without waiting for it.

- Flight time is the recorded time from the recording's first message; ``start_s`` and
  ``end_s`` cut a window of it (both ends included).
- At ``rate`` R a message goes out ``(flight time - start) / R`` after playing starts;
  ``max_speed`` sends everything at once (offset 0), in recorded order.
- Recorded order is kept: a message recorded after another is never scheduled before it
  (a recording is in arrival order, and two publishers' times may step back a little).
- ``loop``: the window again and again, each pass one window length (``/ R``) after the
  last.
"""

from __future__ import annotations

import itertools
from typing import Iterator, Sequence

import msgspec


class PlayError(ValueError):
    """The options do not fit the recording (one line, for the command line)."""


class Recorded(msgspec.Struct, frozen=True):
    """One recorded bus message: its topic key after the prefix, payload and time [s]."""
    topic: str
    payload: bytes
    t: float


class PlayOptions(msgspec.Struct, frozen=True, kw_only=True):
    """The command's options (``flatnav play --help``), checked by :func:`schedule`."""
    rate: float = 1.0
    max_speed: bool = False          # as fast as possible, in order
    start_s: float = 0.0             # flight time from the recording's first message
    end_s: float | None = None       # None: the recording's end
    topics: tuple[str, ...] | None = None   # None: every recorded topic
    loop: bool = False


class Send(msgspec.Struct, frozen=True):
    """A message to publish ``at_s`` after playing started; ``flight_s``: its flight time."""
    at_s: float
    flight_s: float
    topic: str
    payload: bytes
    lap: int = 0   # the pass of a loop it belongs to


def recorded_topics(records: Sequence[Recorded]) -> list[str]:
    """The topics of a recording, in the order they first appear."""
    return list(dict.fromkeys(r.topic for r in records))


def _checked(records: Sequence[Recorded], options: PlayOptions
             ) -> tuple[tuple[str, ...], float, float]:
    """The topics to play, the recording's first time and its length; PlayError when an
    option does not fit."""
    if not records:
        raise PlayError("the recording holds no bus messages")
    if not options.max_speed and not options.rate > 0:
        raise PlayError(f"--rate must be > 0 (got {options.rate:g})")
    if options.start_s < 0:
        raise PlayError(f"--start must be >= 0 s (got {options.start_s:g})")
    t0 = min(r.t for r in records)
    length = max(r.t for r in records) - t0
    if options.start_s > length:
        raise PlayError(f"--start {options.start_s:g} s is beyond the end of the recording "
                        f"({length:.3f} s of flight)")
    if options.end_s is not None and options.end_s < options.start_s:
        raise PlayError(f"--end {options.end_s:g} s is before --start {options.start_s:g} s")
    known = recorded_topics(records)
    if options.topics is None:
        return tuple(known), t0, length
    if not options.topics:
        raise PlayError("--topics names no topic")
    unknown = [t for t in options.topics if t not in known]
    if unknown:
        raise PlayError(f"not in the recording: {', '.join(unknown)} (it holds "
                        f"{', '.join(sorted(known))})")
    return options.topics, t0, length


def schedule(records: Sequence[Recorded], options: PlayOptions) -> Iterator[Send]:
    """The messages to send, in recorded order, with their send times (endless with
    ``loop``). The options are checked before the first is yielded: PlayError."""
    topics, t0, length = _checked(records, options)
    topics = set(topics)
    end = length if options.end_s is None else min(options.end_s, length)
    window = [r for r in records
              if r.topic in topics and options.start_s <= r.t - t0 <= end]
    if not window:
        raise PlayError(f"no message of {', '.join(sorted(topics))} between "
                        f"{options.start_s:g} and {end:g} s")
    scale = 0.0 if options.max_speed else 1.0 / options.rate
    lap_s = (end - options.start_s) * scale
    if options.loop and not options.max_speed and lap_s == 0:
        raise PlayError(f"--loop over {options.start_s:g} to {end:g} s: the window has no "
                        "length to repeat (--max repeats it as fast as it goes)")
    return _sends(window, t0, options.start_s, scale, lap_s, options.loop)


def _sends(window: list[Recorded], t0: float, start_s: float, scale: float, lap_s: float,
           loop: bool) -> Iterator[Send]:
    for lap in itertools.count() if loop else (0,):
        at = lap * lap_s
        for r in window:
            flight_s = r.t - t0
            at = max(at, lap * lap_s + (flight_s - start_s) * scale)   # never before the last
            yield Send(at, flight_s, r.topic, r.payload, lap)
