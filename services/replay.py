"""``flatnav replay LOG.mcap --service NAME [--transport inproc|zenoh]``.

The replayable nodes, their inputs and outputs come from the manifest
(services/dataflow.yml: ``replay: true``).

A fresh instance of the service is given the config the flight was recorded
with (MCAP metadata ``flatnav.config``, or ``--scenario``), and the recorded
inputs of that service byte for byte, in recorded order; everything it
publishes is compared, topic by topic and in order, with what was recorded.

- ``inproc`` (default): the node on the in-process transport of the Bus, each
  input delivered before the next.
- ``zenoh``: ``python -m services.node NAME`` as its own process on a private
  router on loopback; the inputs are published from one session (so they
  arrive in order), and the outputs are collected until they stop coming.

A replay that compared no output message at all fails (exit code 1): it would
otherwise say that outputs match when nothing was checked.

Comparison: a payload matches when it is byte-identical, or when both decode
to the same structure whose numbers agree within ``tol`` (absolute and
relative; default ``DEFAULT_TOL``, ``--tol 0`` demands equal numbers). The
tolerance exists only for last-bit differences of floating point between
library builds (OpenCV, NumPy); the summary says how many payloads were
byte-identical.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

from flatnav.config import Config, config_from_dict, known_keys_only
from flatnav.messages import (DEFAULT_PREFIX, LOCKSTEP_ACK, DecodeError, decode, payload_time,
                              topic, topic_for_key)
from services.bus import InprocBus
from services.manifest import Manifest, load_manifest
from services.mcap_log import known_topics, read_log, recorded_config
from services.replay_zenoh import ReplayProcessError, replay_process

DEFAULT_TOL = 1e-9
logger = logging.getLogger("flatnav.replay")


class ReplayError(ValueError):
    """The recording cannot be replayed (no config, no inputs, unknown service)."""


@dataclass
class TopicDiff:
    key: str
    recorded: int
    replayed: int
    identical: int = 0          # byte-identical payloads
    within_tol: int = 0         # equal after decoding, numbers within the tolerance
    mismatched: int = 0
    first_mismatch: str | None = None

    @property
    def ok(self) -> bool:
        return self.mismatched == 0 and self.recorded == self.replayed


@dataclass
class ReplayResult:
    service: str
    inputs: int
    topics: list[TopicDiff] = field(default_factory=list)
    truncated: str | None = None
    not_recorded: list[str] = field(default_factory=list)   # outputs newer than the recording

    @property
    def compared(self) -> int:
        """Output messages compared (recorded or replayed, on the topics compared)."""
        return sum(max(t.recorded, t.replayed) for t in self.topics)

    @property
    def ok(self) -> bool:
        """Every output as recorded, and at least one: a replay that compared nothing (no
        output recorded or replayed, or none of its topics known to the recording) proves
        nothing, and is a failure."""
        return self.compared > 0 and all(t.ok for t in self.topics)

    def summary(self) -> str:
        lines = [f"replay of {self.service}: {self.inputs} recorded inputs fed"]
        if self.truncated:
            lines.append(f"  note: the recording ends early ({self.truncated})")
        for key in self.not_recorded:
            lines.append(f"  note: {key} is not a topic of the flatnav that made the "
                         "recording: not compared")
        for d in self.topics:
            state = "match" if d.ok else "MISMATCH"
            lines.append(f"  {d.key:<28} recorded {d.recorded:>6}  replayed {d.replayed:>6}  "
                         f"identical {d.identical:>6}  within tol {d.within_tol:>4}  "
                         f"differ {d.mismatched:>4}  {state}")
            if d.first_mismatch:
                lines.append(f"    first difference: {d.first_mismatch}")
        if not self.compared:
            lines.append(f"result: nothing compared: {self.service} published nothing and the "
                         "recording holds none of its outputs")
        else:
            lines.append("result: " + ("outputs match the recording" if self.ok
                                       else "outputs differ from the recording"))
        return "\n".join(lines)


def _differences(a, b, tol: float, where: str = "") -> list[str]:
    """Where two decoded payloads differ (numbers within ``tol`` are equal)."""
    if isinstance(a, bool) or isinstance(b, bool) or not (
            isinstance(a, (int, float)) and isinstance(b, (int, float))):
        if type(a) is not type(b):
            return [f"{where or '.'}: {a!r} != {b!r}"]
    if isinstance(a, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{where}.{k}: present in only one")
            else:
                out += _differences(a[k], b[k], tol, f"{where}.{k}")
        return out
    if isinstance(a, list):
        if len(a) != len(b):
            return [f"{where}: {len(a)} items != {len(b)}"]
        out = []
        for i, (x, y) in enumerate(zip(a, b)):
            out += _differences(x, y, tol, f"{where}[{i}]")
        return out
    if isinstance(a, (int, float)) and not isinstance(a, bool):
        if not math.isclose(a, b, rel_tol=tol, abs_tol=tol):
            return [f"{where}: recorded {a!r}, replayed {b!r} (diff {abs(a - b):.3g})"]
        return []
    return [] if a == b else [f"{where or '.'}: {a!r} != {b!r}"]


def _compare(key: str, recorded: list[bytes], replayed: list[bytes], tol: float) -> TopicDiff:
    d = TopicDiff(key, len(recorded), len(replayed))
    for i, (a, b) in enumerate(zip(recorded, replayed)):
        if a == b:
            d.identical += 1
            continue
        try:
            diffs = _differences(json.loads(a), json.loads(b), tol)
        except ValueError:
            diffs = ["a payload is not JSON"]
        if diffs:
            d.mismatched += 1
            if d.first_mismatch is None:
                more = f" (+{len(diffs) - 1} more fields)" if len(diffs) > 1 else ""
                d.first_mismatch = f"message {i}: {diffs[0]}{more}"
        else:
            d.within_tol += 1
    if d.recorded != d.replayed and d.first_mismatch is None:
        d.first_mismatch = (f"message {min(d.recorded, d.replayed)}: only in the "
                            f"{'recording' if d.recorded > d.replayed else 'replay'}")
    return d


TRANSPORTS = ("inproc", "zenoh")


def replay(path: str | Path, service: str, cfg: Config | None = None,
           tol: float = DEFAULT_TOL, transport: str = "inproc",
           manifest: Manifest | None = None) -> ReplayResult:
    manifest = manifest or load_manifest()
    if service not in manifest.replayable():
        raise ReplayError(f"cannot replay {service!r}: one of "
                          f"{', '.join(manifest.replayable())}")
    if transport not in TRANSPORTS:
        raise ReplayError(f"unknown transport {transport!r}: one of {', '.join(TRANSPORTS)}")
    log = read_log(path)
    meta = recorded_config(log)
    if cfg is None:
        if meta is None:
            raise ReplayError(f"{path}: no {'flatnav.config'} metadata: give --scenario")
        data, dropped = known_keys_only(meta[0])
        if dropped:   # an older flatnav's recording: settings since removed
            logger.warning("%s: the recorded config has %s, which this flatnav no longer has: "
                         "ignored", path, ", ".join(dropped))
        cfg = config_from_dict(data)
    prefix = meta[1] if meta else DEFAULT_PREFIX
    entry = manifest.nodes[service]
    in_keys = {topic(k).full_key(prefix) for k in entry.inputs}
    out_keys = [topic(k).full_key(prefix) for k in entry.outputs]
    feed = [(key, payload, t) for key, payload, t, _ in log.records if key in in_keys]
    if entry.replay_order == "time":
        feed = _in_message_time_order(feed, [topic(k).full_key(prefix) for k in entry.inputs],
                                      prefix)
    if not feed:
        raise ReplayError(f"{path}: no inputs of {service} recorded "
                          f"({', '.join(sorted(in_keys))})")
    recorded: dict[str, list[bytes]] = {k: [] for k in out_keys}
    for key, payload, _, _ in log.records:
        if key in recorded and _published_by(service, key, payload, prefix):
            recorded[key].append(payload)
    if transport == "inproc":
        replayed = _replay_inproc(manifest, service, cfg, prefix, feed, out_keys)
    else:
        try:
            replayed = replay_process(manifest.entry_point(service), service, cfg, prefix,
                                      feed, out_keys, {k: len(v) for k, v in recorded.items()})
        except ReplayProcessError as exc:
            raise ReplayError(str(exc)) from None
    result = ReplayResult(service, len(feed), truncated=log.truncated)
    known = known_topics(log)
    if known is None:   # older than the topics metadata: what it has is what it knew
        known = {key[len(prefix) + 1:] for key, *_ in log.records}
    result.not_recorded = [k for k in out_keys if k[len(prefix) + 1:] not in known]
    result.topics = [_compare(k, recorded[k], replayed[k], tol) for k in out_keys
                     if k not in result.not_recorded]
    return result


def _published_by(service: str, key: str, payload: bytes, prefix: str) -> bool:
    """Whether ``service`` published this output: on ``lockstep/ack``, which several lockstep
    members share (the planner, the estimator), the ack names its service."""
    if key != LOCKSTEP_ACK.full_key(prefix):
        return True
    try:
        return decode(LOCKSTEP_ACK, payload).service == service
    except DecodeError:
        return True   # compared, and reported, as recorded


def _in_message_time_order(feed, input_keys: list[str], prefix: str):
    """The feed sorted by message time, ties in the order of the node's inputs.

    The recording holds arrival order at the recorder, and messages from two publishers
    can reach it out of causal order (the router forwards to each subscriber on its own).
    For a node whose inputs come from several publishers under the lockstep barrier, the
    order it really processed them in is message time, ties as its manifest lists them
    (the planner: a frame's target before the state of the same instant).
    """
    rank = {k: i for i, k in enumerate(input_keys)}

    def key(item):
        k, payload, t = item
        mt = payload_time(topic_for_key(k, prefix), payload)
        # to the nanosecond: a frame's stamp (sec, nsec) and its state's float time differ
        # in the last bit (0.6000000000000001 and 0.6)
        return (round((t if mt is None else mt) * 1e9), rank[k])
    return sorted(feed, key=key)


def _replay_inproc(manifest: Manifest, service: str, cfg: Config, prefix: str, feed,
                   out_keys) -> dict[str, list[bytes]]:
    bus = InprocBus(prefix)
    replayed: dict[str, list[bytes]] = {k: [] for k in out_keys}
    manifest.build_node(service, cfg, bus)
    bus.tap(lambda key, payload, t: replayed[key].append(payload) if key in replayed else None)
    for key, payload, t in feed:
        bus.publish_raw(key, payload, t)
        bus.spin()
    return replayed
