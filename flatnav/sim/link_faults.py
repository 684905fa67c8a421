"""Faults of the experiment's analogue 2.4 GHz video link (section 5: "the analogue
transmission of the live streaming is sometimes very noisy").

Per frame, from a generator seeded by (seed, frame index) -- so the decision for
a frame does not depend on which frames were asked before (replay-safe):

* dropped with probability ``SimConfig.drop_rate``;
* otherwise corrupted with probability ``SimConfig.corrupt_rate``;
* forced runs of ``drop_burst_frames`` lost frames starting every
  ``drop_burst_every_s`` seconds (frame index k at k / rate_hz seconds; the first
  run starts at ``drop_burst_every_s``, not at 0).

``corrupt`` imitates analogue corruption: horizontal bands of snow, line
tearing (a block of rows shifted sideways, with per-line jitter), a brightness
flash or dip (gain and offset over the frame or its lower part). The result is always
a valid image of the input's shape and dtype (uint8).
"""

from __future__ import annotations

import numpy as np

from flatnav.config import SimConfig

_SEED_TAG = 0x11F4


class LinkFaults:
    """Fault schedule of one video link; ``seed`` defaults to ``cfg.seed``."""

    def __init__(self, cfg: SimConfig, rate_hz: float, seed: int | None = None):
        self.cfg = cfg
        self.seed = cfg.seed if seed is None else seed
        self.burst_period = max(1, round(cfg.drop_burst_every_s * rate_hz))

    def in_burst(self, frame_index: int) -> bool:
        b, p = self.cfg.drop_burst_frames, self.burst_period
        return b > 0 and frame_index >= p and frame_index % p < b

    def decide(self, frame_index: int) -> tuple[bool, bool]:
        """(dropped, corrupted) for frame ``frame_index``; never both."""
        r_drop, r_corrupt = np.random.default_rng([self.seed, _SEED_TAG, frame_index]).random(2)
        if self.in_burst(frame_index) or r_drop < self.cfg.drop_rate:
            return True, False
        return False, bool(r_corrupt < self.cfg.corrupt_rate)

    @staticmethod
    def corrupt(frame: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A corrupted copy of a mono8 frame: one to three of snow bands, tearing, flash."""
        img = frame.astype(np.int16)
        h, w = img.shape
        kinds = rng.permutation(3)[:rng.integers(1, 4)]
        for kind in kinds:
            if kind == 0:   # bands of snow: noisy rows, partly mixed with the picture
                for _ in range(rng.integers(1, 4)):
                    r0 = int(rng.integers(0, h))
                    r1 = min(h, r0 + int(rng.integers(2, max(3, h // 6))))
                    snow = rng.integers(0, 256, (r1 - r0, w))
                    mix = rng.uniform(0.5, 1.0)
                    img[r0:r1] = (mix * snow + (1.0 - mix) * img[r0:r1]).astype(np.int16)
            elif kind == 1:   # tearing: rows below r0 shifted sideways, jittering line by line
                r0 = int(rng.integers(0, h - 1))
                shift = int(rng.integers(-w // 4, w // 4 + 1))
                tear_rows(img, r0, shift, rng.integers(-3, 4, h - r0))
            else:   # brightness flash or dip (sync loss / AGC), whole frame or its lower part
                r0 = int(rng.integers(0, h // 2)) if rng.random() < 0.5 else 0
                img[r0:] = img[r0:] * rng.uniform(0.7, 1.6) + rng.uniform(-30.0, 60.0)
        return np.clip(img, 0, 255).astype(np.uint8)


def tear_rows(img: np.ndarray, r0: int, shift: int, jitter: np.ndarray) -> None:
    """The link's line tearing, in place: row r0 + i (to the bottom) rolled sideways by
    ``shift + jitter[i]`` px (``corrupt``'s kind 1 draws ``jitter`` in -3..3)."""
    for i, row in enumerate(range(r0, img.shape[0])):
        img[row] = np.roll(img[row], shift + int(jitter[i]))
