"""Property tests of every message decoder, and of bad input on the in-process bus.

Valid messages are drawn from each topic's generated JSON Schema (the subset msgspec
writes: objects, arrays, tuples as prefixItems, anyOf, enums, integer bounds, base64
strings), so the schema a recording carries and the decoder are checked together.
"""
import base64
import json

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from flatnav.messages import (MAX_PAYLOAD_BYTES, PLANNER_PLAN, SIM_CAMERA, SIM_STATE, TOPICS,
                              DecodeError, decode, encode, to_builtins)
from flatnav.state import VehicleState
from services.bus import InprocBus

FLOATS = st.floats(allow_nan=False, allow_infinity=False)
INTS = st.integers(-2 ** 63, 2 ** 63 - 1)   # the decoder's integer range
SCALARS = {"number": FLOATS | st.integers(-2 ** 53, 2 ** 53),  # exact in a float field
           "integer": INTS,
           "string": st.text(max_size=8), "boolean": st.booleans(), "null": st.none()}
NON_FINITE = ["NaN", "Infinity", "-Infinity", "1e999", "-1e999"]
ANY_VALUE = (st.text(max_size=3) | st.integers() | FLOATS | st.booleans() | st.none()
             | st.lists(st.integers(), max_size=2)
             | st.dictionaries(st.text(max_size=2), st.integers(), max_size=2))
by_key = pytest.mark.parametrize("topic", TOPICS, ids=lambda t: t.key)
quick = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])


def from_schema(schema):
    """Strategy of values valid under ``schema`` (the JSON Schema subset msgspec writes)."""
    if "enum" in schema:
        return st.sampled_from(schema["enum"])
    if "anyOf" in schema:
        return st.one_of([from_schema(s) for s in schema["anyOf"]])
    kind = schema["type"]
    if kind == "object":
        props = schema.get("properties")
        if props is None:  # a map (the virtual robot's inputs)
            return st.dictionaries(st.text(max_size=5), from_schema(schema["additionalProperties"]),
                                   max_size=3)
        required = schema.get("required", [])
        return st.fixed_dictionaries(
            {k: from_schema(s) for k, s in props.items() if k in required},
            optional={k: from_schema(s) for k, s in props.items() if k not in required})
    if kind == "array":
        if "prefixItems" in schema:
            return st.tuples(*map(from_schema, schema["prefixItems"])).map(list)
        return st.lists(from_schema(schema["items"]), max_size=5)
    if kind == "integer":
        return st.integers(schema.get("minimum"), schema.get("maximum"))
    if schema.get("contentEncoding") == "base64":
        return st.binary(max_size=12).map(lambda b: base64.b64encode(b).decode())
    return SCALARS[kind]


def _kinds(schema) -> set[str]:
    if "anyOf" in schema:
        return set().union(*map(_kinds, schema["anyOf"]))
    return {schema["type"]}


def _fits(value, schema):
    """Is ``value`` valid for a (scalar-level) field schema? Written apart from messages.py."""
    ok = {"number": type(value) in (int, float), "integer": type(value) is int,
          "string": type(value) is str, "boolean": type(value) is bool, "null": value is None,
          "object": type(value) is dict, "array": type(value) is list}
    return any(ok[k] for k in _kinds(schema)) and value in schema.get("enum", [value])


def _fields(topic, *kinds):
    return [k for k, s in topic.schema["properties"].items() if set(kinds) & _kinds(s)]


def _dump(msg) -> bytes:
    return json.dumps(msg, separators=(",", ":")).encode()


def _with_token(msg, field, token):
    """``msg`` as JSON with ``field`` set to a raw JSON token (NaN is not valid JSON to dump)."""
    rest = {k: v for k, v in msg.items() if k != field}
    return _dump(rest)[:-1] + f',"{field}":{token}}}'.encode()


def _state(t):
    return VehicleState(t, *([0.5] * 12))


def _assert_same(sent, got, schema, where="$"):
    """``got`` holds what was ``sent`` (ints in float fields compare equal), and the schema's
    default for every optional field that was not sent."""
    if "anyOf" in schema and sent is not None:
        schema = next(s for s in schema["anyOf"] if s.get("type") != "null")
    if isinstance(sent, dict) and "properties" in schema:
        # a message that leaves its defaults out of the JSON (omit_defaults) holds them still
        got = {**{k: sub["default"] for k, sub in schema["properties"].items()
                  if "default" in sub}, **got}
        assert set(got) == set(schema["properties"]), where
        for k, sub in schema["properties"].items():
            if k in sent:
                _assert_same(sent[k], got[k], sub, f"{where}.{k}")
            else:
                assert got[k] == sub["default"], f"{where}.{k}"
    elif isinstance(sent, list):
        assert len(got) == len(sent), where
        items = schema.get("prefixItems") or [schema.get("items", {})] * len(sent)
        for i, (a, b, sub) in enumerate(zip(sent, got, items)):
            _assert_same(a, b, sub, f"{where}[{i}]")
    elif isinstance(sent, dict):   # a map
        assert set(got) == set(sent), where
        for k in sent:
            _assert_same(sent[k], got[k], schema["additionalProperties"], f"{where}.{k}")
    else:
        assert got == sent and type(got) in ((float, int) if type(sent) in (int, float)
                                              else (type(sent),)), where


@by_key
@quick
@given(data=st.data())
def test_valid_messages_round_trip(topic, data):
    msg = data.draw(from_schema(topic.schema))
    out = decode(topic, _dump(msg))
    assert isinstance(out, topic.type)
    _assert_same(msg, to_builtins(out), topic.schema)   # every field, nested, as sent
    again = decode(topic, encode(out))      # what we send decodes to the same message
    assert again == out and encode(again) == encode(out)


@by_key
@settings(max_examples=2 * settings().max_examples, deadline=None)   # twice the profile's
@given(data=st.data())
def test_decode_returns_a_dict_or_raises_decode_error(topic, data):
    names = st.sampled_from(sorted(topic.schema["properties"])) | st.text(max_size=3)
    json_ish = st.recursive(ANY_VALUE, lambda c: st.lists(c, max_size=3)
                            | st.dictionaries(names, c, max_size=4), max_leaves=12)
    payload = data.draw(st.binary() | st.text() | json_ish.map(json.dumps)
                        | json_ish.map(lambda v: json.dumps(v).encode()))
    try:
        msg = decode(topic, payload)
    except DecodeError:
        return
    assert isinstance(msg, topic.type)


@by_key
@quick
@given(data=st.data())
def test_non_finite_top_level_number_is_rejected(topic, data):
    fields = _fields(topic, "number", "integer")
    msg = data.draw(from_schema(topic.schema))
    field = data.draw(st.sampled_from(fields))
    with pytest.raises(DecodeError):
        decode(topic, _with_token(msg, field, data.draw(st.sampled_from(NON_FINITE))))


@by_key
@quick
@given(data=st.data())
def test_missing_required_field_is_rejected(topic, data):
    msg = data.draw(from_schema(topic.schema))
    del msg[data.draw(st.sampled_from(topic.schema["required"]))]
    with pytest.raises(DecodeError):
        decode(topic, _dump(msg))


@by_key
@quick
@given(data=st.data())
def test_wrong_type_or_enum_value_is_rejected(topic, data):
    msg = data.draw(from_schema(topic.schema))
    field = data.draw(st.sampled_from(_fields(topic, "number", "integer", "string", "boolean")))
    schema = topic.schema["properties"][field]
    msg[field] = data.draw(ANY_VALUE.filter(lambda v: not _fits(v, schema)))
    with pytest.raises(DecodeError):
        decode(topic, _dump(msg))


@by_key
def test_oversized_and_deeply_nested_payloads_are_rejected(topic):
    padded = b" " * MAX_PAYLOAD_BYTES + encode(_state(1.0))  # valid JSON, too big
    for payload in (padded, padded.decode(), "[" * 100000, b"[" * 100000 + b"]" * 100000,
                    '{"t":' * 100000):
        with pytest.raises(DecodeError):
            decode(topic, payload)


_ROBOT = ('{"kind":"unicycle","k1":10,"k2":10,"yaw_mode":"eq4","inputs":{"v":[1.0,null]},'
          '"target_xy":[9,-6],"path_window":[0,15]')
_PLAN = ('{"t":1,"feasible":true,"checks":[],"virtual_robot":' + _ROBOT + '%s},'
         + ",".join(f'"{k}":{{"t":[],"u":[],"v":[]}}' for k in ("image_path", "robot_image_path"))
         + ',"reference":{"t":[],"x":[],"y":[],"z":[],"yaw":[]}}')
_BIG_INT = "1" + "0" * 400


@pytest.mark.parametrize("topic, payload", [
    (PLANNER_PLAN, _PLAN % ',"note":{"v":[1e999]}'),
    (PLANNER_PLAN, _PLAN % (',"note":' + _BIG_INT)),
    (SIM_STATE, encode(_state(1.0))[:-1].decode() + ',"extra":-1e999}'),
    (SIM_STATE, encode(_state(1.0))[:-1].decode() + f',"extra":[{_BIG_INT}]}}'),
], ids=["nested-unknown-field", "nested-huge-integer", "extra-field", "extra-huge-integer"])
def test_non_finite_number_anywhere_is_rejected(topic, payload):
    valid = payload.replace("1e999", "1.0").replace(_BIG_INT, "1")
    assert isinstance(decode(topic, valid), topic.type)  # the payload is otherwise valid
    with pytest.raises(DecodeError):
        msg = decode(topic, payload)
        raise AssertionError(f"decode accepted a non-finite number: {msg}")


def test_unknown_fields_are_ignored_but_known_ones_still_checked():
    base = encode(_state(1.0))[:-1].decode()
    assert decode(SIM_STATE, base + ',"extra":{"a":[1,2]}}') == _state(1.0)
    with pytest.raises(DecodeError, match="x"):
        decode(SIM_STATE, base.replace('"x":0.5', '"x":"a"') + ',"extra":1}')


def test_bus_drops_counts_and_keeps_working():
    bus = InprocBus("dec")
    got, invalid = [], []
    bus.subscribe(SIM_STATE, got.append, invalid.append)
    key = SIM_STATE.full_key("dec")
    state = to_builtins(_state(1.0))
    for payload in (b"{not json", _dump({**state, "x": "a"}),
                    _with_token(state, "x", "NaN"),
                    b" " * MAX_PAYLOAD_BYTES + encode(_state(1.5)),
                    encode(_state(2.0)), encode(_state(1.0)), encode(_state(3.0))):
        bus.publish_raw(key, payload)
    assert bus.spin() == 7
    assert got == [_state(2.0), _state(3.0)]
    assert dict(bus.drops.counts) == {SIM_STATE.key: 5} and len(invalid) == 5
    bus.publish(SIM_STATE, _state(4.0))
    bus.spin()
    assert got[-1] == _state(4.0) and bus.drops.total == 5


@pytest.mark.parametrize("topic, msg", [
    (SIM_STATE, {**to_builtins(_state(1.0)), "t": 10 ** 400}),
    (SIM_CAMERA, {"timestamp": {"sec": 10 ** 400, "nsec": 0}, "frame_id": "cam", "width": 1,
                  "height": 1, "encoding": "mono8", "step": 1, "data": "AA=="}),
], ids=["state-t", "camera-sec"])
def test_bus_survives_a_time_too_large_for_a_float(topic, msg):
    bus = InprocBus("big")
    got, invalid = [], []
    bus.subscribe(topic, got.append, invalid.append)
    bus.publish_raw(topic.full_key("big"), json.dumps(msg).encode())
    try:
        bus.spin()
    except Exception as exc:  # noqa: BLE001 - the point is that nothing escapes
        raise AssertionError(f"spin() raised {type(exc).__name__}: {exc}") from exc
    assert got == [] and len(invalid) == 1 and bus.drops.counts[topic.key] == 1


@quick
@given(st.lists(st.binary(max_size=64) | from_schema(SIM_STATE.schema).map(_dump)
                | st.floats(0, 10).map(lambda t: encode(_state(t))), max_size=12))
def test_bus_delivers_or_counts_every_payload(payloads):
    bus = InprocBus("prop")
    got, invalid = [], []
    bus.subscribe(SIM_STATE, got.append, invalid.append)
    for payload in payloads:
        bus.publish_raw(SIM_STATE.full_key("prop"), payload)
    assert bus.spin() == len(payloads)
    assert len(got) + bus.drops.total == len(payloads) and len(invalid) == bus.drops.total
    assert [m.t for m in got] == sorted(m.t for m in got)
