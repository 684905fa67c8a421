"""Step 1 of the method (paper §3.1, §4.1): offline plan from a detection.

Builds the desired image path (eqs. 35-40), runs the virtual robot (eqs. 3,
9-14, or the holonomic robot of errata 1 (docs/errata.md); ``auto``: the unicycle unless
its path is singular, then the holonomic robot, with a warning check) to get the Cartesian reference
(x_d, y_d, psi_d) with its derivatives, adds the altitude profile z_d(t), and
checks feasibility (flatnav.feasibility). Pure: the caller gives the plan time,
the drone's pose and the detection; the result reports, the caller decides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flatnav.altitude import DESCENT_SMOOTHNESS, AltitudeProfile
from flatnav.camera import normalized_to_pixel, pixel_to_normalized, project_nadir
from flatnav.config import Config
from flatnav.feasibility import (Check, attitude_from_acceleration, check_descent_view,
                                 check_finite, check_frame, check_max, check_singularity,
                                 check_thrust)
from flatnav.image_path import ImagePath, make_curve
from flatnav.messages import (Derivatives, ImageSeries, Plan as PlanMessage, ReferenceSeries,
                              VirtualRobot, finite_or_none)
from flatnav.virtual_robot import RobotStart, plan_virtual_robot


@dataclass(frozen=True)
class PlanRequest:
    t0: float                          # plan time (sim s); path times are relative to it
    start_px: tuple[float, float]      # where the target is seen (u, v)
    x: float                           # drone pose when it is seen
    y: float
    z: float                           # altitude z_d of the image path
    yaw: float
    robot_start_px: tuple[float, float] | None = None  # virtual robot's image point, if not start_px


@dataclass
class Plan:
    t0: float
    feasible: bool
    checks: list[Check]
    robot: dict
    t: np.ndarray                      # reference sample times (absolute)
    x: np.ndarray                      # (5, N): x_d and its derivatives 1..4
    y: np.ndarray
    z: np.ndarray
    yaw: np.ndarray                    # (3, N): psi_d, psi_d', psi_d''
    image_u: np.ndarray                # desired image path, px
    image_v: np.ndarray
    robot_u: np.ndarray                # image path the virtual robot produces, px
    robot_v: np.ndarray
    target_xy: tuple[float, float]
    path_window: tuple[float, float]   # (t_i, t_f) absolute

    def failed(self) -> list[Check]:
        return [c for c in self.checks if not c.ok and c.level == "error"]


def altitude_for_plan(cfg: Config, req: PlanRequest, t_i: float, t_f: float) -> AltitudeProfile:
    mission = cfg.mission
    profile = AltitudeProfile(req.z)
    if mission.descent_to_m is None:
        return profile
    start = t_i if mission.descent_start == "with_path" else t_f
    return profile.then(start, mission.descent_s, mission.descent_to_m, DESCENT_SMOOTHNESS)


def _dynamic_checks(cfg: Config, t, x_d, y_d, z_d, yaw, note: str) -> list[Check]:
    lim = cfg.limits
    with np.errstate(invalid="ignore", over="ignore"):
        theta, phi, u1 = attitude_from_acceleration(x_d[2], y_d[2], z_d[2], yaw[0], cfg.vehicle.g)
        tilt = np.degrees(np.arccos(np.clip(np.cos(theta) * np.cos(phi), -1.0, 1.0)))
        speed = np.hypot(x_d[1], y_d[1])
    checks = [
        check_max("tilt", t, tilt, lim.tilt_max_deg, "deg", "tilt (eq. 28)"),
        check_thrust(lim, t, u1),
        check_max("speed", t, speed, lim.speed_max_mps, "m/s", "horizontal speed"),
        check_max("yaw_rate", t, np.abs(yaw[1]), lim.yaw_rate_max, "rad/s", "|psi_d'|"),
    ]
    if note:
        checks = [Check(c.name, c.ok, c.detail + note, c.t, c.value, c.limit, c.unit, c.level)
                  for c in checks]
    return checks


def _virtual_robot(cfg: Config, kind: str, z: float, path: ImagePath, start: RobotStart, t):
    """The virtual robot ``kind`` along ``path`` and its singularity check."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        vr = plan_virtual_robot(kind, cfg.planner.yaw_mode, cfg.planner.k1, cfg.planner.k2, z,
                                path, start, t)
    return vr, check_singularity(cfg.camera, cfg.limits, kind, t, vr.m_x.value)


def plan(cfg: Config, req: PlanRequest) -> Plan:
    cam, pc, lim = cfg.camera, cfg.planner, cfg.limits
    if not (req.z > 0 and math.isfinite(req.z)):
        raise ValueError(f"altitude must be positive, got {req.z} m")
    start_n = tuple(float(a) for a in pixel_to_normalized(cam, *req.start_px))
    end_n = tuple(float(a) for a in pixel_to_normalized(cam, *cfg.path.end_px))
    via_n = None if cfg.path.via_px is None else tuple(
        float(a) for a in pixel_to_normalized(cam, *cfg.path.via_px))
    t_i, t_f = req.t0 + cfg.path.t_i, req.t0 + cfg.path.t_f
    path = ImagePath(make_curve(cfg.path.shape, start_n, end_n, via_n), t_i, t_f)
    z_profile = altitude_for_plan(cfg, req, t_i, t_f)
    t_end = max(t_f, z_profile.end_time())
    n = int(math.ceil((t_end - t_i) * pc.rate_hz)) + 1
    t = np.linspace(t_i, t_end, n)

    robot_px = req.robot_start_px or req.start_px
    rx, ry = pixel_to_normalized(cam, *robot_px)
    start = RobotStart(req.x, req.y, req.yaw, float(rx), float(ry))
    z_d = z_profile.jet(t, 4).derivatives()
    kind = "unicycle" if pc.robot == "auto" else pc.robot
    vr, singular = _virtual_robot(cfg, kind, req.z, path, start, t)
    switched = None
    if pc.robot == "auto" and not singular.ok:
        # errata 1: the unicycle cannot fly this path; the holonomic robot can
        switched = Check("robot", True, f"the unicycle's path is singular ({singular.detail}): "
                         "flown on the holonomic robot (planner.robot = auto)", level="warning")
        kind = "holonomic"
        vr, singular = _virtual_robot(cfg, kind, req.z, path, start, t)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        x_d, y_d, yaw = vr.x.derivatives(), vr.y.derivatives(), vr.yaw.derivatives()[:3]
        xs, ys = path.jets(t, 0)
        image_u, image_v = normalized_to_pixel(cam, xs.value, ys.value)
        robot_u, robot_v = project_nadir(cam, vr.target_xy, x_d[0], y_d[0], req.z, yaw[0])
        view_u, view_v = project_nadir(cam, vr.target_xy, x_d[0], y_d[0], z_d[0], yaw[0])
    checks = [check_frame(cam, lim, t, image_u, image_v), singular,
              check_finite(t, {"x_d": x_d, "y_d": y_d, "psi_d": yaw, "z_d": z_d})]
    if singular.ok:
        checks += _dynamic_checks(cfg, t, x_d, y_d, z_d, yaw, "")
    else:
        # The unicycle's reference is unbounded there; what the path itself needs is
        # measured on the singularity-free holonomic robot (yaw held).
        hol = plan_virtual_robot("holonomic", "hold", pc.k1, pc.k2, req.z, path, start, t)
        checks += _dynamic_checks(cfg, t, hol.x.derivatives(), hol.y.derivatives(), z_d,
                                  hol.yaw.derivatives()[:3], " (holonomic robot: the unicycle's "
                                  "is unbounded at the singular column)")
    checks.append(check_descent_view(cam, t, view_u, view_v, np.abs(z_d[0] - req.z) > 1e-6))
    if switched is not None:
        checks.append(switched)
    robot = {"kind": kind, "k1": pc.k1, "k2": pc.k2,
             "yaw_mode": pc.yaw_mode if kind == "holonomic" else "eq4",
             "inputs": vr.inputs}
    feasible = all(c.ok for c in checks if c.level == "error")
    return Plan(req.t0, feasible, checks, robot, t, x_d, y_d, z_d, yaw, image_u, image_v,
                robot_u, robot_v, vr.target_xy, (t_i, t_f))


def plan_message(p: Plan) -> PlanMessage:
    """The ``planner/plan`` message (docs/conventions.md, topics) of a plan."""
    f = finite_or_none
    robot = VirtualRobot(
        kind=p.robot["kind"], k1=float(p.robot["k1"]), k2=float(p.robot["k2"]),
        yaw_mode=p.robot["yaw_mode"], inputs={k: f(v) for k, v in p.robot["inputs"].items()},
        target_xy=tuple(float(v) for v in p.target_xy),
        path_window=tuple(float(v) for v in p.path_window))
    t = f(p.t)
    return PlanMessage(
        t=float(p.t0), feasible=bool(p.feasible), checks=list(p.checks), virtual_robot=robot,
        image_path=ImageSeries(t=t, u=f(p.image_u), v=f(p.image_v)),
        robot_image_path=ImageSeries(t=t, u=f(p.robot_u), v=f(p.robot_v)),
        reference=ReferenceSeries(
            t=t, x=f(p.x[0]), y=f(p.y[0]), z=f(p.z[0]), yaw=f(p.yaw[0]),
            derivatives=Derivatives(**{name: [f(row) for row in arr[1:]] for name, arr in
                                       (("x", p.x), ("y", p.y), ("z", p.z), ("yaw", p.yaw))})))
