"""A video source through OpenCV's ``VideoCapture``: a device index, a video file or a stream
URL, converted to the mono8 frames vision expects (``camera.width`` x ``camera.height``)."""

from __future__ import annotations

import cv2
import numpy as np

cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)   # errors are ours, one line


class SourceError(RuntimeError):
    """A source that cannot be opened (one line)."""


def parse_source(source: str) -> int | str:
    """A device index ("0") as an int, anything else (file, URL) as given."""
    return int(source) if source.strip().isdigit() else source


def is_file(source: str) -> bool:
    return not isinstance(parse_source(source), int) and "://" not in source


def open_source(source: str) -> cv2.VideoCapture:
    if not source:
        raise SourceError("no video source given (--source: a device index, a file or a URL)")
    cap = cv2.VideoCapture(parse_source(source))
    if not cap.isOpened():
        cap.release()
        raise SourceError(f"cannot open video source {source!r}")
    return cap


def to_mono8(frame: np.ndarray, width: int, height: int) -> np.ndarray:
    """Grey, resized to width x height (area interpolation when shrinking)."""
    grey = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    if grey.shape != (height, width):
        shrink = grey.shape[0] > height
        grey = cv2.resize(grey, (width, height),
                          interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return np.ascontiguousarray(grey, np.uint8)
