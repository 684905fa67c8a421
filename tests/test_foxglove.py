"""Foxglove: the pure conversion (services/foxglove/convert.py), the recording's Foxglove
channels checked against the official foxglove-sdk schemas, the PNG camera read back byte
for byte, the committed layout, and the live bridge seen by a WebSocket client during a
real-time flight."""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from foxglove import messages as fg

from conftest import FIXTURES, ROOT, flatnav_argv, unique_prefix
from foxglove_client import LiveClient
from flatnav.camera import body_rotation, camera_rotation
from flatnav.config import Config
from flatnav.messages import (CAMERA_IMAGE, COMPRESSED_IMAGE, MISSION_STATUS, PLANNER_PLAN,
                              SIM_CAMERA, SIM_STATE, VIEW_ANNOTATIONS, VIEW_CALIBRATION, VIEW_SCENE,
                              VIEW_TOPICS, VIEW_TRANSFORMS, VISION_TARGET, VISION_TRACK,
                              RawImage, VisionTarget, decode, encode, stamp)
from flatnav.state import VehicleState
from services.foxglove.convert import (MAX_PATH_POINTS, PATH_SAMPLE_S, FoxgloveView,
                                       body_quaternion, camera_quaternion, compress_image,
                                       restore_raw_image)
from services.foxglove.layout import layout
from services.foxglove.protobuf import message_class
from services.inproc import run_inproc
from services.mcap_log import read_log
from services.processes import free_port
from services.replay import replay
from services.scenarios import load_scenario

CFG = Config()
OFFICIAL = {cls.get_schema().name: cls.get_schema() for cls in (
    fg.FrameTransforms, fg.SceneUpdate, fg.ImageAnnotations, fg.CameraCalibration,
    fg.CompressedImage)}


def _matrix(q) -> np.ndarray:
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _parse(name: str, data: bytes):
    return message_class(name, OFFICIAL[name].data).FromString(data)


# -- the conversion ---------------------------------------------------------------------

@pytest.mark.parametrize("angles", [(0.0, 0.0, 0.0), (0.1, -0.2, 0.3), (-0.5, 0.4, 2.9),
                                    (0.0, 0.0, -3.1)])
def test_quaternions_are_the_rotations_of_eq1_and_the_camera_mount(angles):
    q = body_quaternion(*angles)
    assert math.isclose(sum(c * c for c in q), 1.0, abs_tol=1e-12)
    assert np.allclose(_matrix(q), body_rotation(*angles), atol=1e-12)
    for mount in ("nadir", "body"):
        cam = CFG.camera.__class__(mount=mount)
        assert np.allclose(_matrix(camera_quaternion(mount, *angles)),
                           camera_rotation(cam, *angles), atol=1e-12)


def _frame(t: float, w: int = 32, h: int = 24, seed: int = 0) -> RawImage:
    data = np.random.default_rng(seed).integers(0, 256, w * h, dtype=np.uint8).tobytes()
    return RawImage(timestamp=stamp(t), frame_id="camera", width=w, height=h,
                    encoding="mono8", step=w, data=data)


def test_a_frame_comes_back_from_its_png_byte_for_byte():
    frame = _frame(1.2345)
    png = compress_image(frame)
    assert png is not None
    parsed = _parse(COMPRESSED_IMAGE, png.encode())
    assert parsed.format == "png" and parsed.data[:4] == b"\x89PNG"
    back = restore_raw_image(parsed.timestamp.seconds, parsed.timestamp.nanos, parsed.frame_id,
                             parsed.data)
    assert encode(back) == encode(frame)


@pytest.mark.parametrize("bad", [
    dict(width=0, height=0, step=0, data=b""),          # an empty frame
    dict(encoding="rgb8"),                               # not mono8
    dict(step=33),                                       # a step that disagrees with the width
    dict(data=b"\x00" * 10),                             # data shorter than the size says
])
def test_a_frame_png_cannot_hold_as_it_is_is_left_as_sent(bad):
    import msgspec
    assert compress_image(msgspec.structs.replace(_frame(0.5), **bad)) is None


def test_restore_refuses_what_is_not_a_mono8_png():
    with pytest.raises(ValueError):
        restore_raw_image(0, 0, "camera", b"not a png")


def _state(t: float, x: float = 0.0, **kw) -> VehicleState:
    return VehicleState(t=t, x=x, y=0.0, z=15.0, vx=0.0, vy=0.0, vz=0.0, roll=0.0, pitch=0.0,
                        yaw=0.0, roll_rate=0.0, pitch_rate=0.0, yaw_rate=0.0, **kw)


def test_states_make_transforms_and_a_sampled_performed_path():
    view = FoxgloveView(CFG)
    tf, scenes = [], []
    for i in range(301):                       # 3 s at 100 Hz
        for key, msg, t in view.feed(SIM_STATE.key, _state(i * 0.01, x=i * 0.01)):
            (tf if key == VIEW_TRANSFORMS.key else scenes).append(msg)
    assert len(tf) == 301 and len(scenes) == 7   # a scene every 0.5 s, t = 0 to 3 s
    last = _parse("foxglove.SceneUpdate", scenes[-1].encode())
    performed = [p.x for p in next(e for e in last.entities if e.id == "performed").lines[0].points]
    steps = np.diff(performed)                   # x = t here: one sample per PATH_SAMPLE_S
    assert performed[0] == 0.0 and len(performed) in (30, 31)
    assert np.all(steps >= PATH_SAMPLE_S - 1e-9) and np.all(steps <= PATH_SAMPLE_S + 0.0101)


def test_a_state_that_is_not_finite_makes_nothing():
    assert FoxgloveView(CFG).feed(SIM_STATE.key, _state(0.1, x=float("nan"))) == []


@pytest.fixture(scope="module")
def paper_flight(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("paper")
    run_inproc(load_scenario("paper")[1], out, progress=False)
    return out / "flight.mcap"


def _flight_messages(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for key, payload, _, _ in read_log(path).records:
        k = key.split("/", 1)[1]
        if k in (PLANNER_PLAN.key, VISION_TARGET.key, VISION_TRACK.key, MISSION_STATUS.key):
            from flatnav.messages import BY_KEY
            out.setdefault(k, []).append(decode(BY_KEY[k], payload))
    return out


def test_annotations_draw_fig10_zone_detection_estimate_and_path(paper_flight):
    msgs = _flight_messages(paper_flight)
    plan = msgs[PLANNER_PLAN.key][0]
    tracks = msgs[VISION_TRACK.key]
    target = next(m for m in msgs[VISION_TARGET.key] if m.detected and m.t > plan.t + 1.0)
    view = FoxgloveView(CFG)
    view.feed(PLANNER_PLAN.key, plan)
    for k in [k for k in tracks if k.t < target.t][-2:]:
        view.feed(VISION_TRACK.key, k)
    out = dict((key, msg) for key, msg, _ in view.feed(VISION_TARGET.key, target))
    ann = _parse("foxglove.ImageAnnotations", out[VIEW_ANNOTATIONS.key].encode())
    colors = [(p.outline_color.r, p.outline_color.g, p.outline_color.b) for p in ann.points]
    assert colors == [(1, 0, 0), (0, 1, 0), (1, 1, 0), (1, 1, 0)]   # zone, detection, estimate, path
    zone, detection, estimate, path = ann.points
    us = [p.x for p in detection.points]
    assert math.isclose((min(us) + max(us)) / 2, target.u, abs_tol=1e-9)
    assert math.isclose(max(us) - min(us), math.sqrt(target.area), rel_tol=1e-9)
    zu = [p.x for p in zone.points]
    assert min(zu) <= target.u <= max(zu)      # the detection lies in the zone searched
    assert 2 <= len(path.points) <= MAX_PATH_POINTS
    assert ann.timestamp.seconds + ann.timestamp.nanos * 1e-9 == pytest.approx(target.t, abs=1e-9)
    cal = _parse("foxglove.CameraCalibration", out[VIEW_CALIBRATION.key].encode())
    assert list(cal.K) == [200.0, 0.0, 160.0, 0.0, 200.0, 120.0, 0.0, 0.0, 1.0]


def test_a_frame_before_any_track_has_no_zone_and_a_miss_no_detection():
    view = FoxgloveView(CFG)
    miss = VisionTarget(t=1.0, detected=False, u=None, v=None, area=None, est_u=None,
                        est_v=None, est_area=None)
    out = dict((key, msg) for key, msg, _ in view.feed(VISION_TARGET.key, miss))
    assert len(_parse("foxglove.ImageAnnotations", out[VIEW_ANNOTATIONS.key].encode()).points) == 0


# -- the recording ----------------------------------------------------------------------

def test_every_foxglove_message_recorded_parses_with_the_official_schema(paper_flight):
    from mcap.reader import make_reader

    seen = Counter()
    with open(paper_flight, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding != "protobuf":
                continue
            official = OFFICIAL[schema.name]
            assert schema.encoding == official.encoding and schema.data == official.data
            parsed = message_class(schema.name, official.data).FromString(message.data)
            assert parsed.SerializeToString() == message.data   # nothing it did not know
            seen[(channel.topic, schema.name)] += 1
            if schema.name == "foxglove.FrameTransforms":
                for tr in parsed.transforms:
                    r = tr.rotation
                    assert math.isclose(r.x**2 + r.y**2 + r.z**2 + r.w**2, 1.0, abs_tol=1e-9)
                    assert tr.parent_frame_id == "world" and tr.child_frame_id in ("drone", "estimate",
                                                                                   "camera")
    expected = {(t.full_key(), t.schema_name) for t in VIEW_TOPICS}
    expected.add((SIM_CAMERA.full_key(), COMPRESSED_IMAGE))
    assert set(seen) == expected
    answered = sum(1 for key, *_ in read_log(paper_flight).records
                   if key == VISION_TARGET.full_key())
    assert seen[(VIEW_ANNOTATIONS.full_key(), "foxglove.ImageAnnotations")] == answered
    assert seen[(VIEW_CALIBRATION.full_key(), "foxglove.CameraCalibration")] == answered
    assert seen[(SIM_CAMERA.full_key(), COMPRESSED_IMAGE)] >= answered > 300
    assert seen[(VIEW_SCENE.full_key(), "foxglove.SceneUpdate")] >= 40


def test_vision_replays_from_the_png_frames(paper_flight):
    result = replay(paper_flight, "vision")
    assert result.ok and result.inputs > 300, result


def test_the_camera_is_stored_as_png_at_about_half_the_json_size(paper_flight):
    from mcap.reader import make_reader

    png = json_b64 = 0
    with open(paper_flight, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(
                topics=[SIM_CAMERA.full_key()]):
            assert schema.name == COMPRESSED_IMAGE
            png += len(message.data)
    for key, payload, _, _ in read_log(paper_flight).records:
        if key == SIM_CAMERA.full_key():
            json_b64 += len(payload)
    assert png < 0.6 * json_b64, (png, json_b64)


def test_the_committed_layout_is_the_generated_one():
    committed = (ROOT / "docs" / "foxglove" / "flatnav-layout.json").read_text()
    assert committed == layout().to_json() + "\n", \
        "regenerate: python -m services.foxglove.layout > docs/foxglove/flatnav-layout.json"
    topics = json.dumps(json.loads(committed))
    for key in (SIM_CAMERA.full_key(), VIEW_ANNOTATIONS.full_key(), VIEW_SCENE.full_key(),
                VIEW_CALIBRATION.full_key()):
        assert key in topics


# -- the live bridge --------------------------------------------------------------------

@pytest.mark.integration
@pytest.mark.timeout(240)
def test_a_websocket_client_watches_a_realtime_flight_without_changing_it(tmp_path, spawn):
    import subprocess

    from services.processes import clean_env

    port, prefix = free_port(), unique_prefix()
    env = clean_env(__import__("os").environ)
    env["FLATNAV_PREFIX"] = prefix
    client = LiveClient(port)
    client.start()
    proc = spawn(flatnav_argv("run", "--realtime", "--live", str(port), "--scenario",
                              str(FIXTURES / "short.toml"), "--out", str(tmp_path),
                              "--no-report", "--quiet"), env, stdout=subprocess.PIPE,
                 stderr=subprocess.STDOUT, text=True)
    output, _ = proc.communicate(timeout=200)
    client.join(timeout=30)
    assert proc.returncode == 0, output
    assert client.error is None and client.closed_at is not None, client.error
    # the viewer saw the whole flight: the camera from its start to its end, and the
    # server closed only once the flight was over
    spans = {topic: (round(t[0] - client.closed_at, 2), round(t[-1] - client.closed_at, 2),
                     len(t)) for topic, t in client.arrivals.items()}
    seen = (f"per topic, first and last arrival (s before the close) and count: {spans}; "
            f"the server's statuses: {client.statuses}")
    tf, camera = (client.arrivals.get(t.full_key(prefix), [0.0]) for t in (VIEW_TRANSFORMS,
                                                                           SIM_CAMERA))
    assert camera[-1] - camera[0] >= 14.0 and abs(camera[0] - tf[0]) < 1.0, seen
    advertised = {c["topic"]: c["schemaName"] for c in client.channels.values()}
    assert advertised == {**{t.full_key(prefix): t.schema_name for t in VIEW_TOPICS},
                          SIM_CAMERA.full_key(prefix): COMPRESSED_IMAGE,
                          CAMERA_IMAGE.full_key(prefix): COMPRESSED_IMAGE}   # made at start
    refused = [st for st in client.statuses if "channel" in st["message"].lower()]
    assert refused == [], refused   # no subscription refused
    assert all(c["encoding"] == "protobuf" for c in client.channels.values())

    def rate(topic) -> float:
        times = client.arrivals.get(topic.full_key(prefix), [])
        return (len(times) - 1) / (times[-1] - times[0]) if len(times) > 2 else 0.0

    # nominal 100 Hz (the control rate), 15 Hz (the camera), 2 Hz (the scene); a loaded
    # machine may deliver in bursts, so the bounds are loose
    rates = {t.key: rate(t) for t in (VIEW_TRANSFORMS, SIM_CAMERA, VIEW_SCENE, VIEW_ANNOTATIONS)}
    print("rates seen by the client (Hz):", rates)
    assert rates["view/tf"] > 50 and 7 < rates["sim/camera"] < 25 and rates["view/scene"] > 1
    assert rates["view/annotations"] > 7
    pose = _parse("foxglove.FrameTransforms", client.payloads[VIEW_TRANSFORMS.full_key(prefix)])
    assert {t.child_frame_id for t in pose.transforms} == {"drone", "camera"}
    frame = _parse(COMPRESSED_IMAGE, client.payloads[SIM_CAMERA.full_key(prefix)])
    assert restore_raw_image(0, 0, "camera", frame.data).width == CFG.camera.width
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    # the quiet real-time bounds of tests/test_kill_matrix.py: as without a viewer
    assert metrics["phase"] == "done" and metrics["rms_xy_m"] <= 0.01 \
        and metrics["max_xy_m"] <= 0.02, metrics
    log = (tmp_path / "foxglove.log").read_text()
    assert "camera frames sent" in log and "Traceback" not in log


def test_a_valid_estimate_is_a_frame_beside_the_truth_and_an_invalid_one_is_not():
    from flatnav.messages import STATE_ESTIMATE, StateEstimate

    s = _state(2.0, x=1.5)
    e = StateEstimate(s.t, *s.values(), std=[0.1] * 12, force=[0.0] * 3, force_std=[0.0] * 3,
                      force_rate=[0.0] * 3, valid=True)
    view = FoxgloveView(CFG)
    (key, msg, t), = view.feed(STATE_ESTIMATE.key, e)
    tr = _parse("foxglove.FrameTransforms", msg.encode()).transforms
    assert key == VIEW_TRANSFORMS.key and t == 2.0
    assert [(x.child_frame_id, x.translation.x) for x in tr] == [("estimate", 1.5)]
    import msgspec
    assert view.feed(STATE_ESTIMATE.key, msgspec.structs.replace(e, valid=False)) == []
