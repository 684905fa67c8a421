"""One typed configuration, with the paper's values as defaults.

Every value carries its unit and, where one applies, its limit in the field's
metadata (``unit``, ``lo``, ``hi``, ``doc``). Scenarios (``scenarios/*.toml``)
override any subset: a TOML table per section, keys named as the fields below.
Unknown sections or keys, wrong types and out-of-range values raise
:class:`ConfigError` with one line naming the offending key.

Paper sources: physical parameters §5 (eq. 41), IBVS gains eq. 14, altitude
gains eq. 17, flatness gains Table 1 (eq. 34), |u1| < 15 (§4.2).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, get_args, get_origin, get_type_hints


class ConfigError(ValueError):
    """A scenario or configuration value that cannot be used (one-line message)."""


def _f(default: Any, unit: str = "", lo: float | None = None, hi: float | None = None,
       doc: str = "", choices: tuple[str, ...] | None = None, strict_lo: bool = False):
    return field(default=default, metadata={"unit": unit, "lo": lo, "hi": hi, "doc": doc,
                                            "choices": choices, "strict_lo": strict_lo})


@dataclass(frozen=True)
class VehicleConfig:
    """DJI Phantom 1 as identified in the paper's section 5 (eqs. 1, 2, 41)."""
    m: float = _f(0.670, "kg", 0.0, doc="total mass", strict_lo=True)
    l: float = _f(0.175, "m", 0.0, doc="centre of gravity to rotor", strict_lo=True)
    I1: float = _f(0.0137, "kg m^2", 0.0, doc="inertia about x (pitch, eq. 2)", strict_lo=True)
    I2: float = _f(0.0137, "kg m^2", 0.0, doc="inertia about y (roll, eq. 2)", strict_lo=True)
    I3: float = _f(0.0231, "kg m^2", 0.0, doc="inertia about z (yaw)", strict_lo=True)
    C: float = _f(0.4, "m", 0.0, doc="force-moment scaling factor of eq. 2", strict_lo=True)
    g: float = _f(9.81, "m/s^2", 0.0, doc="gravity", strict_lo=True)
    drag: tuple[float, float, float, float, float, float] = _f(
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), "N s/m | N m s", 0.0,
        doc="K1..K6 of eq. 1 (the paper neglects them)")
    thrust_max_n: float = _f(3.0, "N", 0.0, doc="maximum thrust of one rotor", strict_lo=True)


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole camera of eq. 5; f*alpha_u = f*alpha_v = focal_px."""
    width: int = _f(320, "px", 1)
    height: int = _f(240, "px", 1)
    cu: float = _f(160.0, "px", doc="principal point, column")
    cv: float = _f(120.0, "px", doc="principal point, row")
    focal_px: float = _f(200.0, "px", 0.0, doc="f*alpha_u = f*alpha_v", strict_lo=True)
    mount: str = _f("nadir", choices=("nadir", "body"),
                    doc="nadir: 2-axis gimbal, optical axis down, turns with yaw; body: body-fixed")
    rate_hz: float = _f(15.0, "Hz", 0.0, doc="frame rate", strict_lo=True)


@dataclass(frozen=True)
class PathConfig:
    """Desired image path (eqs. 35-40). Times are relative to the plan's start."""
    start_px: tuple[float, float] = _f((280.0, 200.0), "px",
                                       doc="(u, v) where the target is expected first; the "
                                           "mission replaces it with the detection")
    end_px: tuple[float, float] = _f((220.0, 120.0), "px", doc="(u, v) where it must end")
    via_px: tuple[float, float] | None = _f(None, "px", doc="optional via-point (obstacle bypass)")
    shape: str = _f("paper", choices=("paper", "line", "via"),
                    doc="paper: eq. 36 through its peak; line: straight; via: through via_px")
    t_i: float = _f(0.0, "s", 0.0, doc="start of the path after the plan time")
    t_f: float = _f(15.0, "s", 0.0, doc="end of the path after the plan time")


@dataclass(frozen=True)
class PlannerConfig:
    robot: str = _f("unicycle", choices=("unicycle", "holonomic"),
                    doc="virtual robot: the paper's unicycle (eqs. 3, 9-14) or the holonomic "
                        "robot of SPEC errata 1")
    k1: float = _f(10.0, "1/s", 0.0, doc="eq. 14 gain on x_m", strict_lo=True)
    k2: float = _f(10.0, "1/s", 0.0, doc="eq. 14 gain on y_m", strict_lo=True)
    yaw_mode: str = _f("hold", choices=("hold", "path"),
                       doc="holonomic robot only: hold the yaw, or turn it with the image "
                           "path's tangent (eq. 4 applied to the path; it swings far image "
                           "points, so it is not the default)")
    rate_hz: float = _f(200.0, "Hz", 1.0, doc="sample rate of the published plan")


@dataclass(frozen=True)
class LimitsConfig:
    """Feasibility limits checked by the planner."""
    frame_margin_px: float = _f(5.0, "px", 0.0, doc="keep the path this far inside the frame")
    singular_margin: float = _f(0.05, "-", 0.0,
                                doc="minimum |x_m| for the unicycle law (eq. 11 divides by x_m)")
    tilt_max_deg: float = _f(30.0, "deg", 0.0, 90.0, doc="largest tilt the vehicle may need (eq. 28)")
    u1_max: float = _f(15.0, "m/s^2", 0.0, doc="|u1| bound of section 4.2 (eqs. 15-17)",
                       strict_lo=True)
    speed_max_mps: float = _f(10.0, "m/s", 0.0, doc="horizontal speed limit", strict_lo=True)
    yaw_rate_max: float = _f(2.0, "rad/s", 0.0, doc="yaw-rate limit", strict_lo=True)


@dataclass(frozen=True)
class MissionConfig:
    altitude_m: float = _f(15.0, "m", 0.0, doc="altitude z_d of search and planning", strict_lo=True)
    start_xy: tuple[float, float] = _f((0.0, 0.0), "m", doc="take-off point")
    start_yaw: float = _f(0.0, "rad", doc="yaw at take-off")
    climb_s: float = _f(4.2, "s", 0.0, doc="duration of the climb reference (quintic)", strict_lo=True)
    search_after_s: float = _f(5.0, "s", 0.0, doc="start looking for the target at this time")
    detect_frames: int = _f(5, "frames", 1, doc="consecutive detections before planning")
    plan_latency_s: float = _f(0.5, "s", 0.0,
                               doc="the plan starts this long after its detection frame, so it "
                                   "reaches the controller before it starts on any transport")
    hold_s: float = _f(3.0, "s", 0.0, doc="hold the plan's end this long before 'done'")
    descent_to_m: float | None = _f(None, "m", 0.0, doc="final altitude; none: no descent",
                                    strict_lo=True)
    descent_start: str = _f("after", choices=("with_path", "after"),
                            doc="descend while the path is tracked, or after it")
    descent_s: float = _f(15.0, "s", 0.0, doc="duration of the descent", strict_lo=True)
    timeout_s: float = _f(120.0, "s", 0.0, doc="abort the mission after this sim time",
                          strict_lo=True)


@dataclass(frozen=True)
class ControlConfig:
    variant: str = _f("exact", choices=("exact", "paper"),
                      doc="paper: eqs. 30-34 as published (small angles, roll sign of eq. 28); "
                          "exact: full map of eq. 28 with yaw coupling")
    rate_hz: float = _f(100.0, "Hz", 1.0, doc="CONTROL_RATE_HZ: state and command rate")
    k11: float = _f(10.0, "1/s", 0.0, doc="eq. 17, velocity gain", strict_lo=True)
    k12: float = _f(25.0, "1/s^2", 0.0, doc="eq. 17, position gain", strict_lo=True)
    k2: tuple[float, float, float, float] = _f((4.0, 6.0, 4.0, 1.0), "1/s^n", 0.0,
                                               doc="k21..k24 of eq. 34, Table 1: (s+1)^4")
    k3: tuple[float, float, float, float] = _f((4.0, 6.0, 4.0, 1.0), "1/s^n", 0.0,
                                               doc="k31..k34 of eq. 34, Table 1: (s+1)^4")
    k4: tuple[float, float] = _f((2.0, 1.0), "1/s^n", 0.0, doc="k41, k42 of eq. 34: (s+1)^2")
    u1_max: float = _f(15.0, "m/s^2", 0.0, doc="|u1| < 15 (section 4.2)", strict_lo=True)
    state_timeout_s: float = _f(0.1, "s", 0.0, doc="state older than this: failsafe", strict_lo=True)
    failsafe_descent_mps: float = _f(0.5, "m/s", 0.0, doc="descent rate in failsafe")
    failsafe_k: tuple[float, float] = _f((8.0, 16.0), "1/s^n", 0.0,
                                         doc="failsafe levelling PD (rate, angle): (s+4)^2")
    lead_s: float | None = _f(None, "s", 0.0,
                              doc="sample the reference this long after the state; the "
                                  "controller predicts the state to the reference time. "
                                  "None: half the zero-order hold, 0.5 / rate_hz")
    tilt_cos_min: float = _f(0.2, "-", 0.0, 1.0, strict_lo=True,
                             doc="cos(theta) cos(phi) below this: eq. 15 is singular, invalid")
    thrust_accel_min: float = _f(1.0, "m/s^2", 0.0, strict_lo=True,
                                 doc="nu_z + g below this: the map of eq. 27 cannot be inverted")


@dataclass(frozen=True)
class TargetConfig:
    """The black ground robot of section 5."""
    xy: tuple[float, float] = _f((9.0, -6.0), "m", doc="position of the tracked point")
    yaw: float = _f(0.3, "rad", doc="heading of the robot")
    length_m: float = _f(0.6, "m", 0.0, doc="length", strict_lo=True)
    width_m: float = _f(0.45, "m", 0.0, doc="width", strict_lo=True)


@dataclass(frozen=True)
class GustConfig:
    start_s: float = _f(0.0, "s", 0.0)
    duration_s: float = _f(0.0, "s", 0.0, doc="0: no gust")
    force_n: tuple[float, float, float] = _f((0.0, 0.0, 0.0), "N", doc="peak force (world)")


@dataclass(frozen=True)
class SimConfig:
    dt_s: float = _f(0.001, "s", 0.0, 0.1, doc="RK4 step (1 kHz)", strict_lo=True)
    seed: int = _f(1, doc="seed of the terrain, noise and link faults")
    image_noise_std: float = _f(2.0, "grey levels", 0.0, doc="sensor noise")
    drop_rate: float = _f(0.0, "-", 0.0, 1.0, doc="probability a frame is lost")
    corrupt_rate: float = _f(0.0, "-", 0.0, 1.0, doc="probability a frame is corrupted")
    drop_burst_frames: int = _f(0, "frames", 0, doc="length of forced runs of lost frames (0: none)")
    drop_burst_every_s: float = _f(4.0, "s", 0.0, doc="period of the forced loss runs", strict_lo=True)
    shadow: bool = _f(True, doc="draw the quadrotor's own shadow")
    sun_elevation_deg: float = _f(65.0, "deg", 0.0, 90.0, strict_lo=True,
                                  doc="sun elevation; the nadir shadow sits focal/tan(elev) px "
                                      "from the principal point (93 px: in view at any yaw)")
    sun_azimuth_deg: float = _f(20.0, "deg", doc="direction towards the sun, from world x "
                                                 "towards world y")
    gust: GustConfig = field(default_factory=GustConfig)


@dataclass(frozen=True)
class VisionConfig:
    """Section 5: binarization, opening, size criterion, Kalman filter (flatnav/vision.py,
    flatnav/tracker.py)."""
    threshold: int = _f(60, "grey level", 0, 255, doc="pixels darker than this are target")
    opening_px: int = _f(3, "px", 1, doc="smallest side of the square opening kernel")
    opening_m: float = _f(0.15, "m", 0.0,
                          doc="ground size the opening removes (the shadow's 0.16 m body, its "
                              "arms and motors; the robot is 0.45 m wide); the kernel side is "
                              "max(opening_px, opening_m * focal / altitude), made odd")
    area_tolerance: float = _f(0.5, "-", 0.0, 1.0,
                               doc="accept blobs whose area is within this fraction of the "
                                   "expected area at the current altitude")
    max_elongation: float = _f(2.0, "-", 1.0,
                               doc="reject blobs whose principal-axes ratio exceeds this "
                                   "(the robot is 4:3)")
    max_dark_fraction: float = _f(0.5, "-", 0.0, 1.0,
                                  doc="a frame with more dark pixels than this is corrupted: "
                                      "no detection")
    roi_half_px: int = _f(40, "px", 4, doc="smallest half-size of the zone of interest around "
                                           "the prediction (it grows with the target's size "
                                           "and the prediction's uncertainty)")
    process_noise: float = _f(50.0, "px^2/s^3", 0.0, doc="Kalman white-acceleration intensity")
    area_process_noise: float = _f(0.1, "1/s^3", 0.0,
                                   doc="white-acceleration intensity of the area, relative "
                                       "(times area^2)")
    measurement_noise_px: float = _f(1.0, "px", 0.0, doc="std of a centroid measurement",
                                     strict_lo=True)
    area_noise_frac: float = _f(0.1, "-", 0.0, doc="std of an area measurement, fraction of "
                                                   "the area", strict_lo=True)
    init_speed_px_s: float = _f(30.0, "px/s", 0.0,
                                doc="std of the image velocity when a track starts")
    gate_sigma: float = _f(5.0, "sigma", 0.0, doc="reject measurements beyond this distance",
                           strict_lo=True)
    lost_after_frames: int = _f(45, "frames", 1, doc="drop the track after this many misses")


@dataclass(frozen=True)
class Config:
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    path: PathConfig = field(default_factory=PathConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    target: TargetConfig = field(default_factory=TargetConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    vision: VisionConfig = field(default_factory=VisionConfig)


# --------------------------------------------------------------------------------------
# Building a Config from nested dicts (parsed TOML), with validation.

def _coerce(value: Any, hint: Any, where: str) -> Any:
    origin = get_origin(hint)
    args = get_args(hint)
    if origin is None and dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table")
        return _build(hint, value, where)
    if type(None) in args:  # "X | None"
        if value is None:
            return None
        inner = [a for a in args if a is not type(None)][0]
        return _coerce(value, inner, where)
    if origin is tuple:
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise ConfigError(f"{where}: expected a list of {len(args)} numbers, got {value!r}")
        return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{where}: unsupported type {hint!r}")


def _check_range(value: Any, meta: dict, where: str) -> None:
    if value is None:
        return
    if meta.get("choices") and value not in meta["choices"]:
        raise ConfigError(f"{where}: {value!r} is not one of {', '.join(meta['choices'])}")
    values = value if isinstance(value, tuple) else (value,)
    lo, hi = meta.get("lo"), meta.get("hi")
    for v in values:
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            continue
        if lo is not None and (v < lo or (meta.get("strict_lo") and v == lo)):
            op = ">" if meta.get("strict_lo") else ">="
            raise ConfigError(f"{where}: {v!r} must be {op} {lo} {meta.get('unit', '')}".rstrip())
        if hi is not None and v > hi:
            raise ConfigError(f"{where}: {v!r} must be <= {hi} {meta.get('unit', '')}".rstrip())


def _build(cls: type, data: dict, where: str) -> Any:
    hints = get_type_hints(cls)
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(f"{where + '.' if where else ''}{unknown[0]}: unknown key "
                          f"(known: {', '.join(sorted(names))})")
    kwargs = {}
    for name, value in data.items():
        key = f"{where}.{name}" if where else name
        v = _coerce(value, hints[name], key)
        _check_range(v, names[name].metadata, key)
        kwargs[name] = v
    return cls(**kwargs)


def _validate(cfg: Config) -> None:
    p = cfg.path
    if p.t_f <= p.t_i:
        raise ConfigError(f"path.t_f: {p.t_f} s must be after path.t_i = {p.t_i} s")
    cam = cfg.camera
    for name in ("start_px", "end_px", "via_px"):
        pt = getattr(p, name)
        if pt is not None and not (0.0 <= pt[0] <= cam.width and 0.0 <= pt[1] <= cam.height):
            raise ConfigError(f"path.{name}: {pt} is outside the {cam.width}x{cam.height} image")
    if p.shape == "via" and p.via_px is None:
        raise ConfigError("path.via_px: required when path.shape = 'via'")
    if cfg.mission.descent_to_m is not None and cfg.mission.descent_to_m >= cfg.mission.altitude_m:
        raise ConfigError(f"mission.descent_to_m: {cfg.mission.descent_to_m} m must be below "
                          f"mission.altitude_m = {cfg.mission.altitude_m} m")


def config_from_dict(data: dict) -> Config:
    """Defaults overridden by ``data`` (nested dicts as parsed from TOML)."""
    cfg = _build(Config, data, "")
    _validate(cfg)
    return cfg


def describe(cls: type = Config, prefix: str = "") -> list[tuple[str, Any, str, str]]:
    """(key, default, unit, doc) for every leaf value, for the docs."""
    rows = []
    for f in dataclasses.fields(cls):
        key = f"{prefix}{f.name}"
        hint = get_type_hints(cls)[f.name]
        if dataclasses.is_dataclass(hint):
            rows += describe(hint, key + ".")
        else:
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            rows.append((key, default, f.metadata.get("unit", ""), f.metadata.get("doc", "")))
    return rows


def config_to_dict(cfg: Config) -> dict:
    """Nested plain dicts (tuples as lists): ``config_from_dict`` of it gives ``cfg`` back."""
    def plain(v):
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, (tuple, list)):
            return [plain(x) for x in v]
        return v
    return plain(dataclasses.asdict(cfg))
