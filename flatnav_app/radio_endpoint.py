"""``flatnav run --endpoint radio --port URL --camera SRC``: the real Phantom, no simulator.

Before anything starts, the two things the flight cannot do without are checked, each
refusal one line (exit 2): the radio's serial port (a pyserial URL: /dev/rfcomm0,
/dev/ttyUSB0, socket://host:port) must open, and the video source (a device index, a
file, a stream URL) must open and deliver a frame. Then the manifest's ``hardware``
profile flies: the camera service on ``SRC``, vision on ``camera/image``, the estimator
and control on ``state/estimate`` (services/dataflow.yml).
"""

from __future__ import annotations

import sys

import serial

from flatnav.config import Config

EXIT_USAGE = 2


def _refuse(message: str) -> int:
    print(f"flatnav: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def check_port(url: str, baud: int) -> str:
    """'' when the port opens, else why not."""
    try:
        port = serial.serial_for_url(url, baudrate=baud, timeout=0.1)
        port.close()
        return ""
    except (serial.SerialException, OSError, ValueError) as exc:
        return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def check_camera(source: str) -> str:
    """'' when the source opens and delivers a frame, else why not."""
    from services.camera.capture import SourceError, open_source

    try:
        cap = open_source(source)
    except SourceError as exc:
        return str(exc)
    try:
        ok, _ = cap.read()
        return "" if ok else f"video source {source!r} opened but delivers no frame"
    finally:
        cap.release()


def preflight(cfg: Config, port: str | None, camera: str | None) -> str:
    """The first reason the radio endpoint cannot fly, or ''."""
    if not port:
        return "--endpoint radio needs --port URL (the radio link, e.g. /dev/rfcomm0)"
    if not camera:
        return "--endpoint radio needs --camera SRC (a video device index, file or URL)"
    why = check_port(port, cfg.radio.baud)
    if why:
        return f"the radio port {port} cannot be opened: {why}"
    why = check_camera(camera)
    if why:
        return f"the camera cannot be used: {why}"
    return ""


def run_radio(args, cfg: Config) -> int:
    if args.inproc:
        return _refuse("--endpoint radio drives real hardware from separate processes: "
                       "drop --inproc")
    why = preflight(cfg, args.port, args.camera)
    if why:
        return _refuse(why)
    return _refuse("--endpoint radio: the port and the camera are ready, but the mission "
                   "logic (planner) still runs on the simulator's sim/state: flying the "
                   "real Phantom is not available yet")
