"""vision service: frames in, ``vision/target`` out (paper section 5, flatnav.vision_pipeline).

The frames come from ``image``: the renderer's ``sim/camera``, or the camera service's
``camera/image`` (the radio endpoint). The altitude that sizes the opening and the area
criterion comes from ``sim/altimeter``, sampled with each frame (the mission altitude until
one arrives). After each frame the tracker's checkpoint goes out on ``vision/track``: a
restarted vision is built from the latest one and catches up with the latest frame it had
not seen, so the Kalman filter goes on as if nothing had happened."""

from __future__ import annotations

import numpy as np

from flatnav.config import Config
from flatnav.messages import (CAMERA_IMAGE, SIM_ALTIMETER, SIM_CAMERA, VISION_TARGET,
                              VISION_TRACK, Altimeter, RawImage, VisionTrack)
from flatnav.vision_pipeline import VisionPipeline
from services.bus import Bus

# A checkpoint older than this at the first frame after a restart is stale (real time: the
# frames went on meanwhile): a fresh track, since the zone of interest around a long
# prediction can miss the target where a whole-frame search finds it.
STALE_TRACK_FRAMES = 2


def frame_from_message(msg: RawImage) -> np.ndarray:
    """The mono8 image of a RawImage message; an empty array when it is not one."""
    w, h = msg.width, msg.height
    if msg.encoding != "mono8" or w <= 0 or h <= 0 or msg.step != w or len(msg.data) != w * h:
        return np.zeros((0, 0), np.uint8)
    return np.frombuffer(msg.data, np.uint8).reshape(h, w)


IMAGE_TOPICS = {t.key: t for t in (SIM_CAMERA, CAMERA_IMAGE)}


class VisionNode:
    def __init__(self, cfg: Config, bus: Bus, restore: VisionTrack | None = None,
                 image: str = SIM_CAMERA.key):
        if image not in IMAGE_TOPICS:
            raise ValueError(f"vision image {image!r} is not one of {sorted(IMAGE_TOPICS)}")
        self.cfg, self.bus = cfg, bus
        self.pipeline = VisionPipeline(cfg.vision, cfg.camera, cfg.target)
        self.altitude = cfg.mission.altitude_m
        self.last_frame_t: float | None = None
        self._last_target = None
        self._restored: float | None = None   # the checkpoint's time, until the next frame
        if restore is not None:
            self._restored = restore.t
            self.pipeline.tracker.restore(restore.t, restore.x, restore.p, restore.t_measured,
                                          restore.gated_total)
            self.pipeline.camera_fixed = list(restore.camera_fixed)
            self.last_frame_t = restore.t
        bus.subscribe(SIM_ALTIMETER, self.on_altimeter)
        bus.subscribe(IMAGE_TOPICS[image], self.on_camera)

    def on_altimeter(self, msg: Altimeter) -> None:
        self.altitude = msg.z

    def on_camera(self, msg: RawImage) -> None:
        t = msg.time_s()
        if self._restored is not None:
            if t - self._restored > STALE_TRACK_FRAMES / self.cfg.camera.rate_hz:
                fixed = self.pipeline.camera_fixed   # a fresh track, the same camera
                self.pipeline = VisionPipeline(self.cfg.vision, self.cfg.camera, self.cfg.target)
                self.pipeline.camera_fixed = fixed
            self._restored = None
        if t == self.last_frame_t and self._last_target is not None:
            self.bus.publish(VISION_TARGET, self._last_target)   # sent again: its target was lost
            return
        out = self.pipeline.process(frame_from_message(msg), t, self.altitude)
        if out is not None:
            self.bus.publish(VISION_TARGET, out)
            self.last_frame_t, self._last_target = t, out
            t_step, x, p, t_measured, gated = self.pipeline.tracker.checkpoint()
            self.bus.publish(VISION_TRACK, VisionTrack(
                t=t, x=x, p=p, t_measured=t_measured, gated_total=gated,
                camera_fixed=list(self.pipeline.camera_fixed)))

    def catch_up(self, latest: dict) -> None:
        """After a restore: the latest frame (and its altitude) if the dead node had not
        handled it; in lockstep the sim is waiting for its target."""
        frame, alt = latest.get(SIM_CAMERA.key), latest.get(SIM_ALTIMETER.key)
        if frame is None or (self.last_frame_t is not None and frame.time_s() <= self.last_frame_t):
            return
        if alt is not None and alt.t == frame.time_s():
            self.on_altimeter(alt)
        self.on_camera(frame)
