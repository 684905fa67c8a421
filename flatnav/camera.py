"""Pinhole camera of eq. 5 and the frames it lives in (see docs/frames.md).

World: x, y horizontal, z up (eq. 1). Body: x forward, y left, z up, attitude
R = Rz(psi) Ry(theta) Rx(phi) -- the rotation whose third column is the thrust
direction of eq. 1. Camera: x_c forward, y_c to the right, z_c down (optical
axis); pixels u along x_c, v along y_c:

    x_m = X_c / Z_c = (u - c_u) / f,   y_m = Y_c / Z_c = (v - c_v) / f      (eq. 5)

The IBVS law (eq. 9) moves the camera along x_c, so x_c must be the heading.
Because z_c points down, a positive yaw rate (about world z, up) is a negative
rotation about the optical axis: the paper's omega_r = -dpsi/dt in this frame.

``mount = "nadir"``: 2-axis gimbal, camera level, turning with yaw only.
``mount = "body"``: camera fixed to the body, tilting with roll and pitch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flatnav.config import CameraConfig

# Camera axes expressed in body axes (columns: x_c, y_c, z_c).
R_BODY_CAMERA = np.array([[1.0, 0.0, 0.0],
                          [0.0, -1.0, 0.0],
                          [0.0, 0.0, -1.0]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def body_rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """World-from-body rotation Rz(psi) Ry(theta) Rx(phi) of eq. 1."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def camera_rotation(cfg: CameraConfig, roll: float, pitch: float, yaw: float) -> np.ndarray:
    """World-from-camera rotation for the configured mount."""
    if cfg.mount == "nadir":
        return rot_z(yaw) @ R_BODY_CAMERA
    return body_rotation(roll, pitch, yaw) @ R_BODY_CAMERA


def pixel_to_normalized(cfg: CameraConfig, u, v):
    """(x_m, y_m) of eq. 5 from pixel coordinates."""
    return (np.asarray(u, float) - cfg.cu) / cfg.focal_px, (np.asarray(v, float) - cfg.cv) / cfg.focal_px


def normalized_to_pixel(cfg: CameraConfig, x_m, y_m):
    """Pixel coordinates (u, v) from (x_m, y_m) (inverse of eq. 5)."""
    return cfg.cu + cfg.focal_px * np.asarray(x_m, float), cfg.cv + cfg.focal_px * np.asarray(y_m, float)


def in_frame(cfg: CameraConfig, u, v, margin: float = 0.0):
    u, v = np.asarray(u, float), np.asarray(v, float)
    return (u >= margin) & (u <= cfg.width - margin) & (v >= margin) & (v <= cfg.height - margin)


@dataclass(frozen=True)
class Projection:
    u: float
    v: float
    depth: float      # Z_c, m (positive in front of the camera)
    visible: bool     # in front of the camera and inside the frame


def project(cfg: CameraConfig, point_w, position_w, roll: float, pitch: float, yaw: float) -> Projection:
    """Projection of a world point seen from a camera at ``position_w``."""
    r_wc = camera_rotation(cfg, roll, pitch, yaw)
    p_c = r_wc.T @ (np.asarray(point_w, float) - np.asarray(position_w, float))
    depth = float(p_c[2])
    if depth <= 1e-9:
        return Projection(float("nan"), float("nan"), depth, False)
    u, v = normalized_to_pixel(cfg, p_c[0] / depth, p_c[1] / depth)
    return Projection(float(u), float(v), depth, bool(in_frame(cfg, u, v)))


def ground_point(cfg: CameraConfig, u: float, v: float, position_w, roll: float, pitch: float,
                 yaw: float, ground_z: float = 0.0) -> np.ndarray | None:
    """World point on the plane z = ground_z seen at pixel (u, v); None if the ray misses it."""
    x_m, y_m = pixel_to_normalized(cfg, u, v)
    ray_w = camera_rotation(cfg, roll, pitch, yaw) @ np.array([float(x_m), float(y_m), 1.0])
    position_w = np.asarray(position_w, float)
    if ray_w[2] >= -1e-12:
        return None
    s = (ground_z - position_w[2]) / ray_w[2]
    return position_w + s * ray_w


def project_nadir(cfg: CameraConfig, point_xy, x, y, z, yaw):
    """Vectorized eq. 5 for a level camera (planning hypothesis of section 3.1):
    pixel (u, v) of the ground point ``point_xy`` from positions (x, y, z) and yaw."""
    dx, dy = point_xy[0] - np.asarray(x, float), point_xy[1] - np.asarray(y, float)
    c, s = np.cos(yaw), np.sin(yaw)
    x_m = (dx * c + dy * s) / z          # X_c / Z_c, x_c = (cos psi, sin psi, 0)
    y_m = (dx * s - dy * c) / z          # Y_c / Z_c, y_c = (sin psi, -cos psi, 0)
    return normalized_to_pixel(cfg, x_m, y_m)
