"""``flatnav run --endpoint radio --port URL --camera SRC``: the real Phantom, no simulator.

Before anything starts, the two things the flight cannot do without are checked, each
refusal one line (exit 2): the radio's serial port (a pyserial URL: /dev/rfcomm0,
/dev/ttyUSB0, socket://host:port) must open, and the video source (a device index, a
file, a stream URL) must open and deliver a frame. Then the manifest's ``hardware``
profile flies, with no simulator (services/dataflow.yml, services/launcher.py): the camera
service on ``SRC`` -> vision on ``camera/image`` -> the estimator (camera only unless a
``sensors/*`` topic arrives; thrusts from ``control/command``; on the wall clock, from the
camera's first frame) -> the planner and control on ``state/estimate`` -> the radio on
``URL`` (the RN42) -> the joystick card. The recorder records everything. Options that
only mean something with a simulator are refused: ``--inproc``, ``--state truth``,
``--sensors`` (the hardware's sensors are what it publishes) and ``--seed``.
"""

from __future__ import annotations

import serial

from flatnav.config import Config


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


def refusal(args, cfg: Config) -> str:
    """Why ``flatnav run --endpoint radio`` with these options cannot fly, or ''."""
    if args.inproc:
        return "--endpoint radio drives real hardware from separate processes: drop --inproc"
    if args.state == "truth":
        return "--endpoint radio flies on the estimate (there is no simulator's truth): " \
               "drop --state truth"
    if args.sensors is not None:
        return "--sensors sets the simulator's emulated sensors: the real Phantom's are the " \
               "sensors/* topics its bridge publishes; drop --sensors"
    if args.seed is not None:
        return "--seed perturbs a simulated flight: drop it with --endpoint radio"
    return preflight(cfg, args.port, args.camera)
