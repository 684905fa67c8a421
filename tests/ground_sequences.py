"""Frame sequences over photographed ground for the vision tests (tests/test_ground_vision.py).

A vehicle hovers at an altitude over a target on one of the ground photographs, drifting
(slow random walk) and rocking (+-3 deg), 15 Hz frames with the renderer's noise, blur and
shadow; a share of the frames goes through the link's corruption, and a share is torn over
the target (the link's tearing model: the rows from above the target down shifted sideways,
with per-line jitter). The ground's clutter (``clutter``: ``sim.ground_clutter``) and the
camera's exposure drift (``drift``: the whole frame's gain swings by up to this fraction, a
4 s period, as an auto-exposure hunting) are options. Every frame goes through
:class:`flatnav.vision_pipeline.VisionPipeline`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flatnav.config import config_from_dict
from flatnav.sim.link_faults import LinkFaults
from flatnav.sim.render import Renderer, target_truth
from flatnav.state import VehicleState
from flatnav.vision_pipeline import VisionPipeline

try:   # a checkout before the whole-frame tear check (docs/vision.md, "Torn frames") has none
    from flatnav.tear_check import is_torn
except ImportError:
    is_torn = None


@dataclass
class SequenceResult:
    visible: int = 0          # clean frames with the target fully in view
    detected: int = 0         # ... of which detected
    max_err_px: float = 0.0   # largest distance of any detection (any frame) to the truth
    torn: int = 0             # torn frames with the target in view
    torn_detected: int = 0    # ... taken as detections
    corrupted_far: int = 0    # corrupted frames whose detection is > 3 px off
    clean_torn: int = 0       # visible clean frames the whole-frame tear check refuses
    far: int = 0              # detections (clean or corrupted frames) > 3 px off
    errors: list[float] = field(default_factory=list)   # every detection's error (not torn)


def tear(frame: np.ndarray, rng: np.random.Generator, r0: int) -> np.ndarray:
    """The link's tearing (flatnav.sim.link_faults): rows from r0 shifted, per-line jitter."""
    img = frame.copy()
    h, w = img.shape
    shift = int(rng.choice([-1, 1]) * rng.integers(4, w // 4 + 1))
    jitter = rng.integers(-3, 4, h - r0)
    for i, row in enumerate(range(r0, h)):
        img[row] = np.roll(frame[row], shift + int(jitter[i]))
    return img


def run_sequence(ground: str, seed: int, altitude: float = 15.0, frames: int = 82,
                 photo_m: float = 6.0, noise: float = 6.0, blur: float = 0.7,
                 corrupt_rate: float = 0.1, tear_rate: float = 0.1,
                 detector: str = "local", overrides: dict | None = None,
                 exposure: float = 1.0, clutter: float = 0.0,
                 drift: float = 0.0) -> SequenceResult:
    rng = np.random.default_rng([seed, 0x5E9])
    yaw_t = float(rng.uniform(-math.pi, math.pi))
    cfg = config_from_dict({
        "sim": {"ground": ground, "ground_photo_m": photo_m, "seed": seed,
                "image_noise_std": noise, "blur_sigma_px": blur, "ground_exposure": exposure,
                "ground_clutter": clutter},
        "target": {"xy": [float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5))], "yaw": yaw_t,
                   "length_m": 0.5, "width_m": 0.4},
        "vision": {"detector": detector, **(overrides or {})}})
    renderer = Renderer(cfg.camera, cfg.target, cfg.sim, cfg.vehicle)
    pipeline = VisionPipeline(cfg.vision, cfg.camera, cfg.target)
    half_x, half_y = 0.35 * altitude * 160 / 200, 0.35 * altitude * 120 / 200
    off = rng.uniform([-half_x, -half_y], [half_x, half_y])
    vel = np.zeros(2)
    yaw = float(rng.uniform(-math.pi, math.pi))
    phase = float(np.random.default_rng([seed, 0xD71F]).uniform(0.0, 2.0 * math.pi))  # own
    # stream: the sequence's other draws stay those of the seed without drift
    out = SequenceResult()
    for k in range(frames):
        t = k / cfg.camera.rate_hz
        vel = 0.9 * vel + rng.normal(0.0, 0.15, 2)
        off = np.clip(off + vel / cfg.camera.rate_hz, [-half_x, -half_y], [half_x, half_y])
        roll, pitch = (math.radians(3.0) * math.sin(1.3 * t + p) for p in (0.0, 1.0))
        state = VehicleState(t, cfg.target.xy[0] - off[0], cfg.target.xy[1] - off[1], altitude,
                             0.0, 0.0, 0.0, roll, pitch, yaw, 0.0, 0.0, 0.0)
        u, v, vis = target_truth(cfg.camera, cfg.target, state)
        img = renderer.render(state, np.random.default_rng([seed, k]))
        if drift:
            gain = 1.0 + drift * math.sin(2.0 * math.pi * t / 4.0 + phase)
            img = np.clip(img * gain, 0.0, 255.0).astype(np.uint8)
        kind = rng.random()
        torn = corrupted = False
        in_view = vis and 6 <= u <= cfg.camera.width - 7 and 6 <= v <= cfg.camera.height - 7
        if kind < tear_rate and in_view:
            img, torn = tear(img, rng, max(0, int(v) - int(rng.integers(5, 40)))), True
        elif kind < tear_rate + corrupt_rate:
            img, corrupted = LinkFaults.corrupt(img, rng), True
        msg = pipeline.process(img, t, altitude)
        det = msg is not None and msg.detected
        err = math.hypot(msg.u - u, msg.v - v) if det else 0.0
        if torn:
            out.torn += 1
            out.torn_detected += det
        elif corrupted:
            out.corrupted_far += det and err > 3.0
        elif in_view:
            out.visible += 1
            out.detected += det and err <= 3.0
            out.clean_torn += is_torn is not None and is_torn(img, cfg.vision)
        if det and not torn:
            out.max_err_px = max(out.max_err_px, err)
            out.far += err > 3.0
            out.errors.append(err)
    return out
