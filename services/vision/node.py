"""vision service: frames in, ``vision/target`` out (paper section 5, flatnav.vision_pipeline).

The altitude that sizes the opening and the area criterion comes from
``sim/altimeter``, sampled with each frame (the mission altitude until one
arrives).
"""

from __future__ import annotations

import numpy as np

from flatnav.config import Config
from flatnav.messages import SIM_ALTIMETER, SIM_CAMERA, VISION_TARGET, Altimeter, RawImage
from flatnav.vision_pipeline import VisionPipeline
from services.bus import Bus


def frame_from_message(msg: RawImage) -> np.ndarray:
    """The mono8 image of a RawImage message; an empty array when it is not one."""
    w, h = msg.width, msg.height
    if msg.encoding != "mono8" or w <= 0 or h <= 0 or msg.step != w or len(msg.data) != w * h:
        return np.zeros((0, 0), np.uint8)
    return np.frombuffer(msg.data, np.uint8).reshape(h, w)


class VisionNode:
    def __init__(self, cfg: Config, bus: Bus):
        self.cfg, self.bus = cfg, bus
        self.pipeline = VisionPipeline(cfg.vision, cfg.camera, cfg.target)
        self.altitude = cfg.mission.altitude_m
        bus.subscribe(SIM_ALTIMETER, self.on_altimeter)
        bus.subscribe(SIM_CAMERA, self.on_camera)

    def on_altimeter(self, msg: Altimeter) -> None:
        self.altitude = msg.z

    def on_camera(self, msg: RawImage) -> None:
        out = self.pipeline.process(frame_from_message(msg), msg.time_s(), self.altitude)
        if out is not None:
            self.bus.publish(VISION_TARGET, out)
