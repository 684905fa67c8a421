"""camera service: a real video source on ``camera/image``, for the radio
endpoint (vision reads ``camera/image`` there instead of the renderer's ``sim/camera``).

``--source``: a device index, a video file or a stream URL (OpenCV ``VideoCapture``).
Each frame is converted to mono8 at ``camera.width`` x ``camera.height`` and published as a
``foxglove.RawImage`` stamped with its capture time, in seconds from the first frame (the
flight's time base on the radio endpoint, which the estimator's clock starts from:
services/estimator/node.py): for a file, the file's own timing (``CAP_PROP_POS_MSEC``),
paced at that timing, every frame once and in order; for a device or a stream, the
monotonic clock when it was read. That t = 0, on this host's CLOCK_MONOTONIC with the
boot it belongs to, goes out once on the latched ``camera/time_base`` (the estimator's
clock on the same host). A live source that runs ahead of
the service (vision or the bus slower than the camera) has its late frames grabbed and
dropped, and counted, rather than queued. A device or stream that stops delivering is
reopened with exponential back-off (``BACKOFF_MIN_S`` to ``BACKOFF_MAX_S``); the end of a
file ends the service (``done``: it exits 0, and the radio endpoint's flight ends with
it). An unopenable source at start: exit 2, one line (services/camera/__main__.py).
"""

from __future__ import annotations

import logging
import time

import cv2

from flatnav.messages import CAMERA_IMAGE, CAMERA_TIME_BASE, CameraTimeBase, RawImage
from services.camera.capture import SourceError, is_file, open_source, to_mono8
from services.host_clock import boot_id

log = logging.getLogger("flatnav.camera")
BACKOFF_MIN_S, BACKOFF_MAX_S = 0.1, 5.0
DEFAULT_FPS = 30.0
BUFFERED_S = 0.25   # a grab back in under this fraction of a period: a buffered, stale frame


class CameraDriver:
    def __init__(self, ctx, bus, node=None):
        self.bus, self.cam = bus, ctx.cfg.camera
        self.source = ctx.args["source"]
        self.file = is_file(self.source)
        self.cap = open_source(self.source)
        fps = self.cap.get(cv2.CAP_PROP_FPS)
        self.period = 1.0 / (fps if fps and fps > 0 else DEFAULT_FPS)
        self.published = self.dropped = self.reopens = 0
        self.done = False
        self._t0_wall: float | None = None
        self._due = 0.0   # a file: when its next frame is due (monotonic)
        self._backoff = BACKOFF_MIN_S
        self._retry_at: float | None = None

    def poll(self, now: float) -> float | None:
        if self.cap is None:
            return self._reopen(now)
        if self.file:
            return self._file_frame(now)
        return self._live_frame(now)

    def _file_frame(self, now: float) -> float:
        if now < self._due:   # woken early (the runtime's loop caps its waits): not yet
            return self._due - now
        ok, frame = self.cap.read()
        if not ok:
            self.done = True
            log.info("end of %s: %d frames published", self.source, self.published)
            return 0.0
        t = self.cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
        if self._t0_wall is None:
            self._t0_wall = now - t
            self._publish_t0()
        self._publish(t, frame)
        self._due = self._t0_wall + t + self.period   # the next frame at the file's timing
        return max(0.0, self._due - time.monotonic())

    def _live_frame(self, now: float) -> float:
        """A live source's grab waits for its next frame; one that returns at once was
        waiting in the driver's buffer while we were busy: stale, dropped (counted), and the
        next one taken."""
        start = time.monotonic()
        while True:
            if not self.cap.grab():
                log.warning("%s stopped delivering: reopening", self.source)
                self.cap.release()
                self.cap, self._retry_at = None, now + self._backoff
                return self._backoff
            captured = time.monotonic()
            if captured - start >= BUFFERED_S * self.period:
                break
            self.dropped += 1
            start = captured
        ok, frame = self.cap.retrieve()
        if ok:
            if self._t0_wall is None:
                self._t0_wall = captured
                # for lining the flight up with another clock (flatnav phantom's truth)
                log.info("time base: t = 0 at CLOCK_MONOTONIC %.6f s", captured)
                self._publish_t0()
            self._publish(captured - self._t0_wall, frame)
        return 0.0

    def _reopen(self, now: float) -> float:
        if now < self._retry_at:
            return self._retry_at - now
        try:
            self.cap = open_source(self.source)
            self.reopens += 1
            self._backoff = BACKOFF_MIN_S
            log.info("%s reopened", self.source)
            return 0.0
        except SourceError:
            self._backoff = min(2 * self._backoff, BACKOFF_MAX_S)
            self._retry_at = now + self._backoff
            return self._backoff

    def _publish_t0(self) -> None:
        self.bus.publish(CAMERA_TIME_BASE, CameraTimeBase(0.0, self._t0_wall, boot_id()))

    def _publish(self, t: float, frame) -> None:
        self.bus.publish(CAMERA_IMAGE, RawImage.mono8(t, to_mono8(frame, self.cam.width,
                                                                  self.cam.height)))
        self.published += 1

    def finish(self) -> None:
        log.info("%d frames published, %d dropped, %d reopens", self.published, self.dropped,
                 self.reopens)
        if self.cap is not None:
            self.cap.release()
