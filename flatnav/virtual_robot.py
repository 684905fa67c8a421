"""Virtual robot: image path -> Cartesian reference (x_d, y_d, psi_d), paper section 3.1.

Unicycle (eqs. 3, 9-14). With the exact linearization of eq. 13 the image error
obeys e' = -k e (eqs. 12, 14), so the robot's image point is, exactly,

    m(t) = m*(t) - e0 exp(-k (t - t_i)),     e0 = m*(t_i) - m(t_i).

Eq. 9's second row, y_m' = -x_m omega_r, then fixes the heading rate and eq. 11
the speed:

    omega_r = -y_m' / x_m,     v_r = -z_d (x_m' + y_m y_m' / x_m)          (eq. 11)

Frame note (docs/frames.md): the optical axis points down, so the paper's
omega_r (about z_c) is -dpsi/dt about the world's up axis: psi' = y_m' / x_m.
The target P is fixed, so the camera position follows from the geometry:

    c(t) = P - z_d R(psi(t)) m(t),   R(psi) (a, b) = a x_c + b y_c

which is the integral of eq. 3 (its velocity is v_r along the heading). Only
psi needs a quadrature; every derivative comes from jets, exactly. The division
by x_m is the singularity of errata 1 (docs/errata.md): the planner checks |x_m|.

Holonomic robot (errata 1 (docs/errata.md)): [x'; y'] = [[-1/z, 0, y], [0, -1/z, -x]] [v_x; v_y; omega].
Yaw is free; ``yaw_mode = "path"`` turns the heading with the image path's
tangent (eq. 4 applied to the path direction: psi' = -d/dt atan2(dy/ds, dx/ds),
starting from the current yaw), ``"hold"`` keeps it. No division by x_m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flatnav.image_path import ImagePath
from flatnav.jet import Jet, atan2

ORDER = 4  # x_d, y_d up to the 4th derivative (eq. 30 needs x_d^(4))


@dataclass(frozen=True)
class RobotStart:
    """Where the virtual robot starts: the drone's pose when the target is seen."""
    x: float
    y: float
    yaw: float
    x_m: float  # the target's normalized image point at that pose (eq. 5)
    y_m: float


@dataclass(frozen=True)
class VirtualRobotResult:
    t: np.ndarray
    m_x: Jet           # robot image point x_m(t) (normalized), order ORDER
    m_y: Jet
    yaw: Jet           # psi_d, order ORDER
    x: Jet             # x_d, order ORDER
    y: Jet             # y_d
    inputs: dict       # robot inputs per sample: unicycle v_r, omega_r; holonomic v_x, v_y, omega
    target_xy: tuple[float, float]


def interaction_matrix(x_m, y_m, z_d):
    """Eq. 9: (x_m', y_m') = L (v_r, omega_r)."""
    return np.array([[-1.0 / z_d, y_m], [0.0, -x_m]])


def unicycle_law(x_m, y_m, z_d, theta_x, theta_y):
    """Eqs. 11/13: (v_r, omega_r) from the auxiliary inputs (eq. 12); x_m must not be 0."""
    return -z_d * theta_x - z_d * y_m * theta_y / x_m, -theta_y / x_m


def auxiliary_inputs(star, dstar, m, k):
    """Eq. 14: vartheta = d(star)/dt + k (star - m), for one coordinate."""
    return dstar + k * (star - m)


def _image_point(path: ImagePath, start: RobotStart, k1: float, k2: float, t: np.ndarray):
    """m(t) = m*(t) - e0 exp(-k (t - t_i)) with derivatives up to ORDER + 1."""
    xs, ys = path.jets(t, ORDER + 1)
    x_star0, y_star0 = path.jets(np.array([path.t_i]), 0)
    tau = Jet.variable(np.maximum(t - path.t_i, 0.0), ORDER + 1)
    ex0 = float(x_star0.value[0]) - start.x_m
    ey0 = float(y_star0.value[0]) - start.y_m
    m_x = xs - (tau * -k1).exp() * ex0
    m_y = ys - (tau * -k2).exp() * ey0
    return m_x, m_y


def _cumulative_integral(t: np.ndarray, rate: Jet) -> np.ndarray:
    """Integral of rate from t[0]: trapezoid with the endpoint-derivative correction
    (Euler-Maclaurin, 4th order), using the exact derivative from the jet."""
    f, df = rate.derivative(0), rate.derivative(1)
    h = np.diff(t)
    steps = h / 2.0 * (f[:-1] + f[1:]) + h * h / 12.0 * (df[:-1] - df[1:])
    return np.concatenate([[0.0], np.cumsum(steps)])


def _yaw(robot: str, yaw_mode: str, path: ImagePath, start: RobotStart, m_x: Jet, m_y: Jet,
         t: np.ndarray) -> Jet:
    if robot == "unicycle":
        rate = m_y.diff().truncate(ORDER - 1) / m_x.truncate(ORDER - 1)  # psi' = y_m' / x_m
        return rate.integrate(start.yaw + _cumulative_integral(t, rate))
    if yaw_mode == "hold":
        return Jet.constant(start.yaw, ORDER, t.shape)
    beta = atan2(*reversed(path.curve.tangent(path.s_jet(t, ORDER))))
    beta_i = atan2(*reversed(path.curve.tangent(path.s_jet(np.array([path.t_i]), 0))))
    yaw = -beta
    yaw.c[0] = start.yaw - (np.unwrap(beta.c[0]) - float(beta_i.value[0]))
    return yaw


def plan_virtual_robot(robot: str, yaw_mode: str, k1: float, k2: float, z_d: float,
                       path: ImagePath, start: RobotStart, t: np.ndarray) -> VirtualRobotResult:
    """Cartesian reference that makes the target follow ``path`` (times ``t`` >= t_i)."""
    t = np.asarray(t, float)
    m_x, m_y = _image_point(path, start, k1, k2, t)
    yaw = _yaw(robot, yaw_mode, path, start, m_x, m_y, t)
    m_x4, m_y4 = m_x.truncate(ORDER), m_y.truncate(ORDER)
    s, c = yaw.sincos()
    # Target on the ground, seen from the start pose (back-projection of eq. 5).
    px = start.x + z_d * (start.x_m * np.cos(start.yaw) + start.y_m * np.sin(start.yaw))
    py = start.y + z_d * (start.x_m * np.sin(start.yaw) - start.y_m * np.cos(start.yaw))
    x_d = px - (m_x4 * c + m_y4 * s) * z_d
    y_d = py - (m_x4 * s - m_y4 * c) * z_d
    yaw_rate = yaw.derivative(1)
    if robot == "unicycle":
        # eq. 11 (and eq. 13 with the eq. 14 inputs, which equal m' on this trajectory)
        # on this trajectory the eq. 14 inputs equal m' (eq. 12)
        v_r, omega_r = unicycle_law(m_x.value, m_y.value, z_d, m_x.derivative(1), m_y.derivative(1))
        inputs = {"v_r": v_r, "omega_r": omega_r}
    else:
        vx_w, vy_w = x_d.derivative(1), y_d.derivative(1)
        cy, sy = np.cos(yaw.value), np.sin(yaw.value)
        inputs = {"v_x": vx_w * cy + vy_w * sy, "v_y": vx_w * sy - vy_w * cy, "omega": -yaw_rate}
    return VirtualRobotResult(t, m_x4, m_y4, yaw, x_d, y_d, inputs, (float(px), float(py)))
