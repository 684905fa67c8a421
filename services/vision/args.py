"""Vision's args (services/dataflow.yml)."""

from __future__ import annotations

from typing import Annotated

import msgspec

from services.args import NodeArgs


class VisionArgs(NodeArgs, frozen=True):
    image: Annotated[str, msgspec.Meta(
        description="the frames' topic: the renderer's sim/camera or the camera service's "
                    "camera/image")] = "sim/camera"
