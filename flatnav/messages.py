"""Every message type, its JSON Schema and its topic key (SPEC section 4).

This module is the one place that spells a key: services and tools use the
``Topic`` objects below. Payloads are compact JSON (MCAP ``message_encoding:
json``, schema encoding ``jsonschema``); camera frames use ``foxglove.RawImage``.
:func:`decode` validates a payload against its schema (the subset of JSON
Schema used here) and rejects non-finite numbers, so a node never sees NaN.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

DEFAULT_PREFIX = "flatnav"
MAX_PAYLOAD_BYTES = 8 * 1024 * 1024


class DecodeError(ValueError):
    """A payload that is not a valid message of its topic."""


@dataclass(frozen=True)
class Topic:
    key: str            # after the prefix, e.g. "sim/state"
    schema_name: str
    schema: dict

    def full_key(self, prefix: str = DEFAULT_PREFIX) -> str:
        return f"{prefix}/{self.key}"


NUM = {"type": "number"}
NUM_OR_NULL = {"type": ["number", "null"]}
BOOL = {"type": "boolean"}
STR = {"type": "string"}
NUM_ARRAY = {"type": "array", "items": NUM}
NUM_ARRAY_NULLS = {"type": "array", "items": NUM_OR_NULL}


def _obj(props: dict, required: list[str] | None = None, title: str | None = None) -> dict:
    schema = {"type": "object", "properties": props,
              "required": list(props) if required is None else required}
    if title:
        schema = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, **schema}
    return schema


_STATE_FIELDS = ["x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw",
                 "roll_rate", "pitch_rate", "yaw_rate"]
_SERIES = _obj({"t": NUM_ARRAY_NULLS, "u": NUM_ARRAY_NULLS, "v": NUM_ARRAY_NULLS})
_CHECK = _obj({"name": STR, "ok": BOOL, "detail": STR, "t": NUM_OR_NULL, "value": NUM_OR_NULL,
               "limit": NUM_OR_NULL, "unit": STR, "level": STR}, ["name", "ok", "detail"])
_DERIVS = {"type": "array", "items": NUM_ARRAY_NULLS}

SIM_STATE = Topic("sim/state", "flatnav.SimState", _obj(
    {"t": NUM, **{k: NUM for k in _STATE_FIELDS}}, title="flatnav.SimState"))

SIM_CAMERA = Topic("sim/camera", "foxglove.RawImage", _obj({
    "timestamp": _obj({"sec": {"type": "integer"}, "nsec": {"type": "integer"}}),
    "frame_id": STR,
    "width": {"type": "integer"}, "height": {"type": "integer"},
    "encoding": STR, "step": {"type": "integer"},
    "data": {"type": "string", "contentEncoding": "base64"},
}, title="foxglove.RawImage"))

SIM_TARGET_TRUTH = Topic("sim/target_truth", "flatnav.TargetTruth", _obj(
    {"t": NUM, "u": NUM_OR_NULL, "v": NUM_OR_NULL, "visible": BOOL}, title="flatnav.TargetTruth"))

# Not in SPEC section 4: the altimeter, sampled with each frame (same ``t``), so that
# vision needs no control-rate state stream. ``z`` m above the ground.
SIM_ALTIMETER = Topic("sim/altimeter", "flatnav.Altimeter", _obj(
    {"t": NUM, "z": NUM}, title="flatnav.Altimeter"))

VISION_TARGET = Topic("vision/target", "flatnav.VisionTarget", _obj({
    "t": NUM, "detected": BOOL, "u": NUM_OR_NULL, "v": NUM_OR_NULL, "area": NUM_OR_NULL,
    "est_u": NUM_OR_NULL, "est_v": NUM_OR_NULL, "est_area": NUM_OR_NULL,
}, title="flatnav.VisionTarget"))

PLANNER_PLAN = Topic("planner/plan", "flatnav.Plan", _obj({
    "t": NUM, "feasible": BOOL,
    "checks": {"type": "array", "items": _CHECK},
    "virtual_robot": {"type": "object"},
    "image_path": _SERIES,
    "robot_image_path": _SERIES,
    "reference": _obj({"t": NUM_ARRAY_NULLS, "x": NUM_ARRAY_NULLS, "y": NUM_ARRAY_NULLS,
                       "z": NUM_ARRAY_NULLS, "yaw": NUM_ARRAY_NULLS,
                       "derivatives": _obj({"x": _DERIVS, "y": _DERIVS, "z": _DERIVS,
                                            "yaw": _DERIVS})},
                      ["t", "x", "y", "z", "yaw"]),
}, title="flatnav.Plan"))

_REF = _obj({"x": NUM, "y": NUM, "z": NUM, "yaw": NUM})
CONTROL_COMMAND = Topic("control/command", "flatnav.ControlCommand", _obj({
    "t": NUM, "u": {"type": "array", "items": NUM}, "thrust": {"type": "array", "items": NUM},
    "ref": _REF, "mode": {"type": "string", "enum": ["hover", "track", "failsafe"]},
    "saturated": BOOL,
}, title="flatnav.ControlCommand"))

RADIO_STATUS = Topic("radio/status", "flatnav.RadioStatus", _obj({
    "t": NUM, "connected": BOOL, "frames_sent": {"type": "integer"},
    "errors": {"type": "integer"}, "failsafe": BOOL}, title="flatnav.RadioStatus"))

MISSION_PHASES = ("climb", "search", "plan", "track", "descend", "done", "abort")
MISSION_STATUS = Topic("mission/status", "flatnav.MissionStatus", _obj({
    "t": NUM, "phase": {"type": "string", "enum": list(MISSION_PHASES)}, "detail": STR,
}, title="flatnav.MissionStatus"))

# Not in SPEC section 4: the lockstep handshake (services/sim/node.py). The planner
# acknowledges a message it has processed (``input`` key, ``input_t`` its time; ``t``
# the latest time it has seen) and says from which state time it must be waited
# for again (``next_t``, null: never), so a lockstep sim never runs ahead of the
# mission logic: the same flight on every transport.
LOCKSTEP_ACK = Topic("lockstep/ack", "flatnav.LockstepAck", _obj({
    "t": NUM, "service": STR, "input": STR, "input_t": NUM, "next_t": NUM_OR_NULL},
    title="flatnav.LockstepAck"))

TOPICS: tuple[Topic, ...] = (SIM_STATE, SIM_CAMERA, SIM_TARGET_TRUTH, VISION_TARGET,
                             PLANNER_PLAN, CONTROL_COMMAND, RADIO_STATUS, MISSION_STATUS,
                             SIM_ALTIMETER, LOCKSTEP_ACK)
BY_KEY = {t.key: t for t in TOPICS}

SERVICES = ("sim", "vision", "planner", "control", "recorder")


def liveliness_key(service: str, prefix: str = DEFAULT_PREFIX) -> str:
    """Key of the liveliness token a running service holds."""
    return f"{prefix}/live/{service}"


def all_keys(prefix: str = DEFAULT_PREFIX) -> str:
    """Key expression matching every topic under ``prefix`` (what the recorder records)."""
    return f"{prefix}/**"


def topic_for_key(full_key: str, prefix: str = DEFAULT_PREFIX) -> Topic | None:
    if not full_key.startswith(prefix + "/"):
        return None
    return BY_KEY.get(full_key[len(prefix) + 1:])


# --------------------------------------------------------------------------------------

def message_time(topic: Topic, msg: dict) -> float:
    """Sim time of a message (RawImage carries it as timestamp sec/nsec)."""
    if topic is SIM_CAMERA:
        return stamp_time(msg["timestamp"])
    return float(msg["t"])


def stamp_time(s: dict) -> float:
    return s["sec"] + s["nsec"] * 1e-9


def stamp(t: float) -> dict:
    """foxglove Time of a sim time."""
    ns = int(round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def finite_or_none(values) -> list:
    """A list for JSON: non-finite numbers become null (strict JSON has no NaN)."""
    return [float(v) if math.isfinite(v) else None for v in (float(x) for x in values)]


def encode(topic: Topic, msg: dict) -> bytes:
    """Compact JSON; NaN or infinity is a programming error here, not a payload."""
    return json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()


_JSON_TYPES = {"number": (int, float), "integer": (int,), "string": (str,), "boolean": (bool,),
               "object": (dict,), "array": (list,), "null": (type(None),)}


def _type_ok(value, name: str) -> bool:
    if isinstance(value, bool) and name in ("number", "integer"):
        return False
    if isinstance(value, float) and not math.isfinite(value):  # e.g. 1e400 parses as inf
        return False
    return isinstance(value, _JSON_TYPES[name])


def _validate(value, schema: dict, where: str) -> None:
    types = schema.get("type")
    if types is not None:
        names = types if isinstance(types, list) else [types]
        if not any(_type_ok(value, n) for n in names):
            raise DecodeError(f"{where}: expected {'/'.join(names)}, got {type(value).__name__}")
    if "enum" in schema and value not in schema["enum"]:
        raise DecodeError(f"{where}: {value!r} not in {schema['enum']}")
    if isinstance(value, dict):
        for key in schema.get("required", ()):
            if key not in value:
                raise DecodeError(f"{where}: missing field {key!r}")
        for key, sub in schema.get("properties", {}).items():
            if key not in value:
                continue
            v = value[key]
            if sub is NUM:  # fast path: most fields are plain numbers
                if type(v) is int or (type(v) is float and math.isfinite(v)):
                    continue
                raise DecodeError(f"{where}.{key}: expected a finite number, got {v!r}")
            _validate(v, sub, f"{where}.{key}")
    elif isinstance(value, list) and "items" in schema:
        items = schema["items"]
        if items in (NUM, NUM_OR_NULL):  # fast path for the long arrays of a plan
            allowed = (int, float) if items is NUM else (int, float, type(None))
            if not all(isinstance(v, allowed) and not isinstance(v, bool)
                       and (not isinstance(v, float) or math.isfinite(v)) for v in value):
                raise DecodeError(f"{where}: expected an array of finite numbers")
        else:
            for i, v in enumerate(value):
                _validate(v, items, f"{where}[{i}]")


def _reject_constant(token: str):
    raise DecodeError(f"non-finite number {token} in payload")


def _finite_float(token: str) -> float:
    v = float(token)
    if not math.isfinite(v):   # 1e999 parses as inf: refused wherever it is, not only in typed fields
        raise DecodeError(f"non-finite number {token[:20]} in payload")
    return v


_INT_LIMIT = 2 ** 63


def _bounded_int(token: str) -> int:
    v = int(token)
    if not -_INT_LIMIT <= v < _INT_LIMIT:   # no field needs more; a float() of it could overflow
        raise DecodeError(f"integer {token[:20]}... out of range")
    return v


def decode(topic: Topic, payload: bytes | str) -> dict:
    """Parse and validate a payload of ``topic``; DecodeError on anything wrong."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise DecodeError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    try:
        msg = json.loads(payload, parse_constant=_reject_constant, parse_float=_finite_float,
                         parse_int=_bounded_int)
    except DecodeError:
        raise
    except (ValueError, UnicodeDecodeError, RecursionError) as exc:
        raise DecodeError(f"malformed JSON: {type(exc).__name__}: {exc}"[:200]) from None
    _validate(msg, topic.schema, topic.key)
    return msg
