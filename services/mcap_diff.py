"""Compare one topic of two recordings: are the payloads the same to the last digit?

``python -m services.mcap_diff A.mcap B.mcap [--topic sim/state]`` prints how many
messages each recording has on the topic, how many payloads are byte-identical, and, where
they are not, the largest absolute difference of each numeric field (the figure that shows
a change of arithmetic is at rounding level). Exit 0 when every payload is identical, 1
otherwise, 2 for a usage error or a missing file.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import msgspec

from flatnav.messages import DEFAULT_PREFIX, SIM_STATE, decode, topic_for_key
from services.mcap_log import read_log


def topic_payloads(path: str | Path, key: str, prefix: str = DEFAULT_PREFIX) -> list[bytes]:
    """The payloads of topic ``key`` (after the prefix), in file order."""
    full = f"{prefix}/{key}"
    return [payload for k, payload, _, _ in read_log(path).records if k == full]


def _numbers(msg) -> dict[str, float]:
    out = {}
    for name, value in msgspec.structs.asdict(msg).items():
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            out[name] = float(value)
        elif isinstance(value, (list, tuple)):
            out.update({f"{name}[{i}]": float(v) for i, v in enumerate(value)
                        if isinstance(v, (int, float)) and not isinstance(v, bool)})
    return out


def compare(a: list[bytes], b: list[bytes], key: str, prefix: str = DEFAULT_PREFIX) -> dict:
    """Counts, identical payloads, first differing index, max |difference| per field."""
    topic = topic_for_key(f"{prefix}/{key}", prefix)
    same = sum(x == y for x, y in zip(a, b))
    first = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), None)
    max_diff: dict[str, float] = {}
    if topic is not None and first is not None:
        for x, y in zip(a[first:], b[first:]):
            if x == y:
                continue
            na, nb = _numbers(decode(topic, x)), _numbers(decode(topic, y))
            for name in na.keys() & nb.keys():
                d = abs(na[name] - nb[name])
                if math.isfinite(d):
                    max_diff[name] = max(max_diff.get(name, 0.0), d)
    return {"a": len(a), "b": len(b), "identical": same, "first_difference": first,
            "max_abs_difference": dict(sorted(max_diff.items())),
            "equal": len(a) == len(b) == same}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m services.mcap_diff", description=__doc__)
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--topic", default=SIM_STATE.key, help="topic key after the prefix")
    ap.add_argument("--prefix", default=DEFAULT_PREFIX)
    args = ap.parse_args(argv)
    for p in (args.a, args.b):
        if not Path(p).is_file():
            print(f"error: no such recording: {p}", file=sys.stderr)
            return 2
    r = compare(topic_payloads(args.a, args.topic, args.prefix),
                topic_payloads(args.b, args.topic, args.prefix), args.topic, args.prefix)
    print(f"{args.topic}: {r['a']} vs {r['b']} messages, {r['identical']} byte-identical")
    if not r["equal"]:
        print(f"first difference at message {r['first_difference']}")
        for name, d in r["max_abs_difference"].items():
            print(f"  max |{name} difference| = {d:.3e}")
    return 0 if r["equal"] else 1


if __name__ == "__main__":
    sys.exit(main())
