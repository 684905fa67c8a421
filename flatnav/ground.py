"""Photographed ground for the renderer (``sim.ground``): real photographs shipped inside
scikit-image's wheel (``skimage.data``: grass, gravel, brick -- bundled, no download),
laid on the plane z = 0.

Placement: the 512 x 512 photograph covers ``sim.ground_photo_m`` metres and is repeated
mirror-wise (OpenCV's BORDER_REFLECT101) over the whole plane, rotated by an angle and
shifted by an offset drawn from ``sim.seed`` -- so two seeds see different parts of the
photograph under the target and the vehicle. A per-seed gain and offset on the grey
levels (``GREY_GAIN``, ``GREY_SHIFT``) imitates the exposure of another day; the scenario's
``sim.ground_exposure`` scales it (a darker ground: wet soil, dusk; the robot stays black).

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

PHOTOS = ("grass", "gravel", "brick")
PYRAMID_LEVELS = 7
GREY_GAIN = (0.85, 1.1)     # per-seed exposure: gain range ...
GREY_SHIFT = (-15.0, 15.0)  # ... and offset range (grey levels)
_SEED_TAG = 0x6F70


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

    def __init__(self, photo: np.ndarray, photo_m: float, seed: int, exposure: float = 1.0):
        rng = np.random.default_rng([seed, _SEED_TAG])
        angle, ox, oy = rng.uniform(0.0, 2.0 * math.pi), *rng.uniform(-photo_m, photo_m, 2)
        gain, shift = exposure * rng.uniform(*GREY_GAIN), rng.uniform(*GREY_SHIFT)
        base = np.clip(photo.astype(np.float32) * gain + shift, 0.0, 255.0)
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
