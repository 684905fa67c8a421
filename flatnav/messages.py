"""Every message type, its JSON Schema and its topic key (docs/conventions.md, topics).

This module is the one place that spells a key: services and tools use the
``Topic`` objects below. Every message is a :class:`msgspec.Struct`; the wire is
compact JSON (MCAP ``message_encoding: json``, schema encoding ``jsonschema``),
and each topic's JSON Schema is generated from its type. Camera frames use
``foxglove.RawImage``.

:func:`decode` is msgspec's typed decoder plus the refusals a flight needs, each
a :class:`DecodeError` with a one-line reason:

- non-finite numbers anywhere (``1e999`` overflows: msgspec refuses it in a
  typed field, and the slow path below refuses it in an unknown one);
- integers beyond int64 (``Int64``);
- wrong types, missing fields, values outside an enum;
- payloads over ``MAX_PAYLOAD_BYTES``.

Unknown fields are allowed (a newer producer may add some) but checked for the
same refusals: a payload with one takes a slower path that validates the
whole document before the typed conversion. A non-finite float given to
:func:`encode` becomes ``null``, which only a nullable field accepts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Annotated, Any, Literal

import msgspec

from flatnav.state import VehicleState

DEFAULT_PREFIX = "flatnav"
MAX_PAYLOAD_BYTES = 8 * 1024 * 1024
INT64_MIN, INT64_MAX = -2 ** 63, 2 ** 63 - 1

Int64 = Annotated[int, msgspec.Meta(ge=INT64_MIN, le=INT64_MAX)]
Series = list[float | None]   # a sampled signal; null where a value was not finite


class DecodeError(ValueError):
    """A payload that is not a valid message of its topic."""


class Message(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Base of every message: ``t`` is its sim time (s), unless it says otherwise."""

    def time_s(self) -> float:
        return self.t


# -- the messages ----------------------------------------------------------------------
# sim/state is the core's VehicleState itself (flatnav/state.py): no conversion.

class Time(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """foxglove Time."""
    sec: Int64
    nsec: Int64


class RawImage(Message, frozen=True):
    """foxglove.RawImage; ``data`` travels base64-encoded."""
    timestamp: Time
    frame_id: str
    width: Int64
    height: Int64
    encoding: str
    step: Int64
    data: bytes

    def time_s(self) -> float:
        return stamp_time(self.timestamp)

    @classmethod
    def mono8(cls, t: float, frame) -> "RawImage":
        """A camera frame at sim time ``t``: ``frame`` a (height, width) uint8 array."""
        h, w = frame.shape
        return cls(timestamp=stamp(t), frame_id="camera", width=int(w), height=int(h),
                   encoding="mono8", step=int(w), data=frame.tobytes())


class TargetTruth(Message, frozen=True):
    t: float
    u: float | None      # px, null when not visible
    v: float | None
    visible: bool


class Altimeter(Message, frozen=True):
    """Added to the topics of docs/conventions.md: an altitude ``z``, m. On ``sim/altimeter``
    the altitude above the ground sampled with each frame (same ``t``), so that vision needs
    no control-rate state stream; on ``sensors/altimeter`` a barometer-like altitude above
    the take-off point, with noise (flatnav/sim/sensors.py)."""
    t: float
    z: float


class VisionTarget(Message, frozen=True):
    t: float                  # frame time
    detected: bool
    u: float | None           # px, null when not detected
    v: float | None
    area: float | None        # px^2
    est_u: float | None       # Kalman estimate, present once tracking
    est_v: float | None
    est_area: float | None


class PlanCheck(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """One feasibility check of a plan (flatnav/feasibility.py)."""
    name: str
    ok: bool
    detail: str
    t: float | None = None        # worst time, s
    value: float | None = None    # worst value, in ``unit``
    limit: float | None = None
    unit: str = ""
    level: str = "error"          # "error" makes the plan infeasible; "warning" does not


class ImageSeries(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    t: Series
    u: Series
    v: Series


class Derivatives(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Rows k = 1.. of each flat output's derivatives (x, y, z: up to 4; yaw: up to 2)."""
    x: list[Series]
    y: list[Series]
    z: list[Series]
    yaw: list[Series]


class ReferenceSeries(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    t: Series
    x: Series
    y: Series
    z: Series
    yaw: Series
    derivatives: Derivatives | None = None


class VirtualRobot(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    kind: str
    k1: float
    k2: float
    yaw_mode: str
    inputs: dict[str, Series]             # the robot's inputs over time (v, omega, ...)
    target_xy: tuple[float, float]        # m
    path_window: tuple[float, float]      # (t_i, t_f), absolute s


class Plan(Message, frozen=True):
    t: float
    feasible: bool
    checks: list[PlanCheck]
    virtual_robot: VirtualRobot
    image_path: ImageSeries
    robot_image_path: ImageSeries
    reference: ReferenceSeries


class RefPoint(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    x: float
    y: float
    z: float
    yaw: float


class ControlCommand(Message, frozen=True):
    t: float
    u: list[float]                         # [u1, u2, u3, u4]
    thrust: list[float]                    # [T1..T4] N
    ref: RefPoint
    mode: Literal["hover", "track", "rejoin", "failsafe"]
    saturated: bool


class RadioStatus(Message, frozen=True):
    t: float
    connected: bool
    frames_sent: Int64
    errors: Int64                  # write failures, port losses and failed opens
    failsafe: bool                 # the frames now going out are failsafe frames
    port: str = ""
    latency_ms: float | None = None   # command received -> its frame written, last one
    rejected: Int64 = 0            # commands not forwarded (not finite, out of range, stale)
    reconnects: Int64 = 0


class PlannerState(Message, frozen=True):
    """The planner's checkpoint (flatnav/mission.py, flatnav/lockstep.py): everything a
    restarted planner needs to go on exactly where the dead one stopped."""
    t: float                          # the latest message time it had seen
    phase: Phase
    detail: str
    streak: Int64                     # consecutive detections while searching
    window: list[float] | None        # [t_i, t_f, end] of the accepted plan, absolute s
    next_state_t: float | None        # its lockstep member's next awaited state time
    acked: dict[str, float]           # input key -> the latest input time it acknowledged
    announced: bool


class VisionTrack(Message, frozen=True, omit_defaults=True):
    """The tracker's checkpoint (flatnav/tracker.py): the Kalman state after the frame at
    ``t``, so a restarted vision goes on with the same filter, and the image places found
    fixed to the camera (flatnav/vision_pipeline.py), so it does not take them again."""
    t: float
    x: list[float] | None             # [u, v, area, u', v', area'] (None: no track)
    p: list[list[float]] | None       # its 6 x 6 covariance
    t_measured: float | None          # time of the last accepted measurement
    gated_total: Int64
    camera_fixed: list[tuple[float, float]] = []   # (u, v) px; left out of the JSON when none


class EstimatorState(Message, frozen=True):
    """The estimator's checkpoint (flatnav/estimator.py): the filter at ``t``, so a restarted
    estimator goes on from it rather than from nothing (its history of late frames is not in
    it: a frame older than ``t`` is refused as late)."""
    t: float
    x: list[float]                    # the 24 states (flatnav/estimator.py's order)
    p: list[list[float]]              # their 24 x 24 covariance
    thrust: list[float]               # the latest command applied, N per rotor ...
    cmd_t: float | None               # ... and the state's time it was computed for


class CameraTimeBase(Message, frozen=True):
    """Where the camera's t = 0 is on its host's CLOCK_MONOTONIC (``t``: always 0.0), and that
    clock's boot, so a service on another host or boot never takes it for its own clock."""
    t: float
    monotonic_s: float
    boot_id: str                   # "": unknown (never matches)


class CardOutput(Message, frozen=True):
    """What the joystick card drives: one accepted frame, or its own watchdog's neutral."""
    t: float                       # sim time when the card applied it (the card's clock)
    seq: Int64                     # sequence number of the frame (-1: watchdog neutral)
    codes: list[Int64]             # DAC8564 codes, channels A..D (rotors 1..4)
    words: list[Int64]             # the four 24-bit DAC8564 words shifted out
    thrust: list[float]            # N, the thrusts the codes stand for (calibration)
    armed: bool
    failsafe: bool


class ImuSample(Message, frozen=True):
    """Added to the topics of docs/conventions.md: one IMU sample, body axes
    (x forward, y left, z up), with the sensor's noise and bias."""
    t: float
    gyro: list[float]              # rad/s [3]
    accel: list[float]             # m/s^2 [3], specific force (+g up at rest)


# Derived from VehicleState: its JSON starts with the same 13 fields in the same order.
class StateEstimate(VehicleState, frozen=True):
    """The ``sim/state`` fields estimated (flatnav/estimator.py), their standard
    deviations, the external force per unit mass and ``valid`` (control flies on it only
    while valid; ``reason`` says why not)."""
    std: list[float]               # the 12 values' standard deviations, same order
    force: list[float]             # external force / mass, world, m/s^2 [3]
    force_std: list[float]
    force_rate: list[float]        # its time derivative, m/s^3 [3]
    valid: bool
    reason: str = ""

    def state(self) -> VehicleState:
        return VehicleState(self.t, *self.values())


MISSION_PHASES = ("climb", "search", "plan", "track", "descend", "done", "abort")
Phase = Literal["climb", "search", "plan", "track", "descend", "done", "abort"]


class MissionStatus(Message, frozen=True):
    t: float
    phase: Phase
    detail: str


class LockstepAck(Message, frozen=True):
    """Added to the topics of docs/conventions.md: a lockstep barrier's acknowledgement (flatnav/lockstep.py).
    The node that processed ``input`` at ``input_t`` says so; ``t`` is the latest time it
    has seen, ``next_t`` the state time from which it must be waited for again (null:
    never)."""
    t: float
    service: str
    input: str
    input_t: float
    next_t: float | None


# -- topics ----------------------------------------------------------------------------

def _inline_refs(node: Any, defs: dict) -> Any:
    """The schema with every ``$ref`` replaced by its definition (one self-contained
    document per channel, as Foxglove reads it)."""
    if isinstance(node, dict):
        if "$ref" in node:
            return _inline_refs(defs[node["$ref"].rsplit("/", 1)[1]], defs)
        # unknown fields are accepted (see decode): no additionalProperties: false
        out = {k: _inline_refs(v, defs) for k, v in node.items()
               if k != "$defs" and not (k == "additionalProperties" and v is False)}
        if "enum" in out and all(isinstance(v, str) for v in out["enum"]):
            out.setdefault("type", "string")   # msgspec leaves it implicit
        return out
    if isinstance(node, list):
        return [_inline_refs(v, defs) for v in node]
    return node


@dataclass(frozen=True)
class Topic:
    key: str            # after the prefix, e.g. "sim/state"
    schema_name: str
    type: type
    # one publisher, in time order: a subscriber's bus drops a message older than the last
    # (False: several publish it, each in its own order; the barrier orders acks per member)
    ordered: bool = True
    decoder: msgspec.json.Decoder = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "decoder", msgspec.json.Decoder(self.type))

    def full_key(self, prefix: str = DEFAULT_PREFIX) -> str:
        return f"{prefix}/{self.key}"

    @cached_property
    def schema(self) -> dict:
        """JSON Schema (draft 2020-12) generated from the type, titled ``schema_name``."""
        raw = msgspec.json.schema(self.type)
        body = _inline_refs(raw, raw.get("$defs", {}))
        body.pop("title", None)
        return {"$schema": "https://json-schema.org/draft/2020-12/schema",
                "title": self.schema_name, **body}


SIM_STATE = Topic("sim/state", "flatnav.SimState", VehicleState)
SIM_CAMERA = Topic("sim/camera", "foxglove.RawImage", RawImage)
SIM_TARGET_TRUTH = Topic("sim/target_truth", "flatnav.TargetTruth", TargetTruth)
SIM_ALTIMETER = Topic("sim/altimeter", "flatnav.Altimeter", Altimeter)
VISION_TARGET = Topic("vision/target", "flatnav.VisionTarget", VisionTarget)
PLANNER_PLAN = Topic("planner/plan", "flatnav.Plan", Plan)
CONTROL_COMMAND = Topic("control/command", "flatnav.ControlCommand", ControlCommand)
RADIO_STATUS = Topic("radio/status", "flatnav.RadioStatus", RadioStatus)
MISSION_STATUS = Topic("mission/status", "flatnav.MissionStatus", MissionStatus)
CARD_OUTPUT = Topic("card/output", "flatnav.CardOutput", CardOutput)
PLANNER_STATE = Topic("planner/state", "flatnav.PlannerState", PlannerState)
VISION_TRACK = Topic("vision/track", "flatnav.VisionTrack", VisionTrack)
ESTIMATOR_STATE = Topic("estimator/state", "flatnav.EstimatorState", EstimatorState)
LOCKSTEP_ACK = Topic("lockstep/ack", "flatnav.LockstepAck", LockstepAck, ordered=False)
CAMERA_IMAGE = Topic("camera/image", "foxglove.RawImage", RawImage)
CAMERA_TIME_BASE = Topic("camera/time_base", "flatnav.CameraTimeBase", CameraTimeBase)
SENSORS_IMU = Topic("sensors/imu", "flatnav.ImuSample", ImuSample)
SENSORS_ALTIMETER = Topic("sensors/altimeter", "flatnav.Altimeter", Altimeter)
STATE_ESTIMATE = Topic("state/estimate", "flatnav.StateEstimate", StateEstimate)

TOPICS: tuple[Topic, ...] = (SIM_STATE, SIM_CAMERA, SIM_TARGET_TRUTH, VISION_TARGET,
                             PLANNER_PLAN, CONTROL_COMMAND, RADIO_STATUS, MISSION_STATUS,
                             SIM_ALTIMETER, LOCKSTEP_ACK, CARD_OUTPUT, PLANNER_STATE,
                             VISION_TRACK, CAMERA_IMAGE, SENSORS_IMU, SENSORS_ALTIMETER,
                             STATE_ESTIMATE, ESTIMATOR_STATE, CAMERA_TIME_BASE)
BY_KEY = {t.key: t for t in TOPICS}


@dataclass(frozen=True)
class ViewTopic:
    """A Foxglove view of the flight: protobuf with the official foxglove-sdk schema
    ``schema_name``, derived from the topics above (services/foxglove/convert.py). The
    recorder writes them beside the flight's own topics and the live bridge serves them;
    nothing subscribes to them on the bus."""
    key: str
    schema_name: str

    def full_key(self, prefix: str = DEFAULT_PREFIX) -> str:
        return f"{prefix}/{self.key}"


VIEW_TRANSFORMS = ViewTopic("view/tf", "foxglove.FrameTransforms")
VIEW_SCENE = ViewTopic("view/scene", "foxglove.SceneUpdate")
VIEW_ANNOTATIONS = ViewTopic("view/annotations", "foxglove.ImageAnnotations")
VIEW_CALIBRATION = ViewTopic("view/calibration", "foxglove.CameraCalibration")
# a RawImage topic as Foxglove gets it: same key, PNG (lossless) in a foxglove.CompressedImage
COMPRESSED_IMAGE = "foxglove.CompressedImage"
VIEW_TOPICS: tuple[ViewTopic, ...] = (VIEW_TRANSFORMS, VIEW_SCENE, VIEW_ANNOTATIONS,
                                      VIEW_CALIBRATION)


def topic(key: str) -> Topic:
    """The topic of a key (after the prefix); KeyError names the known ones."""
    try:
        return BY_KEY[key]
    except KeyError:
        raise KeyError(f"unknown topic {key!r} (known: {', '.join(BY_KEY)})") from None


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


# -- time ------------------------------------------------------------------------------

def stamp_time(s: Time) -> float:
    return s.sec + s.nsec * 1e-9


def stamp(t: float) -> Time:
    """foxglove Time of a sim time."""
    ns = int(round(t * 1e9))
    return Time(ns // 1_000_000_000, ns % 1_000_000_000)


class _Timed(msgspec.Struct):
    t: float


class _Stamped(msgspec.Struct):
    timestamp: Time


_TIME_DECODERS = {True: msgspec.json.Decoder(_Stamped), False: msgspec.json.Decoder(_Timed)}


def payload_time(topic: Topic, payload: bytes) -> float | None:
    """The time of a payload read without validating the rest (the recorder); None when
    it has no readable, finite time."""
    try:
        m = _TIME_DECODERS[topic.type is RawImage].decode(payload)
    except (msgspec.DecodeError, OverflowError):
        return None
    t = stamp_time(m.timestamp) if topic.type is RawImage else m.t
    return t if math.isfinite(t) else None


def finite_or_none(values) -> list:
    """A list for JSON: non-finite numbers become null (strict JSON has no NaN)."""
    return [float(v) if math.isfinite(v) else None for v in (float(x) for x in values)]


# -- encoding and decoding -------------------------------------------------------------

# Strict: no enc_hook. A numpy scalar (numpy.float64 from an array, numpy.bool_ from a
# comparison) in a message is a bug at its source and fails here, in every test, instead
# of in one flight (tests/test_encoding.py encodes every message type from the core).
_ENCODER = msgspec.json.Encoder()
_UNTYPED = msgspec.json.Decoder()


def encode(msg: Message) -> bytes:
    """Compact JSON of a message."""
    return _ENCODER.encode(msg)


def to_builtins(msg: Message) -> Any:
    """The message as plain dicts and lists (for files and tests)."""
    return msgspec.to_builtins(msg)


def _check_numbers(value: Any, where: str) -> None:
    """Non-finite floats and integers beyond int64, anywhere in a parsed document."""
    if isinstance(value, float):
        if not math.isfinite(value):
            raise DecodeError(f"{where}: non-finite number in payload")
    elif isinstance(value, int) and not isinstance(value, bool):
        if not INT64_MIN <= value <= INT64_MAX:
            raise DecodeError(f"{where}: integer out of the int64 range")
    elif isinstance(value, dict):
        for k, v in value.items():
            _check_numbers(v, f"{where}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_numbers(v, f"{where}[{i}]")


def _known_fields(value: Any, info: msgspec.inspect.Type) -> Any:
    """``value`` with the fields its type does not know removed, recursively."""
    if isinstance(info, msgspec.inspect.StructType) and isinstance(value, dict):
        fields = {f.encode_name: f.type for f in info.fields}
        return {k: _known_fields(v, fields[k]) for k, v in value.items() if k in fields}
    if isinstance(info, msgspec.inspect.UnionType):
        structs = [t for t in info.types if isinstance(t, msgspec.inspect.StructType)]
        return _known_fields(value, structs[0]) if structs and isinstance(value, dict) else value
    if isinstance(info, (msgspec.inspect.ListType, msgspec.inspect.VarTupleType)) \
            and isinstance(value, list):
        return [_known_fields(v, info.item_type) for v in value]
    if isinstance(info, msgspec.inspect.DictType) and isinstance(value, dict):
        return {k: _known_fields(v, info.value_type) for k, v in value.items()}
    return value


def _decode_with_unknown_fields(topic: Topic, payload: bytes | str) -> Message:
    try:
        doc = _UNTYPED.decode(payload)
        _check_numbers(doc, topic.key)
        return msgspec.convert(_known_fields(doc, msgspec.inspect.type_info(topic.type)),
                               topic.type)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise DecodeError(f"{topic.key}: {exc}"[:200]) from None
    except RecursionError:
        raise DecodeError(f"{topic.key}: nested too deeply") from None


def decode(topic: Topic, payload: bytes | str) -> Message:
    """Parse and validate a payload of ``topic``; DecodeError on anything wrong."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise DecodeError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    try:
        return topic.decoder.decode(payload)
    except msgspec.ValidationError as exc:
        if str(exc).startswith("Object contains unknown field"):
            return _decode_with_unknown_fields(topic, payload)
        raise DecodeError(f"{topic.key}: {exc}") from None
    except msgspec.DecodeError as exc:
        raise DecodeError(f"{topic.key}: malformed JSON: {exc}"[:200]) from None
