"""The camera's args (services/dataflow.yml)."""

from __future__ import annotations

from typing import Annotated

import msgspec

from services.args import NodeArgs


class CameraArgs(NodeArgs, frozen=True):
    source: Annotated[str, msgspec.Meta(
        description="the video source: a device index, a file or a stream URL")] = ""
