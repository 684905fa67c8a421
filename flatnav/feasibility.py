"""Feasibility checks of a plan: each names the worst time and value.

- ``frame``: the desired image path stays inside the image, with a margin.
- ``singularity``: |x_m| along the path for the unicycle law (eq. 11 divides by
  x_m; errata 1 (docs/errata.md)). Crossing x_m = 0 is named as such.
- ``tilt``: the tilt the reference needs through eq. 28.
- ``thrust``: u1 of eqs. 15-17 on the reference (nu_z = z_d''), 0 <= u1 < u1_max.
- ``speed`` and ``yaw_rate``: horizontal speed and |psi_d'| limits.
- ``finite``: the reference has no NaN or infinity.
- ``descent_view`` (warning, errata 6 (docs/errata.md)): a descent makes the target leave the view.
"""

from __future__ import annotations

import numpy as np

from flatnav.camera import in_frame
from flatnav.config import CameraConfig, LimitsConfig
from flatnav.flatness import tilt_from_acceleration
from flatnav.messages import PlanCheck as Check   # a check is published as it is


def attitude_from_acceleration(ax, ay, az, yaw, g: float):
    """(theta, phi, u1) of eq. 28 and eq. 15 for a desired acceleration (ax, ay, az)."""
    theta, phi = tilt_from_acceleration(ax, ay, az, yaw, g)
    return theta, phi, (np.asarray(az, float) + g) / (np.cos(theta) * np.cos(phi))


def _worst(values: np.ndarray, largest: bool = True) -> tuple[int, float]:
    """Index and value of the worst sample; non-finite values are the worst of all."""
    v = np.where(np.isfinite(values), values, np.inf if largest else -np.inf)
    i = int(np.argmax(v) if largest else np.argmin(v))
    return i, float(v[i])


def check_frame(cam: CameraConfig, lim: LimitsConfig, t, u, v) -> Check:
    m = lim.frame_margin_px
    dist = np.minimum.reduce([u - m, cam.width - m - u, v - m, cam.height - m - v])
    i, d = _worst(dist, largest=False)
    where = f"(u, v) = ({u[i]:.1f}, {v[i]:.1f}) px at t = {t[i]:.2f} s"
    if d >= 0:
        return Check("frame", True, f"closest to the border {d + m:.1f} px: {where}", float(t[i]),
                     d + m, m, "px")
    return Check("frame", False, f"leaves the {cam.width}x{cam.height} frame (margin {m:g} px): "
                 f"{where}", float(t[i]), d + m, m, "px")


def check_singularity(cam: CameraConfig, lim: LimitsConfig, robot: str, t, x_m) -> Check:
    if robot != "unicycle":
        return Check("singularity", True, f"{robot} robot: no singularity")
    margin = lim.singular_margin
    crossing = np.nonzero(np.sign(x_m[:-1]) * np.sign(x_m[1:]) <= 0)[0]
    i, a = _worst(np.abs(x_m), largest=False)
    px = a * cam.focal_px
    if crossing.size:
        j = int(crossing[0])
        return Check("singularity", False,
                     f"crosses the singular column u = {cam.cu:g} px (x_m = 0) at t = {t[j]:.2f} s: "
                     "the unicycle law (eq. 11) divides by x_m", float(t[j]), 0.0,
                     margin * cam.focal_px, "px")
    ok = a >= margin
    return Check("singularity", ok,
                 f"|u - c_u| = {px:.1f} px at t = {t[i]:.2f} s (minimum {margin * cam.focal_px:g} px)",
                 float(t[i]), px, margin * cam.focal_px, "px")


def check_max(name: str, t, values, limit: float, unit: str, what: str) -> Check:
    i, v = _worst(values)
    ok = v < limit
    verb = "within" if ok else "exceeds"
    return Check(name, ok, f"{what} {v:.3g} {unit} at t = {t[i]:.2f} s {verb} the limit {limit:g} {unit}",
                 float(t[i]), v, limit, unit)


def check_thrust(lim: LimitsConfig, t, u1) -> Check:
    i_hi, hi = _worst(u1)
    i_lo, lo = _worst(u1, largest=False)
    if lo < 0:
        return Check("thrust", False, f"u1 = {lo:.3g} m/s^2 < 0 at t = {t[i_lo]:.2f} s (thrust cannot "
                     "be negative)", float(t[i_lo]), lo, 0.0, "m/s^2")
    return check_max("thrust", t, u1, lim.u1_max, "m/s^2", "u1 (eqs. 15-17)")


def check_finite(t, arrays: dict) -> Check:
    for name, a in arrays.items():
        bad = np.nonzero(~np.isfinite(a))[0]
        if bad.size:
            return Check("finite", False, f"{name} is not finite from t = {t[bad[0]]:.2f} s",
                         float(t[bad[0]]))
    return Check("finite", True, "reference is finite")


def check_descent_view(cam: CameraConfig, t, u, v, descending) -> Check:
    """Warning only: the Cartesian plan ignores altitude (errata 6 (docs/errata.md))."""
    if not np.any(descending):
        return Check("descent_view", True, "no descent in the plan", level="warning")
    lost = descending & ~in_frame(cam, u, v)
    if np.any(lost):
        i = int(np.nonzero(lost)[0][0])
        return Check("descent_view", False,
                     f"the descent loses the target at t = {t[i]:.2f} s: (u, v) = ({u[i]:.0f}, "
                     f"{v[i]:.0f}) px; keep it near the image centre to descend",
                     float(t[i]), None, None, "px", level="warning")
    return Check("descent_view", True, "the target stays in view during the descent", level="warning")
