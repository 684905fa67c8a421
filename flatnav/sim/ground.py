"""Photographed ground for the renderer (``sim.ground``): real photographs shipped inside
scikit-image's wheel (``skimage.data``: grass, gravel, brick, moon -- bundled, no download),
laid on the plane z = 0.

Placement: the 512 x 512 photograph covers ``sim.ground_photo_m`` metres and is repeated
mirror-wise (OpenCV's BORDER_REFLECT101) over the whole plane, rotated by an angle and
shifted by an offset drawn from ``sim.seed`` -- so two seeds see different parts of the
photograph under the target and the vehicle. A per-seed gain and offset on the grey
levels (``GREY_GAIN``, ``GREY_SHIFT``) imitates the exposure of another day; the scenario's
``sim.ground_exposure`` scales it (a darker ground: wet soil, dusk; the robot stays black).

Scale: ``sim.ground_photo_m`` spans the photograph's own texture from finer than the robot
(6 m: gravel stones of a few cm) to its own scale and coarser (20-40 m: stones and tufts of
0.3-1.5 m, dark gaps between them).

Clutter (``sim.ground_clutter``, objects per m^2 times :data:`CLUTTER_PER_M2`; 0: none),
painted on the photograph in metres and drawn from ``sim.seed``: stones (ellipses 0.16-0.8 m,
transmittance 0.45-0.8), tufts (clusters of small blades), dark gaps (thin strokes 0.8-3 m
long, transmittance 0.3-0.6) and second dark objects as black as the robot (rectangles and
ellipses whose area is under 0.55 or over 1.8 times the 0.5 x 0.4 m robot's: a twin of the
robot cannot be told from it by any detector, so none is drawn). The robot stays the darkest
compact blob of its size: clutter of its size is lighter, clutter as dark is of another size
or elongated.

Sampling: a Gaussian pyramid (cv2.pyrDown) of the photograph; each frame is warped from the
level whose texel is closest (in log scale) to the ground footprint of one pixel at the
camera's height (``height / focal``), so a frame from 15 m is not aliased with 1 cm texels
and a frame from 1 m keeps the photograph's detail.

:func:`load_ground_photo` is the only place that reads a file: the photograph, through
``skimage.data`` (the core has no file access of its own).
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

PHOTOS = ("grass", "gravel", "brick", "moon")
PYRAMID_LEVELS = 7
GREY_GAIN = (0.85, 1.1)     # per-seed exposure: gain range ...
GREY_SHIFT = (-15.0, 15.0)  # ... and offset range (grey levels)
_SEED_TAG = 0x6F70
_CLUTTER_TAG = 0xC1A7
# per m^2 at ground_clutter = 1: stones, tufts, gaps, second dark objects
CLUTTER_PER_M2 = {"stone": 0.25, "tuft": 0.08, "gap": 0.06, "dark": 0.02}
DARK_AREA_M2 = ((0.03, 0.11), (0.36, 1.0))   # the robot's is 0.2 m^2: no twin
DARK_GREY = (12.0, 35.0)
SUBPIX = 4   # cv2 drawing's fractional bits: shapes placed to 1/16 texel


@lru_cache(maxsize=None)
def load_ground_photo(kind: str) -> np.ndarray:
    """The bundled grey photograph ``kind`` (uint8, read-only, cached per process)."""
    if kind not in PHOTOS:
        raise ValueError(f"unknown ground photograph {kind!r} (known: {', '.join(PHOTOS)})")
    import skimage.data   # lazy: only photographed-ground scenarios need it

    photo = np.ascontiguousarray(getattr(skimage.data, kind)(), np.uint8)
    photo.flags.writeable = False
    return photo


class PhotoGround:
    """One placement of a photograph on the ground."""

    def __init__(self, photo: np.ndarray, photo_m: float, seed: int, exposure: float = 1.0,
                 clutter: float = 0.0):
        rng = np.random.default_rng([seed, _SEED_TAG])
        angle, ox, oy = rng.uniform(0.0, 2.0 * math.pi), *rng.uniform(-photo_m, photo_m, 2)
        gain, shift = exposure * rng.uniform(*GREY_GAIN), rng.uniform(*GREY_SHIFT)
        base = np.clip(photo.astype(np.float32) * gain + shift, 0.0, 255.0)
        if clutter > 0.0:
            base = _paint_clutter(base, photo_m / photo.shape[1], clutter, exposure,
                                  np.random.default_rng([seed, _CLUTTER_TAG]))
        self.levels = [base]
        for _ in range(PYRAMID_LEVELS - 1):
            self.levels.append(cv2.pyrDown(self.levels[-1]))
        self.texel_m = photo_m / photo.shape[1]
        c, s = math.cos(angle), math.sin(angle)
        # level-0 texel (i, j, 1) -> ground (X, Y, 1)
        self.A0 = np.array([[self.texel_m * c, -self.texel_m * s, ox],
                            [self.texel_m * s, self.texel_m * c, oy], [0.0, 0.0, 1.0]])

    def level_for(self, footprint_m: float) -> int:
        ratio = max(footprint_m, 1e-9) / self.texel_m
        return int(min(max(round(math.log2(ratio)), 0), PYRAMID_LEVELS - 1)) if ratio > 1 else 0

    def warp(self, g_inv: np.ndarray, width: int, height: int, footprint_m: float) -> np.ndarray:
        """Float32 (height, width) image of the ground through ``g_inv`` (pixel -> ground)."""
        lvl = self.level_for(footprint_m)
        a = self.A0 @ np.diag([2.0 ** lvl, 2.0 ** lvl, 1.0])
        return cv2.warpPerspective(self.levels[lvl], np.linalg.inv(a) @ g_inv, (width, height),
                                   flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_REFLECT101)


def _paint_clutter(base: np.ndarray, texel_m: float, density: float, exposure: float,
                   rng: np.random.Generator) -> np.ndarray:
    """``base`` with the clutter of the module's docstring painted on (texel = ``texel_m``)."""
    area_m2 = base.shape[0] * base.shape[1] * texel_m ** 2
    shade = np.ones_like(base)          # transmittance: stones, tufts, gaps
    dark = np.zeros_like(base)          # coverage of the black objects
    scale = (1 << SUBPIX) / texel_m     # metres -> fixed-point texels

    def pt(x, y):
        return int(round(x * scale)), int(round(y * scale))

    def count(kind):
        return int(rng.poisson(CLUTTER_PER_M2[kind] * density * area_m2))

    side_m = base.shape[1] * texel_m
    for _ in range(count("stone")):
        a = math.exp(rng.uniform(math.log(0.08), math.log(0.4)))   # semi-axis, m
        b = a / rng.uniform(1.0, 2.0)
        x, y = rng.uniform(0.0, side_m, 2)
        cv2.ellipse(shade, pt(x, y), pt(a, b), float(rng.uniform(0, 180)), 0, 360,
                    float(rng.uniform(0.45, 0.8)), -1, cv2.LINE_AA, SUBPIX)
    for _ in range(count("tuft")):
        cx, cy = rng.uniform(0.0, side_m, 2)
        t = float(rng.uniform(0.5, 0.8))
        for _ in range(int(rng.integers(4, 11))):
            x, y = cx + rng.normal(0.0, 0.15), cy + rng.normal(0.0, 0.15)
            a = rng.uniform(0.03, 0.12)
            cv2.ellipse(shade, pt(x, y), pt(a, a / 3.0), float(rng.uniform(0, 180)), 0, 360,
                        t, -1, cv2.LINE_AA, SUBPIX)
    for _ in range(count("gap")):
        x, y = rng.uniform(0.0, side_m, 2)
        pts = [(x, y)]
        heading = rng.uniform(0.0, 2.0 * math.pi)
        for _ in range(int(rng.integers(2, 6))):
            heading += rng.normal(0.0, 0.5)
            step = rng.uniform(0.2, 0.6)
            x, y = x + step * math.cos(heading), y + step * math.sin(heading)
            pts.append((x, y))
        poly = np.array([pt(*p) for p in pts], np.int32).reshape(-1, 1, 2)
        width = max(1, int(round(rng.uniform(0.04, 0.15) / texel_m)))
        cv2.polylines(shade, [poly], False, float(rng.uniform(0.3, 0.6)), width, cv2.LINE_AA,
                      SUBPIX)
    for _ in range(count("dark")):
        lo, hi = DARK_AREA_M2[int(rng.integers(0, 2))]
        area = math.exp(rng.uniform(math.log(lo), math.log(hi)))
        aspect = rng.uniform(1.0, 1.6)
        a, b = math.sqrt(area * aspect), math.sqrt(area / aspect)   # full sides, m
        x, y = rng.uniform(0.0, side_m, 2)
        angle = float(rng.uniform(0, 180))
        if rng.random() < 0.5:
            box = cv2.boxPoints(((x * scale, y * scale), (a * scale, b * scale), angle))
            cv2.fillPoly(dark, [np.round(box).astype(np.int32)], 1.0, cv2.LINE_AA, SUBPIX)
        else:   # an ellipse of the same area: semi-axes a, b scaled by 2 / sqrt(pi)
            k = 1.0 / math.sqrt(math.pi)
            cv2.ellipse(dark, pt(x, y), pt(a * k, b * k), angle, 0, 360, 1.0, -1,
                        cv2.LINE_AA, SUBPIX)
    grey = float(rng.uniform(*DARK_GREY)) * exposure
    dark = np.clip(dark, 0.0, 1.0)
    return (base * shade * (1.0 - dark) + grey * dark).astype(np.float32)
