"""One typed configuration, with the paper's values as defaults.

Each section is a frozen :class:`msgspec.Struct`. Every value's unit, doc and
limits live in its field's ``msgspec.Meta``: ``description`` is the doc,
``extra={"unit": ...}`` the unit (``-`` when dimensionless), ``ge``/``gt``/``le``
the limits; choices are ``Literal[...]`` types. Scenarios (``services/scenarios/*.toml``)
override any subset: a TOML table per section, keys named as the fields below.
They are decoded by :func:`msgspec.convert`; unknown sections or keys, wrong
types, out-of-range or non-finite values raise :class:`ConfigError` with one
line naming the offending key (``control.k11: 0.0 must be > 0 1/s``).

Paper sources: physical parameters §5 (eq. 41), IBVS gains eq. 14, altitude
gains eq. 17, flatness gains Table 1 (eq. 34), |u1| < 15 (§4.2).
"""

import math
import re
import typing
from typing import Annotated, Any, Literal

import msgspec


class ConfigError(ValueError):
    """A scenario or configuration value that cannot be used (one-line message)."""


def _meta(unit: str, doc: str, **limits: float) -> msgspec.Meta:
    """Field metadata: the doc, the unit and the limits (``ge``, ``gt``, ``le``)."""
    return msgspec.Meta(description=doc, extra={"unit": unit}, **limits)


# Element types of tuples (the field's own Meta carries the unit and the doc).
_NonNeg = Annotated[float, msgspec.Meta(ge=0)]
_Pos = Annotated[float, msgspec.Meta(gt=0)]
_Pole = Annotated[float, msgspec.Meta(gt=0, le=10)]

_STRUCT = dict(frozen=True, forbid_unknown_fields=True, kw_only=True)


class VehicleConfig(msgspec.Struct, **_STRUCT):
    """DJI Phantom 1 as identified in the paper's section 5 (eqs. 1, 2, 41)."""
    m: Annotated[float, _meta("kg", "total mass", gt=0)] = 0.670
    l: Annotated[float, _meta("m", "centre of gravity to rotor", gt=0)] = 0.175
    I1: Annotated[float, _meta("kg m^2", "inertia about x (pitch, eq. 2)", gt=0)] = 0.0137
    I2: Annotated[float, _meta("kg m^2", "inertia about y (roll, eq. 2)", gt=0)] = 0.0137
    I3: Annotated[float, _meta("kg m^2", "inertia about z (yaw)", gt=0)] = 0.0231
    C: Annotated[float, _meta("m", "force-moment scaling factor of eq. 2", gt=0)] = 0.4
    g: Annotated[float, _meta("m/s^2", "gravity", gt=0)] = 9.81
    drag: Annotated[tuple[_NonNeg, _NonNeg, _NonNeg, _NonNeg, _NonNeg, _NonNeg],
                    _meta("N s/m | N m s", "K1..K6 of eq. 1 (the paper neglects them)")] = (
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    thrust_max_n: Annotated[float, _meta("N", "maximum thrust of one rotor", gt=0)] = 3.0


class CameraConfig(msgspec.Struct, **_STRUCT):
    """Pinhole camera of eq. 5; f*alpha_u = f*alpha_v = focal_px."""
    width: Annotated[int, _meta("px", "image width (columns)", ge=1)] = 320
    height: Annotated[int, _meta("px", "image height (rows)", ge=1)] = 240
    cu: Annotated[float, _meta("px", "principal point, column")] = 160.0
    cv: Annotated[float, _meta("px", "principal point, row")] = 120.0
    focal_px: Annotated[float, _meta("px", "f*alpha_u = f*alpha_v", gt=0)] = 200.0
    mount: Annotated[Literal["nadir", "body"],
                     _meta("", "nadir: 2-axis gimbal, optical axis down, turns with yaw; "
                               "body: body-fixed")] = "nadir"
    rate_hz: Annotated[float, _meta("Hz", "frame rate", gt=0)] = 15.0


class PathConfig(msgspec.Struct, **_STRUCT):
    """Desired image path (eqs. 35-40). Times are relative to the plan's start."""
    start_px: Annotated[tuple[float, float],
                        _meta("px", "(u, v) where the target is expected first; the mission "
                                    "replaces it with the detection")] = (280.0, 200.0)
    end_px: Annotated[tuple[float, float], _meta("px", "(u, v) where it must end")] = (
        220.0, 120.0)
    via_px: Annotated[tuple[float, float] | None,
                      _meta("px", "optional via-point (obstacle bypass)")] = None
    shape: Annotated[Literal["paper", "line", "via"],
                     _meta("", "paper: eq. 36 through its peak; line: straight; "
                               "via: through via_px")] = "paper"
    t_i: Annotated[float, _meta("s", "start of the path after the plan time", ge=0)] = 0.0
    t_f: Annotated[float, _meta("s", "end of the path after the plan time", ge=0)] = 15.0


class PlannerConfig(msgspec.Struct, **_STRUCT):
    """Virtual robot and image-based law of the planner (eqs. 3, 9-14)."""
    robot: Annotated[Literal["unicycle", "holonomic", "auto"],
                     _meta("", "virtual robot: the paper's unicycle (eqs. 3, 9-14), the "
                               "holonomic robot of errata 1 (docs/errata.md), or auto: the "
                               "unicycle unless its path is singular, then the holonomic "
                               "robot")] = "unicycle"
    k1: Annotated[float, _meta("1/s", "eq. 14 gain on x_m", gt=0)] = 10.0
    k2: Annotated[float, _meta("1/s", "eq. 14 gain on y_m", gt=0)] = 10.0
    yaw_mode: Annotated[Literal["hold", "path"],
                        _meta("", "holonomic robot only: hold the yaw, or turn it with the "
                                  "image path's tangent (eq. 4 applied to the path; it swings "
                                  "far image points, so it is not the default)")] = "hold"
    rate_hz: Annotated[float, _meta("Hz", "sample rate of the published plan", ge=1)] = 200.0


class LimitsConfig(msgspec.Struct, **_STRUCT):
    """Feasibility limits checked by the planner."""
    frame_margin_px: Annotated[float, _meta("px", "keep the path this far inside the frame",
                                            ge=0)] = 5.0
    singular_margin: Annotated[float, _meta("-", "minimum |x_m| for the unicycle law "
                                                 "(eq. 11 divides by x_m)", ge=0)] = 0.05
    tilt_max_deg: Annotated[float, _meta("deg", "largest tilt the vehicle may need (eq. 28)",
                                         ge=0, le=90)] = 30.0
    u1_max: Annotated[float, _meta("m/s^2", "|u1| bound of section 4.2 (eqs. 15-17)",
                                   gt=0)] = 15.0
    speed_max_mps: Annotated[float, _meta("m/s", "horizontal speed limit", gt=0)] = 10.0
    yaw_rate_max: Annotated[float, _meta("rad/s", "yaw-rate limit", gt=0)] = 2.0


class MissionConfig(msgspec.Struct, **_STRUCT):
    """Take-off, search, planning, descent and end of the mission."""
    altitude_m: Annotated[float, _meta("m", "altitude z_d of search and planning", gt=0)] = 15.0
    start_xy: Annotated[tuple[float, float], _meta("m", "take-off point")] = (0.0, 0.0)
    start_yaw: Annotated[float, _meta("rad", "yaw at take-off")] = 0.0
    climb_s: Annotated[float, _meta("s", "duration of the climb reference (quintic)",
                                    gt=0)] = 4.2
    search_after_s: Annotated[float, _meta("s", "start looking for the target at this time",
                                           ge=0)] = 5.0
    detect_frames: Annotated[int, _meta("frames", "consecutive detections before planning",
                                        ge=1)] = 5
    plan_latency_s: Annotated[float, _meta("s", "the plan starts this long after its detection "
                                                "frame, so it reaches the controller before "
                                                "it starts on any transport", ge=0)] = 0.5
    hold_s: Annotated[float, _meta("s", "hold the plan's end this long before 'done'",
                                   ge=0)] = 3.0
    descent_to_m: Annotated[_Pos | None, _meta("m", "final altitude; none: no descent")] = None
    descent_start: Annotated[Literal["with_path", "after"],
                             _meta("", "descend while the path is tracked, or after it")] = (
        "after")
    descent_s: Annotated[float, _meta("s", "duration of the descent", gt=0)] = 15.0
    timeout_s: Annotated[float, _meta("s", "abort the mission after this sim time", gt=0)] = 120.0


class ControlConfig(msgspec.Struct, **_STRUCT):
    """Altitude (eq. 17) and flatness-based (eqs. 27-34) controller."""
    variant: Annotated[Literal["exact", "paper"],
                       _meta("", "paper: eqs. 30-34 as published (small angles, roll sign of "
                                 "eq. 28); exact: full map of eq. 28 with yaw coupling")] = "exact"
    rate_hz: Annotated[float, _meta("Hz", "state and command rate", ge=1)] = 100.0
    k11: Annotated[float, _meta("1/s", "eq. 17, velocity gain", gt=0)] = 10.0
    k12: Annotated[float, _meta("1/s^2", "eq. 17, position gain", gt=0)] = 25.0
    k2: Annotated[tuple[_NonNeg, _NonNeg, _NonNeg, _NonNeg],
                  _meta("1/s^n", "k21..k24 of eq. 34, Table 1: (s+1)^4")] = (4.0, 6.0, 4.0, 1.0)
    k3: Annotated[tuple[_NonNeg, _NonNeg, _NonNeg, _NonNeg],
                  _meta("1/s^n", "k31..k34 of eq. 34, Table 1: (s+1)^4")] = (4.0, 6.0, 4.0, 1.0)
    k4: Annotated[tuple[_NonNeg, _NonNeg], _meta("1/s^n", "k41, k42 of eq. 34: (s+1)^2")] = (
        2.0, 1.0)
    u1_max: Annotated[float, _meta("m/s^2", "|u1| < 15 (section 4.2)", gt=0)] = 15.0
    state_timeout_s: Annotated[float, _meta("s", "state older than this: failsafe", gt=0)] = 0.1
    failsafe_descent_mps: Annotated[float, _meta("m/s", "descent rate in failsafe", ge=0)] = 0.5
    failsafe_k: Annotated[tuple[_NonNeg, _NonNeg],
                          _meta("1/s^n", "failsafe levelling PD (rate, angle): (s+4)^2")] = (
        8.0, 16.0)
    lead_s: Annotated[_NonNeg | None,
                      _meta("s", "sample the reference this long after the state; the "
                                 "controller predicts the state to the reference time. "
                                 "None: half the zero-order hold, 0.5 / rate_hz")] = None
    tilt_cos_min: Annotated[float, _meta("-", "cos(theta) cos(phi) below this: eq. 15 is "
                                              "singular, invalid", gt=0, le=1)] = 0.2
    thrust_accel_min: Annotated[float, _meta("m/s^2", "nu_z + g below this: the map of eq. 27 "
                                                      "cannot be inverted", gt=0)] = 1.0
    state: Annotated[Literal["truth", "estimate"],
                     _meta("", "the state control flies on: truth (sim/state) or estimate "
                               "(state/estimate, flatnav/estimator.py); the radio endpoint "
                               "always flies on the estimate")] = "truth"
    rejoin: Annotated[bool, _meta("", "rejoin the plan by a transition from the vehicle's "
                                      "state when the error would grow (flatnav/rejoin.py, "
                                      "beyond the paper); false: the paper's law alone")] = True
    rejoin_growth_m: Annotated[float, _meta("m", "start a transition when the free response "
                                                 "of the error (Table 1's poles) would grow "
                                                 "it by more than this", gt=0)] = 0.2
    rejoin_refine_m: Annotated[float, _meta("m", "until the end of a transition started "
                                                 "by rejoin_growth_m, start a new one from "
                                                 "the vehicle when the growth exceeds this "
                                                 "(above the estimate's noise, 0.084 m)",
                                            gt=0)] = 0.1
    rejoin_replan_s: Annotated[float, _meta("s", "a transition is planned at most this often "
                                                 "(state time): a plan costs up to about 20 "
                                                 "ms, and a control that falls behind its "
                                                 "states loses the link by itself", ge=0)] = 0.1
    estimate_pole_rad_s: Annotated[_Pole | None, _meta("rad/s", "flying on the estimate, the "
                                                          "lateral gains k2 and k3 are those of "
                                                          "(s + a)^4 with a this, 0 < a <= 10 "
                                                          "(beyond the paper, docs/errata.md "
                                                          "#7); 1: Table 1's; none: k2 and k3 "
                                                          "as set on the estimate too. On the "
                                                          "truth: k2 and k3")] = 1.5
    wind_compensation: Annotated[bool, _meta("", "subtract the estimator's external force "
                                                 "from the commanded accelerations (beyond "
                                                 "the paper; its gains are kept)")] = False


class TargetConfig(msgspec.Struct, **_STRUCT):
    """The black ground robot of section 5."""
    xy: Annotated[tuple[float, float], _meta("m", "position of the tracked point")] = (9.0, -6.0)
    yaw: Annotated[float, _meta("rad", "heading of the robot")] = 0.3
    length_m: Annotated[float, _meta("m", "length", gt=0)] = 0.6
    width_m: Annotated[float, _meta("m", "width", gt=0)] = 0.45


class GustConfig(msgspec.Struct, **_STRUCT):
    """Wind gust: a world force rising and falling as (1 - cos) over its window."""
    start_s: Annotated[float, _meta("s", "sim time at which the gust starts", ge=0)] = 0.0
    duration_s: Annotated[float, _meta("s", "length of the gust window (0: no gust)",
                                       ge=0)] = 0.0
    force_n: Annotated[tuple[float, float, float],
                       _meta("N", "peak force (world), reached mid-window")] = (0.0, 0.0, 0.0)


Ground = Literal["procedural", "grass", "gravel", "brick", "moon"]


class SimConfig(msgspec.Struct, **_STRUCT):
    """Simulation: integration step, rendering, sensor noise and video-link faults."""
    dt_s: Annotated[float, _meta("s", "RK4 step (1 kHz)", gt=0, le=0.1)] = 0.001
    link_loss_s: Annotated[float, _meta("s", "real time: no fresh command for this long and the "
                                             "vehicle levels and descends on its own (as "
                                             "the Phantom's autopilot does)", gt=0)] = 0.25
    seed: Annotated[int, _meta("-", "seed of the terrain, noise and link faults")] = 1
    image_noise_std: Annotated[float, _meta("grey levels", "sensor noise", ge=0)] = 2.0
    drop_rate: Annotated[float, _meta("-", "probability a frame is lost", ge=0, le=1)] = 0.0
    corrupt_rate: Annotated[float, _meta("-", "probability a frame is corrupted",
                                         ge=0, le=1)] = 0.0
    drop_burst_frames: Annotated[int, _meta("frames", "length of forced runs of lost frames "
                                                      "(0: none)", ge=0)] = 0
    drop_burst_every_s: Annotated[float, _meta("s", "period of the forced loss runs",
                                               gt=0)] = 4.0
    shadow: Annotated[bool, _meta("", "draw the quadrotor's own shadow")] = True
    sun_elevation_deg: Annotated[float, _meta("deg", "sun elevation; the nadir shadow sits "
                                                     "focal/tan(elev) px from the principal "
                                                     "point (93 px: in view at any yaw)",
                                              gt=0, le=90)] = 65.0
    sun_azimuth_deg: Annotated[float, _meta("deg", "direction towards the sun, from world x "
                                                   "towards world y")] = 20.0
    gust: GustConfig = msgspec.field(default_factory=GustConfig)
    ground: Annotated[Ground, _meta("", "ground texture: the procedural soil, or a photograph "
                                        "scikit-image ships (flatnav/sim/ground.py)")] = "procedural"
    ground_photo_m: Annotated[float, _meta("m", "ground width one photograph covers (it is "
                                                "mirrored beyond)", gt=0)] = 6.0
    blur_sigma_px: Annotated[float, _meta("px", "Gaussian blur of the optics and the motion "
                                                "(0: none)", ge=0)] = 0.0
    ground_exposure: Annotated[float, _meta("-", "gain on the photograph's grey levels "
                                                 "(< 1: a darker ground; the robot stays "
                                                 "black)", gt=0)] = 1.0
    ground_clutter: Annotated[float, _meta("-", "density of the dark clutter painted on a "
                                                "photographed ground (stones, tufts, gaps, "
                                                "other dark objects; flatnav/sim/ground.py); 0: "
                                                "none", ge=0)] = 0.0


class _Window(msgspec.Struct, **_STRUCT):
    start_s: Annotated[float, _meta("s", "sim time at which the fault starts", ge=0)]
    duration_s: Annotated[float, _meta("s", "how long it lasts", gt=0)]


class CommandGap(_Window, **_STRUCT):
    """No command reaches the vehicle: it applies its own link-loss rule (``sim.link_loss_s``),
    in lockstep as in real time (flatnav/vehicle_link.py)."""


class FrameLoss(_Window, **_STRUCT):
    """Every camera frame of the window is lost on the video link."""


class VideoLatency(_Window, **_STRUCT):
    """Frames taken in the window reach vision late: ``latency_s`` plus a seeded jitter of up
    to ``jitter_s``, never before the frame taken before them (the video link keeps its
    order), stamped with the time they were taken (flatnav/sim/simulation.py)."""
    latency_s: Annotated[float, _meta("s", "how late every frame of the window arrives",
                                      ge=0, le=2)] = 0.1
    jitter_s: Annotated[float, _meta("s", "a further delay per frame, uniform in "
                                          "[0, jitter_s] (seeded by sim.seed and the frame)",
                                     ge=0, le=1)] = 0.0


class SensorGlitch(_Window, **_STRUCT):
    """The emulated barometer reads ``offset_m`` off over the window (a pressure step)."""
    offset_m: Annotated[float, _meta("m", "barometric altitude offset")] = 2.0


class FaultsConfig(msgspec.Struct, **_STRUCT):
    """Faults scheduled on sim time, the same on every transport (``[faults]`` of a scenario;
    ``flatnav sweep`` draws command gaps from ``sweep.command_gap_s`` and late frames from
    ``sweep.video_latency_s``)."""
    command_gaps: Annotated[tuple[CommandGap, ...],
                            _meta("-", "command-link gaps ({start_s, duration_s})")] = ()
    frame_losses: Annotated[tuple[FrameLoss, ...],
                            _meta("-", "bursts of lost frames ({start_s, duration_s})")] = ()
    video_latencies: Annotated[tuple[VideoLatency, ...],
                               _meta("-", "late frames ({start_s, duration_s, latency_s, "
                                          "jitter_s})")] = ()
    gusts: Annotated[tuple[GustConfig, ...],
                     _meta("-", "gusts besides sim.gust ({start_s, duration_s, force_n})")] = ()
    sensor_glitches: Annotated[tuple[SensorGlitch, ...],
                               _meta("-", "barometer steps ({start_s, duration_s, "
                                          "offset_m})")] = ()


class SensorsConfig(msgspec.Struct, **_STRUCT):
    """The simulator's emulated sensors (``sensors/imu``, ``sensors/altimeter``): a MEMS IMU
    (MPU-6050 class, after a bench calibration) and a barometric altimeter (MS5611 class).
    Biases are drawn once per flight from ``sim.seed``; noise is white, per sample."""
    imu: Annotated[bool, _meta("", "emulate the IMU")] = False
    altimeter: Annotated[bool, _meta("", "emulate the altimeter")] = False
    imu_rate_hz: Annotated[float, _meta("Hz", "IMU sample rate", gt=0)] = 200.0
    altimeter_rate_hz: Annotated[float, _meta("Hz", "altimeter sample rate", gt=0)] = 20.0
    gyro_noise_std: Annotated[float, _meta("rad/s", "gyro white noise, per sample", ge=0)] = 0.002
    gyro_bias_std: Annotated[float, _meta("rad/s", "gyro turn-on bias, per axis", ge=0)] = 0.005
    accel_noise_std: Annotated[float, _meta("m/s^2", "accelerometer white noise, per sample",
                                            ge=0)] = 0.04
    accel_bias_std: Annotated[float, _meta("m/s^2", "accelerometer turn-on bias, per axis",
                                           ge=0)] = 0.03
    altimeter_noise_std: Annotated[float, _meta("m", "barometer white noise, per sample",
                                                ge=0)] = 0.1


class EstimatorConfig(msgspec.Struct, **_STRUCT):
    """The state estimator (flatnav/estimator.py): an EKF on eq. 1 with sensor biases and an
    external force, its noise model and when its estimate counts as ``valid``."""
    accel_process_std: Annotated[float, _meta("m/s^2/sqrt(s)", "unmodelled translational "
                                                               "acceleration", ge=0)] = 0.005
    angular_process_std: Annotated[float, _meta("rad/s^2/sqrt(s)", "unmodelled angular "
                                                                   "acceleration", ge=0)] = 0.001
    force_walk_std: Annotated[float, _meta("m/s^3/sqrt(s)", "random walk of the external "
                                                            "force per unit mass (small: "
                                                            "no wind expected)", ge=0)] = 0.001
    force_rate_walk_std: Annotated[float, _meta("m/s^4/sqrt(s)", "random walk of the force's "
                                                                 "rate (0: no force rate; a "
                                                                 "gust needs one)", ge=0)] = 0.0
    init_force_rate_std: Annotated[float, _meta("m/s^3", "initial force rate uncertainty",
                                                ge=0)] = 0.0
    bias_walk_std: Annotated[float, _meta("-/sqrt(s)", "random walk of the sensor biases "
                                                       "(their unit per sqrt s)", ge=0)] = 1e-4
    pixel_std: Annotated[float, _meta("px", "std of a detected target's centroid", gt=0)] = 1.0
    fuse_gyro: Annotated[bool, _meta("", "correct with the gyro's samples too (off: the "
                                         "rates come from eq. 1 under the commands; the "
                                         "gyro's turn-on bias, learned in flight, cost "
                                         "more tracking than its rates gave: docs/errata.md "
                                         "#7)")] = False
    accel_std: Annotated[_Pos | None, _meta("m/s^2", "the filter's accelerometer noise (the "
                                                     "sensor's and the airframe's vibration); "
                                                     "none: sensors.accel_noise_std")] = 0.4
    altimeter_std: Annotated[_Pos | None, _meta("m", "the filter's altimeter noise: de-weighted "
                                                     "(the barometer's 20 Hz noise would reach "
                                                     "the stiff altitude loop, k12 = 25, and "
                                                     "through the tilt the lateral one); none: "
                                                     "sensors.altimeter_noise_std")] = 1.0
    area_std_frac: Annotated[float, _meta("-", "std of its area, fraction (a weak altitude "
                                               "cue: shadow, blur)", gt=0)] = 0.25
    gate_sigma: Annotated[float, _meta("sigma", "reject a measurement beyond this "
                                                "Mahalanobis distance", gt=0)] = 6.0
    vision_max_jump_m: Annotated[float, _meta("m", "reject a target seen farther than this, "
                                                   "on the ground, from where the estimate "
                                                   "puts it, however wide the gate (a blob "
                                                   "that moves with the camera, the drone's "
                                                   "shadow, cannot pull the estimate away)",
                                              gt=0)] = 3.0
    history_s: Annotated[float, _meta("s", "how far back a late measurement is re-applied",
                                      gt=0)] = 0.5
    checkpoint_period_s: Annotated[float, _meta("s", "how often the filter's checkpoint goes "
                                                     "out (estimator/state, 9 kB): a restarted "
                                                     "estimator predicts from it over what it "
                                                     "missed", gt=0)] = 0.1
    command_delay_s: Annotated[float, _meta("s", "from a command's time to the vehicle "
                                                 "applying it, on the estimator's clock (radio "
                                                 "endpoint: the video's latency plus the "
                                                 "link's; flatnav phantom --compare measures "
                                                 "it)", ge=0, le=0.5)] = 0.0
    command_arrival_delay_s: Annotated[float, _meta("s", "on the wall clock, from a command's "
                                                         "arrival at the estimator to the "
                                                         "vehicle applying it, against the "
                                                         "frames (the radio's send, the "
                                                         "serial line, the video's latency): "
                                                         "a command control was slow to send "
                                                         "acts that long after it arrived, "
                                                         "if that is later than "
                                                         "command_delay_s after its time",
                                                    ge=0, le=0.5)] = 0.0
    init_position_std: Annotated[float, _meta("m", "take-off point uncertainty", gt=0)] = 0.05
    init_angle_std: Annotated[float, _meta("rad", "initial attitude uncertainty "
                                                   "(level on the ground)", gt=0)] = 0.001
    init_force_std: Annotated[float, _meta("m/s^2", "initial external force uncertainty",
                                           gt=0)] = 0.01
    valid_xy_std_m: Annotated[float, _meta("m", "valid only while the horizontal position "
                                                "std is below this", gt=0)] = 2.0
    valid_z_std_m: Annotated[float, _meta("m", "... and the altitude std", gt=0)] = 0.5
    valid_tilt_std_rad: Annotated[float, _meta("rad", "... and the roll and pitch std",
                                               gt=0)] = 0.05


class VisionConfig(msgspec.Struct, **_STRUCT):
    """Section 5: binarization, opening, size criterion, Kalman filter (flatnav/vision.py,
    flatnav/tracker.py)."""
    threshold: Annotated[int, _meta("grey level", "pixels darker than this are target",
                                    ge=0, le=255)] = 60
    opening_px: Annotated[int, _meta("px", "smallest side of the square opening kernel",
                                     ge=1)] = 3
    opening_m: Annotated[float, _meta("m", "ground size the opening removes (the shadow's "
                                           "0.16 m body, its arms and motors; the robot is "
                                           "0.45 m wide); the kernel side is max(opening_px, "
                                           "opening_m * focal / altitude), made odd",
                                      ge=0)] = 0.15
    area_tolerance: Annotated[float, _meta("-", "accept blobs whose area is within this "
                                                "fraction of the expected area at the "
                                                "current altitude", ge=0, le=1)] = 0.5
    max_elongation: Annotated[float, _meta("-", "reject blobs whose principal-axes ratio "
                                                "exceeds this (the robot is 4:3)", ge=1)] = 2.0
    max_dark_fraction: Annotated[float, _meta("-", "a frame with more dark pixels than this "
                                                   "is corrupted: no detection",
                                              ge=0, le=1)] = 0.5
    roi_half_px: Annotated[int, _meta("px", "smallest half-size of the zone of interest around "
                                            "the prediction (it grows with the target's size "
                                            "and the prediction's uncertainty)", ge=4)] = 40
    process_noise: Annotated[float, _meta("px^2/s^3", "Kalman white-acceleration intensity",
                                          ge=0)] = 50.0
    area_process_noise: Annotated[float, _meta("1/s^3", "white-acceleration intensity of the "
                                                        "area, relative (times area^2)",
                                               ge=0)] = 0.1
    measurement_noise_px: Annotated[float, _meta("px", "std of a centroid measurement",
                                                 gt=0)] = 1.0
    area_noise_frac: Annotated[float, _meta("-", "std of an area measurement, fraction of the "
                                                 "area", gt=0)] = 0.1
    init_speed_px_s: Annotated[float, _meta("px/s", "std of the image velocity when a track "
                                                    "starts", ge=0)] = 30.0
    gate_sigma: Annotated[float, _meta("sigma", "reject measurements beyond this distance",
                                       gt=0)] = 5.0
    lost_after_frames: Annotated[int, _meta("frames", "drop the track after this many misses",
                                            ge=1)] = 45
    detector: Annotated[Literal["paper", "local"],
                        _meta("", "paper: global threshold (flatnav/vision.py); local: "
                                  "black-hat local contrast for real ground "
                                  "(flatnav/vision_local.py)")] = "paper"
    blackhat_m: Annotated[float, _meta("m", "local detector: ground side of the black-hat "
                                            "square (larger than the robot's diagonal)",
                                       gt=0)] = 1.5
    contrast_min: Annotated[int, _meta("grey levels", "local detector: a target pixel is "
                                                      "this much darker than its "
                                                      "neighbourhood's closing",
                                       ge=1, le=255)] = 55
    side_tolerance: Annotated[float, _meta("-", "local detector: each side of a blob's "
                                                "minimum-area rectangle within this fraction "
                                                "of the robot's at the current altitude",
                                           ge=0)] = 0.5
    contrast_more: Annotated[tuple[int, ...], _meta("grey levels", "local detector: further "
                                                       "contrast levels searched as well (a "
                                                       "robot merged with dark ground at "
                                                       "contrast_min stands alone at a "
                                                       "higher one)")] = (85, 115)
    min_convexity: Annotated[float, _meta("-", "local detector: smallest pixel count over the "
                                               "count of the blob's convex hull (Pick)",
                                          ge=0, le=1)] = 0.8
    dark_ratio: Annotated[float, _meta("-", "local detector: a target pixel is at most this "
                                            "fraction of its neighbourhood's closing",
                                       gt=0, le=1)] = 0.55
    core_ratio: Annotated[float, _meta("-", "local detector: a core pixel is at most this "
                                            "fraction of its neighbourhood's closing",
                                       gt=0, le=1)] = 0.35
    core_fraction: Annotated[float, _meta("-", "local detector: the core must cover this "
                                               "fraction of the expected area", ge=0,
                                          le=1)] = 0.45
    max_depth: Annotated[float, _meta("-", "local detector: the mean grey of a blob's darkest "
                                           "core_fraction * expected area pixels is at most "
                                           "this fraction of its ring's median (1-3 px "
                                           "around it)", gt=0, le=1)] = 0.6
    depth_weight: Annotated[float, _meta("-", "local detector: weight of the depth in the "
                                              "score (the other terms weigh 1)",
                                         ge=0)] = 3.0
    max_ring_dark: Annotated[float, _meta("-", "local detector: at most this fraction of a "
                                               "blob's ring is dark too (else it is part of "
                                               "a dark patch)", ge=0, le=1)] = 0.3
    max_score: Annotated[float, _meta("-", "local detector: the best candidate's score (without "
                                           "association) is at most this, else no detection",
                                      gt=0)] = 4.0
    ambiguity_margin: Annotated[float, _meta("-", "local detector: the best two candidates' "
                                                  "scores closer than this: ambiguous, no "
                                                  "detection", ge=0)] = 0.8
    association_weight: Annotated[float, _meta("-", "local detector: score per zone-of-"
                                                    "interest half-size from the prediction",
                                               ge=0)] = 1.0
    max_row_stagger_px: Annotated[float, _meta("px", "local detector: a torn frame's rows "
                                                     "stagger across the robot; refuse a "
                                                     "mean best row shift above this",
                                               ge=0)] = 0.7
    tear_margin: Annotated[float, _meta("grey levels", "whole-frame tear check (flatnav/"
                                                       "tear_check.py): a row pair is "
                                                       "misaligned when its best sideways "
                                                       "shift is not 0 and beats shift 0 by "
                                                       "more than this (mean clipped "
                                                       "difference per column)", ge=0)] = 0.6
    tear_clean_fraction: Annotated[float, _meta("-", "tear check: the share of row pairs, "
                                                     "each way (left, right), a run may hold "
                                                     "misaligned and still be clean (clean "
                                                     "frames: ~0; below a tear: 0.15 each "
                                                     "way on smooth ground to 0.4)",
                                                ge=0, le=1)] = 0.05
    tear_min_excess: Annotated[float, _meta("row pairs", "tear check: a frame is torn when, "
                                                         "from some sampled row pair down to "
                                                         "the bottom, the pairs misaligned "
                                                         "each way exceed tear_clean_fraction "
                                                         "of the pairs by at least this many",
                                            gt=0)] = 1.0
    max_ground_slip_px: Annotated[float, _meta("px", "local detector: a static target moves "
                                                     "with the ground; a track that slips "
                                                     "farther than this against the ground's "
                                                     "image motion since it started is "
                                                     "dropped and its place in the image "
                                                     "refused (0: no check)", ge=0)] = 2.0
    max_climb_slip_px: Annotated[float, _meta("px", "both detectors: a static target's offset "
                                                    "from the principal point scales as 1 / "
                                                    "altitude; a track farther than this "
                                                    "from where the altitude's change since "
                                                    "it started puts it is fixed to the "
                                                    "camera (the drone's shadow): dropped and "
                                                    "its place refused (0: no check)",
                                              ge=0)] = 5.0
    evidence_frames: Annotated[int, _meta("frames", "local detector: while the target is "
                                                    "acquired a candidate is judged by its "
                                                    "mean score over this many whole-frame "
                                                    "searches (flatnav/vision_evidence.py; "
                                                    "1: the frame alone)", ge=1)] = 10
    confirm_frames: Annotated[int, _meta("frames", "a new track is tentative until this many "
                                                   "detections in a row agree; a miss or a "
                                                   "gated detection ends a tentative track "
                                                   "(1: confirmed at once, the paper's)",
                                         ge=1)] = 1


_Volts4 = tuple[_NonNeg, _NonNeg, _NonNeg, _NonNeg]


class RadioConfig(msgspec.Struct, **_STRUCT):
    """The link to the Phantom's joystick card (docs/radio-protocol.md): RN42 Bluetooth serial,
    the PIC18F2520 and its DAC8564, and the calibration from rotor thrust to DAC code.

    Per channel i: volts = volts_min[i] + (T - thrust_min_n) / (thrust_max_n - thrust_min_n)
    * (volts_max[i] - volts_min[i]), clamped to [volts_min[i], volts_max[i]]; code =
    round(volts / vref_v * 65535). Neutral (failsafe, card watchdog) is neutral_thrust_n on
    every channel: a little under hover, so a lost link levels and sinks slowly."""
    port: Annotated[str, _meta("", "pyserial URL of the link: /dev/rfcomm0, /dev/ttyUSB0, "
                                   "socket://host:port, loop://")] = "loop://"
    baud: Annotated[int, _meta("baud", "serial speed (8N1)", ge=1200)] = 115200
    rn42_setup: Annotated[bool, _meta("", "configure the RN42 in command mode ($$$ ... ---) "
                                          "when the port opens")] = False
    command_timeout_s: Annotated[float, _meta("s", "no valid command for this long: the "
                                                   "radio sends failsafe frames", gt=0)] = 0.25
    card_timeout_s: Annotated[float, _meta("s", "no valid frame for this long: the card goes "
                                                "to neutral on its own", gt=0)] = 0.5
    status_rate_hz: Annotated[float, _meta("Hz", "radio/status rate", ge=1)] = 2.0
    reconnect_max_s: Annotated[float, _meta("s", "longest wait between two attempts to reopen "
                                                 "a vanished port (back-off)", gt=0)] = 0.5
    key_file: Annotated[str | None, _meta("path", "file of the shared signing key, 32 hex "
                                              "digits (16 bytes), readable by its owner only; "
                                              "FLATNAV_RADIO_KEY overrides it; neither: "
                                              "unsigned frames. Never the key itself: the "
                                              "config is recorded with every flight")] = None
    counter_file: Annotated[str, _meta("path", "where the radio reserves its signed frames' "
                                               "counters ahead (a restart starts above them "
                                               "whatever the wall clock says)")] = \
        "~/.local/state/flatnav/radio-counter"
    vref_v: Annotated[float, _meta("V", "DAC8564 reference voltage", gt=0)] = 2.5
    thrust_min_n: Annotated[float, _meta("N", "rotor thrust at volts_min", ge=0)] = 0.0
    thrust_max_n: Annotated[float, _meta("N", "rotor thrust at volts_max", gt=0)] = 3.0
    neutral_thrust_n: Annotated[float, _meta("N", "rotor thrust of the neutral (failsafe) "
                                                  "codes: 0.95 x hover", ge=0)] = 1.56
    volts_min: Annotated[_Volts4, _meta("V", "joystick voltage at thrust_min_n, channels "
                                             "A..D (rotors 1..4)")] = (0.5, 0.5, 0.5, 0.5)
    volts_max: Annotated[_Volts4, _meta("V", "joystick voltage at thrust_max_n, channels "
                                             "A..D")] = (2.0, 2.0, 2.0, 2.0)


_Range = tuple[float, float]


class SweepConfig(msgspec.Struct, **_STRUCT):
    """Bounds of the random draws of ``flatnav sweep`` (flatnav/campaign.py; uniform in each
    range) and what a successful run is."""
    target_shift_px: Annotated[float, _meta("px", "the target's first image position moves up "
                                                  "to this far from the scenario's (at the "
                                                  "search altitude, any direction)", ge=0)] = 15.0
    start_shift_m: Annotated[float, _meta("m", "take-off point moved up to this far (any "
                                               "direction)", ge=0)] = 0.5
    gust_force_n: Annotated[_Range, _meta("N", "horizontal peak force of the gust")] = (0.0, 0.6)
    gust_vertical_n: Annotated[_Range, _meta("N", "vertical peak force of the gust")] = (
        -0.5, 0.2)
    gust_start_s: Annotated[_Range, _meta("s", "gust start (sim time; tracking is ~6-21 s)")] = (
        8.0, 16.0)
    gust_duration_s: Annotated[_Range, _meta("s", "gust length")] = (1.0, 3.0)
    image_noise_std: Annotated[_Range, _meta("grey levels", "sensor noise")] = (2.0, 8.0)
    drop_rate: Annotated[_Range, _meta("-", "frame-loss rate")] = (0.0, 0.1)
    command_gap_s: Annotated[_Range, _meta("s", "length of a command-link gap "
                                                "(faults.command_gaps; (0, 0): none)")] = (0.0, 0.0)
    command_gap_start_s: Annotated[_Range, _meta("s", "its start (sim time)")] = (6.0, 19.0)
    video_latency_s: Annotated[_Range, _meta("s", "latency of a window of late frames "
                                                  "(faults.video_latencies; (0, 0): none)")] = (
        0.0, 0.0)
    video_jitter_s: Annotated[_Range, _meta("s", "its jitter (jitter_s)")] = (0.0, 0.0)
    video_latency_start_s: Annotated[_Range, _meta("s", "its start (sim time)")] = (6.0, 19.0)
    video_latency_duration_s: Annotated[_Range, _meta("s", "its length")] = (1.0, 4.0)
    grounds: Annotated[tuple[Ground, ...], _meta("-", "ground textures drawn from (equally "
                                                      "likely)")] = (
        "procedural", "grass", "gravel", "brick")
    ground_photo_m: Annotated[_Range | None, _meta("m", "ground width of one photograph; "
                                                        "none: the scenario's")] = None
    ground_clutter: Annotated[_Range | None, _meta("-", "density of the ground's dark clutter; "
                                                        "none: the scenario's")] = None
    success_final_xy_m: Annotated[float, _meta("m", "success: final horizontal tracking error "
                                                    "at most this", gt=0)] = 0.1
    success_lost_s: Annotated[float, _meta("s", "success: while the plan is flown, the "
                                                "target is never without a detection "
                                                "longer than this",
                                           gt=0)] = 1.0
    success_plan_target_m: Annotated[float, _meta("m", "success: the plan's target "
                                                       "(planner/plan's target_xy) within "
                                                       "this of the true target, about a "
                                                       "robot's length (a plan from a wrong "
                                                       "blob fails)", gt=0)] = 0.5


class Config(msgspec.Struct, **_STRUCT):
    """The whole configuration: one section per subsystem."""
    vehicle: VehicleConfig = msgspec.field(default_factory=VehicleConfig)
    camera: CameraConfig = msgspec.field(default_factory=CameraConfig)
    path: PathConfig = msgspec.field(default_factory=PathConfig)
    planner: PlannerConfig = msgspec.field(default_factory=PlannerConfig)
    limits: LimitsConfig = msgspec.field(default_factory=LimitsConfig)
    mission: MissionConfig = msgspec.field(default_factory=MissionConfig)
    control: ControlConfig = msgspec.field(default_factory=ControlConfig)
    target: TargetConfig = msgspec.field(default_factory=TargetConfig)
    sim: SimConfig = msgspec.field(default_factory=SimConfig)
    vision: VisionConfig = msgspec.field(default_factory=VisionConfig)
    radio: RadioConfig = msgspec.field(default_factory=RadioConfig)
    sensors: SensorsConfig = msgspec.field(default_factory=SensorsConfig)
    estimator: EstimatorConfig = msgspec.field(default_factory=EstimatorConfig)
    sweep: SweepConfig = msgspec.field(default_factory=SweepConfig)
    faults: FaultsConfig = msgspec.field(default_factory=FaultsConfig)


# --------------------------------------------------------------------------------------
# Field introspection (for describe() and for error messages).

def _is_section(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, msgspec.Struct)


def _split(hint: Any) -> tuple[Any, msgspec.Meta | None]:
    """(bare type, outer Meta) of a field's annotation."""
    meta = None
    if typing.get_origin(hint) is Annotated:
        metas = [m for m in hint.__metadata__ if isinstance(m, msgspec.Meta)]
        meta = metas[-1] if metas else None
        hint = hint.__origin__
    return hint, meta


def _unannotated(hint: Any) -> Any:
    return _split(hint)[0]


def _non_none(hint: Any) -> Any:
    """``X`` of ``X | None`` (else ``hint``), unannotated."""
    hint = _unannotated(hint)
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if type(None) in typing.get_args(hint) and len(args) == 1:
        return _unannotated(args[0])
    return hint


def _unit(meta: msgspec.Meta | None) -> str:
    return (meta.extra or {}).get("unit", "") if meta is not None else ""


def _fields(cls: type) -> dict[str, msgspec.structs.FieldInfo]:
    return {f.name: f for f in msgspec.structs.fields(cls)}


def estimator_in_loop(cfg: Config) -> bool:
    """Whether control depends on the estimator (its estimate or its force)."""
    return cfg.control.state == "estimate" or cfg.control.wind_compensation


def describe(cls: type = Config, prefix: str = "") -> list[tuple[str, Any, str, str]]:
    """(key, default, unit, doc) for every leaf value, for the docs."""
    rows = []
    for f in msgspec.structs.fields(cls):
        key = f"{prefix}{f.name}"
        tp, meta = _split(f.type)
        if _is_section(tp):
            rows += describe(tp, key + ".")
        else:
            default = f.default if f.default is not msgspec.NODEFAULT else f.default_factory()
            rows.append((key, default, _unit(meta), (meta.description or "") if meta else ""))
    return rows


# --------------------------------------------------------------------------------------
# Building a Config from nested dicts (parsed TOML), with one-line errors.

_AT = re.compile(r"^(?P<msg>.*?)(?: - at (?P<key>`key` in )?`\$(?P<path>[^`]*)`)?$", re.S)
_PART = re.compile(r"\.([^.\[]+)|\[(\d+)\]")
_KINDS = {"float": "a number", "int": "an integer", "str": "a string", "bool": "true or false",
          "object": "a table", "array": "a list", "null": "none"}


def _parts(path: str) -> list[str | int]:
    return [name if name else int(index) for name, index in _PART.findall(path)]


def _dotted(parts: list[str | int]) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


_MISSING = object()


def _lookup(data: Any, parts: list[str | int]) -> Any:
    """The raw value at ``parts`` (``_MISSING`` if there is none)."""
    for p in parts:
        try:
            data = data[p]
        except (KeyError, IndexError, TypeError):
            return _MISSING
    return data


def _field_at(parts: list[str | int]) -> tuple[Any, msgspec.Meta | None]:
    """(bare type, Meta) of the field at ``parts`` (list indices skipped); (None, None) if
    the path names no field. The empty path is Config itself."""
    tp, meta = Config, None
    for p in parts:
        if isinstance(p, int):
            continue
        if not _is_section(tp) or p not in _fields(tp):
            return None, None
        tp, meta = _split(_fields(tp)[p].type)
    return tp, meta


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _tuple_len(tp: Any) -> int | None:
    tp = _non_none(tp)
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        if args and args[-1] is not Ellipsis:
            return len(args)
    return None


def _expected(kinds: str, tp: Any) -> str:
    n = _tuple_len(tp)
    words = [f"a list of {n} numbers" if k == "array" and n else _KINDS.get(k, f"`{k}`")
             for k in kinds.split(" | ")]
    return " or ".join(words)


def _translate(err: msgspec.ValidationError, data: Any) -> ConfigError:
    """msgspec's ``Expected `float` > 0.0 - at `$.control.k11``` as
    ``control.k11: 0.0 must be > 0 1/s``."""
    m = _AT.match(str(err).replace("\n", " "))
    msg, parts = m["msg"], _parts(m["path"] or "")
    value = _lookup(data, parts)
    shown = _show(value) if value is not _MISSING else "it"
    tp, meta = _field_at(parts)
    where = _dotted(parts)
    if m["key"]:
        return ConfigError(f"{where or 'config'}: keys must be strings")
    if (u := re.fullmatch(r"Object contains unknown field `(.*)`", msg)) and _is_section(tp):
        key = _dotted(parts + [u[1]])
        return ConfigError(f"{key}: unknown key (known: {', '.join(sorted(_fields(tp)))})")
    if isinstance(value, float) and not math.isfinite(value):
        return ConfigError(f"{where}: expected a finite number, got {shown}")
    if r := re.fullmatch(r"Expected `[^`]+` (>=|>|<=|<) (\S+)", msg):
        unit = _unit(meta)
        unit = "" if unit == "-" else unit
        bound = float(r[2])
        return ConfigError(f"{where}: {shown} must be {r[1]} {bound:g} {unit}".rstrip())
    if t := re.fullmatch(r"Expected `([^`]+)`, got `[^`]+`", msg):
        return ConfigError(f"{where or 'config'}: expected {_expected(t[1], tp)}, got {shown}")
    if n := re.fullmatch(r"Expected `array` of length (\d+), got \d+", msg):
        return ConfigError(f"{where}: expected a list of {n[1]} numbers, got {shown}")
    if re.fullmatch(r"Invalid enum value .*", msg):
        choices = typing.get_args(_non_none(tp))
        return ConfigError(f"{where}: {shown} is not one of {', '.join(map(str, choices))}")
    return ConfigError(f"{where or 'config'}: {msg[:1].lower()}{msg[1:]}")


def _check_finite(obj: msgspec.Struct, where: str = "") -> None:
    """msgspec accepts nan and inf for unbounded floats: refuse them here."""
    for name in obj.__struct_fields__:
        key = f"{where}.{name}" if where else name
        value = getattr(obj, name)
        if isinstance(value, msgspec.Struct):
            _check_finite(value, key)
            continue
        for i, v in enumerate(value if isinstance(value, tuple) else (value,)):
            if isinstance(v, float) and not math.isfinite(v):
                at = f"{key}[{i}]" if isinstance(value, tuple) else key
                raise ConfigError(f"{at}: expected a finite number, got {v!r}")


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
    _validate_radio(cfg.radio, cfg.vehicle)
    if cfg.mission.descent_to_m is not None and cfg.mission.descent_to_m >= cfg.mission.altitude_m:
        raise ConfigError(f"mission.descent_to_m: {cfg.mission.descent_to_m} m must be below "
                          f"mission.altitude_m = {cfg.mission.altitude_m} m")


def _validate_radio(r: RadioConfig, vehicle: VehicleConfig) -> None:
    if r.thrust_min_n >= r.thrust_max_n:
        raise ConfigError(f"radio.thrust_min_n: {r.thrust_min_n} N must be below "
                          f"radio.thrust_max_n = {r.thrust_max_n} N")
    if r.thrust_min_n > 0.0 or r.thrust_max_n < vehicle.thrust_max_n:
        raise ConfigError(f"radio.thrust_max_n: the calibration [{r.thrust_min_n}, "
                          f"{r.thrust_max_n}] N must cover the rotors' [0, "
                          f"vehicle.thrust_max_n = {vehicle.thrust_max_n}] N, or the radio "
                          f"refuses commands in flight")
    if not r.thrust_min_n <= r.neutral_thrust_n <= r.thrust_max_n:
        raise ConfigError(f"radio.neutral_thrust_n: {r.neutral_thrust_n} N is outside "
                          f"[{r.thrust_min_n}, {r.thrust_max_n}] N")
    for i, (lo, hi) in enumerate(zip(r.volts_min, r.volts_max)):
        if lo >= hi:
            raise ConfigError(f"radio.volts_min[{i}]: {lo} V must be below "
                              f"radio.volts_max[{i}] = {hi} V")
        if hi > r.vref_v:
            raise ConfigError(f"radio.volts_max[{i}]: {hi} V is above the DAC reference "
                              f"radio.vref_v = {r.vref_v} V")


def config_from_dict(data: dict) -> Config:
    """Defaults overridden by ``data`` (nested dicts as parsed from TOML)."""
    if "key_hex" in (data.get("radio") or {}):
        raise ConfigError("radio.key_hex: the signing key is never in a scenario (the config "
                          "is recorded with every flight): put it in a file only you can read "
                          "(chmod 600) named by radio.key_file, or in FLATNAV_RADIO_KEY")
    try:
        cfg = msgspec.convert(data, Config)
    except msgspec.ValidationError as exc:
        raise _translate(exc, data) from None
    _check_finite(cfg)
    _validate(cfg)
    return cfg


def known_keys_only(data: dict, cls: type = Config, where: str = "") -> tuple[dict, list[str]]:
    """``data`` without the keys this version's config does not have (a recording made by an
    older flatnav: a setting since removed), and those keys, dotted."""
    fields = _fields(cls)
    kept, dropped = {}, []
    for key, value in data.items():
        if key not in fields:
            dropped.append(f"{where}{key}")
            continue
        tp = _unannotated(fields[key].type)
        if isinstance(value, dict) and _is_section(tp):
            value, more = known_keys_only(value, tp, f"{where}{key}.")
            dropped += more
        kept[key] = value
    return kept, dropped


def config_to_dict(cfg: Config) -> dict:
    """Nested plain dicts (tuples as lists): ``config_from_dict`` of it gives ``cfg`` back."""
    def lists(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: lists(x) for k, x in v.items()}
        if isinstance(v, (tuple, list)):
            return [lists(x) for x in v]
        return v
    return lists(msgspec.to_builtins(cfg))
