"""The flight as Foxglove sees it: the project's messages as official foxglove-sdk messages.

One pure module (no clock, no I/O): the recording (services/mcap_log.py) writes what
:class:`FoxgloveView` returns beside the flight's own topics, and the live bridge
(services/foxglove/driver.py) serves the same messages over the Foxglove WebSocket
protocol, so one layout (docs/foxglove/) shows a recording and a live flight.

- ``sim/state`` -> ``view/tf`` (``foxglove.FrameTransforms``): world -> drone, the
  attitude of eq. 1 (R = Rz(psi) Ry(theta) Rx(phi)), and world -> camera, the mount of
  flatnav/camera.py; ``state/estimate`` -> world -> estimate (the estimator's pose, while
  valid), so the 3-D view shows the estimate beside the truth. The camera frame (x_c = u, y_c = v, z_c the optical axis) is already
  Foxglove's optical frame, so the image projects into the 3-D scene as it should.
- ``planner/plan``, the target's config and the performed path -> ``view/scene``
  (``foxglove.SceneUpdate``): the target (a dark box of the robot's size), the reference
  x_d, y_d, z_d and the path flown, sampled every ``PATH_SAMPLE_S`` and sent every
  ``SCENE_PERIOD_S`` (sim time), and a box for the drone.
- ``vision/target`` (+ the ``vision/track`` before it and the plan) ->
  ``view/annotations`` (``foxglove.ImageAnnotations``) on the frame's own timestamp, drawn
  like the paper's Fig. 10: the zone of interest the tracker searched (red), the detection
  (green), the Kalman estimate (yellow square), the desired image path (yellow curve).
- a ``foxglove.RawImage`` (mono8) -> ``foxglove.CompressedImage``, PNG: lossless, so a
  replay of vision sees the same pixels (:func:`restore_raw_image` gives the RawImage back,
  byte for byte once encoded), at half the size of the base64 JSON.
- the intrinsics of eq. 5 -> ``view/calibration`` with every frame.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from foxglove import messages as fg

from flatnav.config import Config
from flatnav.messages import (MISSION_STATUS, PLANNER_PLAN, SIM_STATE, STATE_ESTIMATE,
                              VIEW_ANNOTATIONS,
                              VIEW_CALIBRATION, VIEW_SCENE, VIEW_TRANSFORMS, VISION_TARGET,
                              VISION_TRACK, RawImage, Time, VisionTarget, VisionTrack, stamp)
from flatnav.state import VehicleState
from flatnav.track_zone import zone

WORLD, DRONE, CAMERA, ESTIMATE = "world", "drone", "camera", "estimate"   # frame ids
PATH_SAMPLE_S = 0.1          # the performed path keeps one position per this much sim time
SCENE_PERIOD_S = 0.5         # the scene (with the performed path) goes out this often
MAX_PATH_POINTS = 300        # reference and image paths are thinned to at most this many
ESTIMATE_HALF_PX = 3.0       # the yellow square of the Kalman estimate (Fig. 10)
DRONE_SIZE_M = (0.35, 0.35, 0.1)   # a box of the Phantom's size for the 3-D view
TARGET_HEIGHT_M = 0.05

RED, GREEN, YELLOW = (fg.Color(r=1.0, g=0.0, b=0.0, a=1.0), fg.Color(r=0.0, g=1.0, b=0.0, a=1.0),
                      fg.Color(r=1.0, g=1.0, b=0.0, a=1.0))
DARK, BLUE, ORANGE = (fg.Color(r=0.05, g=0.05, b=0.05, a=1.0),
                      fg.Color(r=0.2, g=0.5, b=1.0, a=1.0), fg.Color(r=1.0, g=0.55, b=0.0, a=1.0))
WHITE = fg.Color(r=1.0, g=1.0, b=1.0, a=1.0)


# -- geometry ---------------------------------------------------------------------------

def quat_mul(a: tuple, b: tuple) -> tuple[float, float, float, float]:
    """Hamilton product of (x, y, z, w) quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def _axis_quat(axis: int, angle: float) -> tuple[float, float, float, float]:
    q = [0.0, 0.0, 0.0, math.cos(angle / 2)]
    q[axis] = math.sin(angle / 2)
    return tuple(q)


def body_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """World-from-body Rz(psi) Ry(theta) Rx(phi) of eq. 1 as (x, y, z, w)."""
    return quat_mul(quat_mul(_axis_quat(2, yaw), _axis_quat(1, pitch)), _axis_quat(0, roll))


# body -> camera: flatnav/camera.py's R_BODY_CAMERA = diag(1, -1, -1), half a turn about x
BODY_CAMERA_QUAT = (1.0, 0.0, 0.0, 0.0)


def camera_quaternion(mount: str, roll: float, pitch: float, yaw: float
                      ) -> tuple[float, float, float, float]:
    """World-from-camera rotation of flatnav.camera.camera_rotation, as (x, y, z, w)."""
    carrier = body_quaternion(roll, pitch, yaw) if mount == "body" else _axis_quat(2, yaw)
    return quat_mul(carrier, BODY_CAMERA_QUAT)


def _ts(t: float) -> fg.Timestamp:
    s: Time = stamp(t)
    return fg.Timestamp(s.sec, s.nsec)


def _quat(q) -> fg.Quaternion:
    return fg.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])


def _pose(x: float, y: float, z: float, q=(0.0, 0.0, 0.0, 1.0)) -> fg.Pose:
    return fg.Pose(position=fg.Vector3(x=x, y=y, z=z), orientation=_quat(q))


def thin(n: int, most: int = MAX_PATH_POINTS) -> list[int]:
    """Indices of at most ``most`` samples of ``n``, first and last kept."""
    if n <= most:
        return list(range(n))
    return sorted({int(round(i)) for i in np.linspace(0, n - 1, most)})


def _finite_points(*series) -> list[tuple[float, ...]]:
    """The samples where every series is finite, thinned to ``MAX_PATH_POINTS``."""
    points = [p for p in zip(*series) if all(c is not None and math.isfinite(c) for c in p)]
    return [points[i] for i in thin(len(points))]


# -- images -----------------------------------------------------------------------------

def compress_image(img: RawImage) -> fg.CompressedImage | None:
    """The frame as PNG (lossless); None for a frame PNG cannot hold as it is (not mono8,
    empty, or a size that disagrees with its data): the recording keeps those as sent."""
    if (img.encoding != "mono8" or img.width <= 0 or img.height <= 0 or img.step != img.width
            or len(img.data) != img.width * img.height):
        return None
    pixels = np.frombuffer(img.data, np.uint8).reshape(img.height, img.width)
    ok, png = cv2.imencode(".png", pixels)
    if not ok:
        return None
    return fg.CompressedImage(timestamp=fg.Timestamp(img.timestamp.sec, img.timestamp.nsec),
                              frame_id=img.frame_id, data=png.tobytes(), format="png")


def restore_raw_image(sec: int, nsec: int, frame_id: str, png: bytes) -> RawImage:
    """The RawImage that :func:`compress_image` compressed (ValueError if ``png`` is not a
    mono8 PNG)."""
    pixels = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    if pixels is None or pixels.ndim != 2 or pixels.dtype != np.uint8:
        raise ValueError("not a mono8 PNG")
    h, w = pixels.shape
    return RawImage(timestamp=Time(sec, nsec), frame_id=frame_id, width=w, height=h,
                    encoding="mono8", step=w, data=pixels.tobytes())


# -- the view ---------------------------------------------------------------------------

class FoxgloveView:
    """Feed it the flight's messages in order (:meth:`feed`); it returns the Foxglove
    messages they make, as (view key, message, sim time) tuples."""

    def __init__(self, cfg: Config):
        self._cfg = cfg
        self._reference: list[tuple[float, float, float]] | None = None   # of the plan
        self._image_path: list[fg.Point2] = []
        self._phase = "climb"
        self._tracks: list[VisionTrack] = []      # the latest two (the one before a frame)
        self._path: list[tuple[float, float, float]] = []
        self._next_sample_t = -math.inf
        self._next_scene_t = -math.inf

    def feed(self, key: str, msg) -> list[tuple[str, object, float]]:
        """``key``: the topic key after the prefix (``sim/state``)."""
        if key == SIM_STATE.key:
            return self._on_state(msg)
        if key == STATE_ESTIMATE.key:
            return self._on_estimate(msg)
        if key == VISION_TARGET.key:
            return self._on_target(msg)
        if key == VISION_TRACK.key:
            self._tracks = (self._tracks + [msg])[-2:]
        elif key == PLANNER_PLAN.key:
            ref, path = msg.reference, msg.image_path
            self._reference = _finite_points(ref.x, ref.y, ref.z)
            self._image_path = [fg.Point2(x=u, y=v) for u, v in _finite_points(path.u, path.v)]
            return [(VIEW_SCENE.key, self._scene(msg.t), msg.t)]
        elif key == MISSION_STATUS.key:
            self._phase = msg.phase
        return []

    # -- pose and scene ------------------------------------------------------------------
    def _on_state(self, s: VehicleState) -> list[tuple[str, object, float]]:
        if not s.is_finite():
            return []
        t = s.t
        drone = fg.FrameTransform(timestamp=_ts(t), parent_frame_id=WORLD, child_frame_id=DRONE,
                                  translation=fg.Vector3(x=s.x, y=s.y, z=s.z),
                                  rotation=_quat(body_quaternion(s.roll, s.pitch, s.yaw)))
        camera = fg.FrameTransform(
            timestamp=_ts(t), parent_frame_id=WORLD, child_frame_id=CAMERA,
            translation=fg.Vector3(x=s.x, y=s.y, z=s.z),
            rotation=_quat(camera_quaternion(self._cfg.camera.mount, s.roll, s.pitch, s.yaw)))
        out = [(VIEW_TRANSFORMS.key, fg.FrameTransforms(transforms=[drone, camera]), t)]
        if t >= self._next_sample_t:
            self._path.append((s.x, s.y, s.z))
            self._next_sample_t = t + PATH_SAMPLE_S
        if t >= self._next_scene_t:
            out.append((VIEW_SCENE.key, self._scene(t), t))
            self._next_scene_t = t + SCENE_PERIOD_S
        return out

    def _on_estimate(self, e) -> list[tuple[str, object, float]]:
        s = e.state()
        if not (e.valid and s.is_finite()):
            return []
        pose = fg.FrameTransform(timestamp=_ts(s.t), parent_frame_id=WORLD,
                                 child_frame_id=ESTIMATE,
                                 translation=fg.Vector3(x=s.x, y=s.y, z=s.z),
                                 rotation=_quat(body_quaternion(s.roll, s.pitch, s.yaw)))
        return [(VIEW_TRANSFORMS.key, fg.FrameTransforms(transforms=[pose]), s.t)]

    def _scene(self, t: float) -> fg.SceneUpdate:
        tc = self._cfg.target
        entities = [
            fg.SceneEntity(timestamp=_ts(t), frame_id=WORLD, id="target", cubes=[fg.CubePrimitive(
                pose=_pose(tc.xy[0], tc.xy[1], TARGET_HEIGHT_M / 2, _axis_quat(2, tc.yaw)),
                size=fg.Vector3(x=tc.length_m, y=tc.width_m, z=TARGET_HEIGHT_M), color=DARK)]),
            fg.SceneEntity(timestamp=_ts(t), frame_id=DRONE, id="drone", frame_locked=True,
                           cubes=[fg.CubePrimitive(pose=_pose(0.0, 0.0, 0.0),
                                                   size=fg.Vector3(x=DRONE_SIZE_M[0],
                                                                   y=DRONE_SIZE_M[1],
                                                                   z=DRONE_SIZE_M[2]),
                                                   color=WHITE)]),
            self._line("performed", t, self._path, ORANGE),
        ]
        if self._reference is not None:
            entities.append(self._line("reference", t, self._reference, BLUE))
        return fg.SceneUpdate(entities=entities)

    @staticmethod
    def _line(name: str, t: float, points, color) -> fg.SceneEntity:
        return fg.SceneEntity(timestamp=_ts(t), frame_id=WORLD, id=name, lines=[fg.LinePrimitive(
            type=fg.LinePrimitiveLineType.LineStrip, pose=_pose(0.0, 0.0, 0.0), thickness=2.0,
            scale_invariant=True, points=[fg.Point3(x=x, y=y, z=z) for x, y, z in points],
            color=color)])

    # -- the camera's annotations --------------------------------------------------------
    def _on_target(self, m: VisionTarget) -> list[tuple[str, object, float]]:
        ts = _ts(m.t)
        boxes = []
        roi = zone_of_interest(self._cfg, self._tracks, m.t)
        if roi is not None:
            boxes.append(_box(ts, roi.u, roi.v, roi.half_u, roi.half_v, RED))
        if m.detected and m.u is not None and m.area is not None and m.area >= 0:
            half = math.sqrt(m.area) / 2
            boxes.append(_box(ts, m.u, m.v, half, half, GREEN))
        if m.est_u is not None and m.est_v is not None:
            boxes.append(_box(ts, m.est_u, m.est_v, ESTIMATE_HALF_PX, ESTIMATE_HALF_PX, YELLOW))
        if self._image_path:
            boxes.append(fg.PointsAnnotation(timestamp=ts, type=fg.PointsAnnotationType.LineStrip,
                                             outline_color=YELLOW, thickness=1.0,
                                             points=self._image_path))
        label = fg.TextAnnotation(timestamp=ts, position=fg.Point2(x=4.0, y=14.0),
                                  text=f"{self._phase}  t = {m.t:.2f} s", font_size=12.0,
                                  text_color=WHITE, background_color=fg.Color(a=0.5))
        calibration = self.calibration(m.t)
        return [(VIEW_ANNOTATIONS.key, fg.ImageAnnotations(timestamp=ts, points=boxes,
                                                           texts=[label]), m.t),
                (VIEW_CALIBRATION.key, calibration, m.t)]

    def calibration(self, t: float) -> fg.CameraCalibration:
        c = self._cfg.camera
        f = c.focal_px
        return fg.CameraCalibration(
            timestamp=_ts(t), frame_id=CAMERA, width=c.width, height=c.height,
            distortion_model="plumb_bob", D=[0.0] * 5, K=[f, 0.0, c.cu, 0.0, f, c.cv, 0.0, 0.0, 1.0],
            R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            P=[f, 0.0, c.cu, 0.0, 0.0, f, c.cv, 0.0, 0.0, 0.0, 1.0, 0.0])


def zone_of_interest(cfg: Config, tracks, t: float):
    """The zone the tracker searched for the frame at ``t``: its state after the frame before
    (the latest of ``tracks``, ``vision/track`` messages in time order, older than ``t``),
    predicted to ``t``; None while it searched the whole frame (Fig. 10's red box)."""
    before = [k for k in tracks if k.t < t]
    if not before or before[-1].x is None:
        return None
    b = before[-1]
    return zone(cfg.vision, cfg.target, np.array(b.x, float).reshape(6, 1),
                np.array(b.p, float), t - b.t)


def _box(ts, u: float, v: float, half_u: float, half_v: float, color) -> fg.PointsAnnotation:
    corners = [(u - half_u, v - half_v), (u + half_u, v - half_v), (u + half_u, v + half_v),
               (u - half_u, v + half_v)]
    return fg.PointsAnnotation(timestamp=ts, type=fg.PointsAnnotationType.LineLoop,
                               outline_color=color, thickness=1.5,
                               points=[fg.Point2(x=a, y=b) for a, b in corners])


VIEW_INPUTS = (SIM_STATE, STATE_ESTIMATE, VISION_TARGET, VISION_TRACK, PLANNER_PLAN,
               MISSION_STATUS)
"""The topics the view is made from (the live bridge subscribes to these and the camera)."""
