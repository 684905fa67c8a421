"""Camera renderer for ``sim/camera``: what the pinhole camera of eq. 5 sees of the ground.

The ground is the plane z = 0, so its image is a homography of any map of it:
    pixel ~ K R_wc^T [e1, e2, -p] (X, Y, 1)^T,   K = [[f, 0, c_u], [0, f, c_v], [0, 0, 1]]
with R_wc from ``camera.camera_rotation`` and p the camera position. Pixel (u, v)
is column u, row v of the array, sampled at integer coordinates (OpenCV's
convention), so a blob's mean pixel index is directly comparable with
``camera.project``.

A frame is composed of, in order:
1. bare terrain: a seeded multi-octave value-noise texture (grey 100..210)
   precomputed over +-100 m at ~10 cm per texel, plus a 1.25 cm layer over
   +-8 m around the target (the coarse layer upsampled + finer octaves, so the
   switch between layers only adds detail) used when the vehicle is low; or, with
   ``sim.ground`` set, a real photograph (grass, gravel, brick, moon) and its
   clutter (``flatnav.sim.ground``);
2. the black target robot (``TargetConfig``), an oriented rectangle on the
   ground, rasterized by pixel-centre sampling (its pixel area is unbiased);
3. the quadrotor's own shadow (section 5: the reason for the opening): body,
   X arms and motor pods at the rotor distance l, dark (transmittance 0.2, as
   dark as the target on soil); the four spinning-propeller disks only lighten
   the light (0.75: blades cover a small part of a disk), cast along a fixed
   sun direction (``SimConfig.sun_*``). The ~0.5 deg sun disk gives a penumbra
   of f * 0.0093 / sin(elev) ~ 2 px at every altitude, modelled as a blur;
4. an optional Gaussian blur (``sim.blur_sigma_px``: optics, motion);
5. Gaussian sensor noise from the caller's generator (inverse CDF of 16-bit
   uniforms: exact to the quantization, tails beyond 4.3 sigma cut).

Deviations: the camera is rendered from at least ``MIN_HEIGHT_M`` above the
ground (on the ground it would see nothing); rays above the horizon (body mount
only, tilts beyond ~50 deg) see a uniform sky.
"""

from __future__ import annotations

import math
from statistics import NormalDist

import cv2
import numpy as np

from flatnav.camera import body_rotation, camera_rotation, project
from flatnav.config import CameraConfig, SimConfig, TargetConfig, VehicleConfig
from flatnav.sim.ground import PhotoGround, load_ground_photo
from flatnav.state import VehicleState

MIN_HEIGHT_M = 0.1
COARSE_HALF_M, COARSE_PX = 100.0, 2048
FINE_HALF_M, FINE_PX = 8.0, 1280
SOIL_RANGE = (100.0, 210.0)
SPECTRUM_SLOPE = 0.25   # octave amplitude ~ wavelength^0.25: visible grain at every altitude
SKY_GREY = 230.0
TARGET_GREY = 22.0
SHADOW_DARK = 0.2       # transmittance under the body, arms and motors
SHADOW_PROPS = 0.75     # transmittance under a spinning propeller disk
PENUMBRA_SIGMA_PX = 1.0
# Shadow geometry of a DJI Phantom 1 (body frame, m): besides l from VehicleConfig.
BODY_RADIUS_M, ARM_WIDTH_M, MOTOR_RADIUS_M, PROP_RADIUS_M = 0.08, 0.03, 0.025, 0.10


def target_truth(camera_cfg: CameraConfig, target_cfg: TargetConfig,
                 state: VehicleState) -> tuple[float, float, bool]:
    """True projection (u, v, visible) of the target point (eq. 5)."""
    p = project(camera_cfg, (target_cfg.xy[0], target_cfg.xy[1], 0.0), (state.x, state.y, state.z),
                state.roll, state.pitch, state.yaw)
    return p.u, p.v, p.visible


def _value_noise(rng: np.random.Generator, size: int, cells: list[int]) -> np.ndarray:
    """Sum of octaves: for each cell count n, an (n+1)^2 random grid upsampled bicubically
    to ``size``, with amplitude n^-SPECTRUM_SLOPE. Each octave goes through one buffer: every
    fresh 16 MB array costs the sim's start-up its page faults (with :func:`_grey`, half of
    them are gone: about 40 ms)."""
    out = np.zeros((size, size), np.float32)
    octave = np.empty_like(out)
    for n in cells:
        grid = rng.standard_normal((n + 1, n + 1)).astype(np.float32)
        cv2.resize(grid, (size, size), dst=octave, interpolation=cv2.INTER_CUBIC)
        octave *= n ** -SPECTRUM_SLOPE
        out += octave
    return out


def _grey(field: np.ndarray, gain: float, offset: float) -> np.ndarray:
    """uint8 soil greys of a noise field: ``clip(field * gain + offset)``, in double, in
    place."""
    grey = field.astype(np.float64)
    grey *= gain
    grey += offset
    return np.clip(grey, *SOIL_RANGE, out=grey).astype(np.uint8)


def _disk(r: float, cx: float = 0.0, cy: float = 0.0, n: int = 24) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a), np.zeros(n)], axis=1)


def _shadow_shapes(l: float) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(dark, prop) polygons of the vehicle in body axes (rotors on the diagonals)."""
    dark, props = [_disk(BODY_RADIUS_M)], []
    w = 0.5 * ARM_WIDTH_M
    for k in range(4):
        a = math.pi / 4 + k * math.pi / 2
        c, s = math.cos(a), math.sin(a)
        ex, ey = l * c, l * s
        dark.append(np.array([[-s * w, c * w, 0.0], [ex - s * w, ey + c * w, 0.0],
                              [ex + s * w, ey - c * w, 0.0], [s * w, -c * w, 0.0]]))
        dark.append(_disk(MOTOR_RADIUS_M, ex, ey, 12))
        props.append(_disk(PROP_RADIUS_M, ex, ey))
    return dark, props


class Renderer:
    """Built once per simulation (textures are generated from ``sim_cfg.seed``)."""

    def __init__(self, camera_cfg: CameraConfig, target_cfg: TargetConfig, sim_cfg: SimConfig,
                 vehicle_cfg: VehicleConfig):
        self.cam, self.target, self.sim = camera_cfg, target_cfg, sim_cfg
        self.K = np.array([[camera_cfg.focal_px, 0.0, camera_cfg.cu],
                           [0.0, camera_cfg.focal_px, camera_cfg.cv], [0.0, 0.0, 1.0]])
        self.photo = None
        if sim_cfg.ground != "procedural":
            self.photo = PhotoGround(load_ground_photo(sim_cfg.ground), sim_cfg.ground_photo_m,
                                     sim_cfg.seed, sim_cfg.ground_exposure,
                                     sim_cfg.ground_clutter)
        else:
            self._procedural_terrain(target_cfg, sim_cfg)
        self._prepare_shapes(target_cfg, sim_cfg, vehicle_cfg)
        # Gaussian noise by the inverse CDF of 16-bit uniforms (3x faster than
        # standard_normal; tails beyond 4.3 sigma are cut).
        self.noise_lut = None
        if sim_cfg.image_noise_std > 0.0:
            nd = NormalDist(0.0, sim_cfg.image_noise_std)
            self.noise_lut = np.array([nd.inv_cdf((i + 0.5) / 65536) for i in range(65536)],
                                      np.float32)
        v, u = np.mgrid[0:camera_cfg.height, 0:camera_cfg.width]
        self.pix = np.stack([u, v, np.ones_like(u)], axis=-1).astype(np.float64)

    def _procedural_terrain(self, target_cfg: TargetConfig, sim_cfg: SimConfig) -> None:
        rng = np.random.default_rng([sim_cfg.seed, 0x7e44a1])
        lo, hi = SOIL_RANGE
        # Coarse: wavelengths 50 m .. 0.4 m over 200 m.
        coarse = _value_noise(rng, COARSE_PX, [4, 8, 16, 32, 64, 128, 256, 512])
        q1, q99 = np.percentile(coarse, [1.0, 99.0])
        gain, offset = (hi - lo) / (q99 - q1), lo - q1 * (hi - lo) / (q99 - q1)
        self.coarse_res = 2.0 * COARSE_HALF_M / (COARSE_PX - 1)
        self.coarse = _grey(coarse, gain, offset)
        self.coarse_A = np.array([[self.coarse_res, 0.0, -COARSE_HALF_M],
                                  [0.0, self.coarse_res, -COARSE_HALF_M], [0.0, 0.0, 1.0]])
        # Fine: the coarse field over the target's neighbourhood, upsampled, plus octaves
        # continuing the same spectrum down to 2.5 cm (same grey mapping).
        tx, ty = target_cfg.xy
        self.fine_res = 2.0 * FINE_HALF_M / (FINE_PX - 1)
        self.fine_A = np.array([[self.fine_res, 0.0, tx - FINE_HALF_M],
                                [0.0, self.fine_res, ty - FINE_HALF_M], [0.0, 0.0, 1.0]])
        to_coarse = np.linalg.inv(self.coarse_A) @ self.fine_A
        base = cv2.warpAffine(coarse, to_coarse[:2], (FINE_PX, FINE_PX),
                              flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REFLECT101)
        cells = [int(2 * FINE_HALF_M / w) for w in (0.2, 0.1, 0.05, 0.025)]
        scale = (FINE_HALF_M / COARSE_HALF_M) ** SPECTRUM_SLOPE   # cells counted over 200 m
        detail = _value_noise(rng, FINE_PX, cells)
        detail *= scale
        base += detail
        self.fine = _grey(base, gain, offset)
        self.fine_bounds = (tx - FINE_HALF_M, tx + FINE_HALF_M, ty - FINE_HALF_M, ty + FINE_HALF_M)

    def _prepare_shapes(self, target_cfg: TargetConfig, sim_cfg: SimConfig,
                        vehicle_cfg: VehicleConfig) -> None:
        tx, ty = target_cfg.xy
        c, s = math.cos(target_cfg.yaw), math.sin(target_cfg.yaw)
        hl, hw = 0.5 * target_cfg.length_m, 0.5 * target_cfg.width_m
        self.target_corners = np.array([[tx + c * a - s * b, ty + s * a + c * b, 1.0]
                                        for a, b in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))])
        dark, props = _shadow_shapes(vehicle_cfg.l)
        shapes = [(sh, True) for sh in dark] + [(sh, False) for sh in props]
        self.shadow_points = np.concatenate([sh for sh, _ in shapes])
        ends = np.cumsum([len(sh) for sh, _ in shapes])
        self.shadow_slices = [(int(e - len(sh)), int(e), d) for (sh, d), e in zip(shapes, ends)]
        el, az = math.radians(sim_cfg.sun_elevation_deg), math.radians(sim_cfg.sun_azimuth_deg)
        # Ground offset per metre of height, away from the sun.
        self.shadow_dir = -np.array([math.cos(az), math.sin(az)]) / math.tan(el)

    # ---- geometry ------------------------------------------------------------------
    def ground_homography(self, state: VehicleState) -> np.ndarray:
        """G with pixel ~ G (X, Y, 1) for ground points."""
        r_wc = camera_rotation(self.cam, state.roll, state.pitch, state.yaw)
        p = (state.x, state.y, max(state.z, MIN_HEIGHT_M))
        return self.K @ r_wc.T @ np.array([[1.0, 0.0, -p[0]], [0.0, 1.0, -p[1]], [0.0, 0.0, -p[2]]])

    def _corner_ground(self, g_inv: np.ndarray) -> np.ndarray | None:
        w, h = self.cam.width - 1, self.cam.height - 1
        q = g_inv @ np.array([[0.0, w, w, 0.0], [0.0, 0.0, h, h], [1.0, 1.0, 1.0, 1.0]])
        if np.any(q[2] <= 0.0):   # a corner ray misses the ground
            return None
        return q[:2] / q[2]

    # ---- layers --------------------------------------------------------------------
    def _terrain(self, g: np.ndarray, state: VehicleState) -> np.ndarray:
        g_inv = np.linalg.inv(g)
        corners = self._corner_ground(g_inv)
        if self.photo is not None:
            img = self.photo.warp(g_inv, self.cam.width, self.cam.height,
                                  max(state.z, MIN_HEIGHT_M) / self.cam.focal_px)
        else:
            img = self._procedural(g_inv, corners, state)
        if corners is None:   # part of the view is above the horizon
            ray_z = self.pix @ g_inv[2]
            img[ray_z <= 0.0] = SKY_GREY
        return img

    def _procedural(self, g_inv: np.ndarray, corners: np.ndarray | None,
                    state: VehicleState) -> np.ndarray:
        tex, a = self.coarse, self.coarse_A
        if corners is not None and max(state.z, MIN_HEIGHT_M) / self.cam.focal_px < self.coarse_res:
            x0, x1, y0, y1 = self.fine_bounds
            if (corners[0].min() > x0 and corners[0].max() < x1
                    and corners[1].min() > y0 and corners[1].max() < y1):
                tex, a = self.fine, self.fine_A
        img = cv2.warpPerspective(tex, np.linalg.inv(a) @ g_inv, (self.cam.width, self.cam.height),
                                  flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                  borderMode=cv2.BORDER_REFLECT101).astype(np.float32)
        return img

    def _draw_target(self, img: np.ndarray, g: np.ndarray) -> None:
        q = self.target_corners @ g.T
        if np.any(q[:, 2] <= 0.0):
            return
        uv = q[:, :2] / q[:, 2:3]
        u0 = max(int(math.floor(uv[:, 0].min())), 0)
        u1 = min(int(math.ceil(uv[:, 0].max())), self.cam.width - 1)
        v0 = max(int(math.floor(uv[:, 1].min())), 0)
        v1 = min(int(math.ceil(uv[:, 1].max())), self.cam.height - 1)
        if u1 < u0 or v1 < v0:
            return
        vv, uu = np.mgrid[v0:v1 + 1, u0:u1 + 1]
        inside = np.ones(uu.shape, bool)
        e0, e1 = uv[1] - uv[0], uv[2] - uv[1]
        sign = 1.0 if e0[0] * e1[1] - e0[1] * e1[0] >= 0.0 else -1.0   # orientation of the quad
        for i in range(4):
            a, b = uv[i], uv[(i + 1) % 4]
            inside &= sign * ((b[0] - a[0]) * (vv - a[1]) - (b[1] - a[1]) * (uu - a[0])) >= 0.0
        img[v0:v1 + 1, u0:u1 + 1][inside] = TARGET_GREY

    def _apply_shadow(self, img: np.ndarray, state: VehicleState, g: np.ndarray) -> None:
        pw = self.shadow_points @ body_rotation(state.roll, state.pitch, state.yaw).T
        pw += (state.x, state.y, state.z)
        # Cast along the sun ray onto z = 0, then through the ground homography.
        xy = pw[:, :2] + np.maximum(pw[:, 2:3], 0.0) * self.shadow_dir
        q = xy @ g[:, :2].T + g[:, 2]
        polys = []
        for a, b, dark in self.shadow_slices:
            qs = q[a:b]
            if np.all(qs[:, 2] > 0.0):
                uv = qs[:, :2] / qs[:, 2:3]
                if np.abs(uv).max() < 1e4:   # also false for NaN
                    polys.append((uv, dark))
        if not polys:
            return
        # Work in the shadow's bounding box (plus the penumbra), clipped to the frame.
        pts = np.concatenate([uv for uv, _ in polys])
        pad = 3.0 * PENUMBRA_SIGMA_PX + 1.0
        u0, v0 = np.maximum(np.floor(pts.min(axis=0) - pad), 0).astype(int)
        u1 = int(min(math.ceil(pts[:, 0].max() + pad), self.cam.width - 1))
        v1 = int(min(math.ceil(pts[:, 1].max() + pad), self.cam.height - 1))
        if u1 < u0 or v1 < v0:
            return
        size = (v1 - v0 + 1, u1 - u0 + 1)
        masks = {True: np.zeros(size, np.uint8), False: np.zeros(size, np.uint8)}
        for uv, dark in polys:   # one by one: fillPoly leaves overlaps unfilled
            cv2.fillConvexPoly(masks[dark], np.round((uv - (u0, v0)) * 16.0).astype(np.int32),
                               255, cv2.LINE_AA, 4)   # 4 fractional bits
        t = ((1.0 - (1.0 - SHADOW_DARK) / 255.0 * masks[True].astype(np.float32))
             * (1.0 - (1.0 - SHADOW_PROPS) / 255.0 * masks[False].astype(np.float32)))
        img[v0:v1 + 1, u0:u1 + 1] *= cv2.GaussianBlur(t, (0, 0), PENUMBRA_SIGMA_PX,
                                                      borderType=cv2.BORDER_REPLICATE)

    # ---- frame ---------------------------------------------------------------------
    def render(self, state: VehicleState, rng: np.random.Generator) -> np.ndarray:
        """The (height, width) uint8 frame seen from ``state``."""
        g = self.ground_homography(state)
        img = self._terrain(g, state)
        self._draw_target(img, g)
        if self.sim.shadow:
            self._apply_shadow(img, state, g)
        if self.sim.blur_sigma_px > 0.0:
            img = cv2.GaussianBlur(img, (0, 0), self.sim.blur_sigma_px)
        if self.noise_lut is not None:
            img += self.noise_lut[rng.integers(0, 65536, img.shape, dtype=np.uint16)]
        return np.clip(img + 0.5, 0.0, 255.0).astype(np.uint8)
