"""The live view: the flight, as it flies, on a Foxglove WebSocket (``flatnav run --live``).

Subscribes to the topics the view is made from (services/foxglove/convert.py) and the
camera, converts them with the same :class:`FoxgloveView` the recording uses, and logs
them through foxglove-sdk's WebSocket server (``--host``, loopback by default, and
``--port``, 8765). Open Foxglove at ``ws://localhost:8765`` with the layout of
docs/foxglove/.

It only reads: no node waits for it (batched delivery, not a lockstep member), and it
never holds a frame back. Two places drop, and the first is counted:

- here: the camera is latest-wins. A batch of deliveries keeps only its newest frame;
  the frames it replaced are counted (``dropped_frames``, logged every
  ``STATUS_EVERY_S`` and at the end, and shown to the viewer as a server status);
- in foxglove-sdk: a viewer that reads slower than the flight loses its oldest
  messages beyond ``BACKLOG_MESSAGES`` per client (the SDK's policy; it does not
  count them).

Log times are sim times (ns), as in the recording.

Every channel (the views and both cameras) is made before the server starts, so none is
added while a viewer connects: once, in a fresh-clone CI run, a viewer that connected as the
flight's first state came in was refused its subscription to the first channel made then
("Unknown channel ID: 1") and never saw the drone's pose (not reproduced in 250 trials of
the same timing; a race of the server's advertisement against the connection).
"""

from __future__ import annotations

import logging

import foxglove
import foxglove.channels
from foxglove.websocket import StatusLevel

from flatnav.messages import (CAMERA_IMAGE, COMPRESSED_IMAGE, SIM_CAMERA, VIEW_TOPICS,
                              RawImage)
from services.foxglove.convert import VIEW_INPUTS, FoxgloveView, compress_image

log = logging.getLogger("flatnav.foxglove")

BACKLOG_MESSAGES = 256    # per viewer: the SDK drops the oldest beyond this
STATUS_EVERY_S = 5.0      # wall seconds between reports of the dropped frames
CAMERA_TOPICS = (SIM_CAMERA, CAMERA_IMAGE)   # the sim's, a real capture's


def _ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


def _typed_channel(schema_name: str, key: str, context):
    """foxglove-sdk's channel for a ``foxglove.<Type>`` schema: ``<Type>Channel``."""
    return getattr(foxglove.channels, schema_name.split(".", 1)[1] + "Channel")(key,
                                                                               context=context)


class FoxgloveDriver:
    def __init__(self, ctx, bus, node=None):
        self.prefix = bus.prefix
        self.view = FoxgloveView(ctx.cfg)
        self.context = foxglove.Context()
        self._channels: dict[str, object] = {
            f"{self.prefix}/{t.key}": _typed_channel(t.schema_name, f"{self.prefix}/{t.key}",
                                                     self.context) for t in VIEW_TOPICS}
        for topic in CAMERA_TOPICS:
            key = topic.full_key(self.prefix)
            self._channels[key] = _typed_channel(COMPRESSED_IMAGE, key, self.context)
        self.server = foxglove.start_server(name=f"flatnav {bus.prefix}", host=ctx.args["host"],
                                            port=ctx.args["port"], context=self.context,
                                            message_backlog_size=BACKLOG_MESSAGES)
        log.info("Foxglove live view on ws://%s:%d", ctx.args["host"], self.server.port)
        self._frames: dict[str, RawImage] = {}      # per camera topic: the newest, not yet sent
        self.frames_sent = 0
        self.dropped_frames = 0
        self._reported_drops = 0
        self._next_status = 0.0
        for topic in VIEW_INPUTS:
            bus.subscribe(topic, lambda msg, key=topic.key: self._log_all(self.view.feed(key, msg)))
        for topic in CAMERA_TOPICS:
            bus.subscribe(topic, lambda msg, key=topic.full_key(bus.prefix): self._on_frame(key, msg))

    @property
    def port(self) -> int:
        return self.server.port

    def _log_all(self, out) -> None:
        for view_key, msg, t in out:
            self._channels[f"{self.prefix}/{view_key}"].log(msg, log_time=_ns(t))

    def _on_frame(self, key: str, frame: RawImage) -> None:
        if key in self._frames:
            self.dropped_frames += 1
        self._frames[key] = frame

    def _send_frames(self) -> None:
        for key, frame in self._frames.items():
            png = compress_image(frame)
            if png is not None:
                self._channels[key].log(png, log_time=_ns(frame.time_s()))
                self.frames_sent += 1
        self._frames.clear()

    def poll(self, now: float) -> float | None:
        self._send_frames()   # the newest frame of the batch just delivered
        if now >= self._next_status and self.dropped_frames != self._reported_drops:
            self._reported_drops = self.dropped_frames
            log.info("%d camera frames sent, %d dropped (the bridge was behind)",
                     self.frames_sent, self.dropped_frames)
            self.server.publish_status(f"camera: {self.dropped_frames} frames dropped by the "
                                       f"bridge", StatusLevel.Warning, "flatnav-drops")
            self._next_status = now + STATUS_EVERY_S
        return None

    def finish(self) -> None:
        self._send_frames()
        log.info("stopped: %d camera frames sent, %d dropped", self.frames_sent,
                 self.dropped_frames)
        self.server.stop()
