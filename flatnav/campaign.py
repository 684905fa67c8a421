"""Random disturbances of one campaign run (``flatnav sweep``, ``flatnav run --seed``).

Pure: a run's configuration is a function of the scenario's and the run's seed only, so
``flatnav run --scenario S --seed K`` flies run K of any ``flatnav sweep --scenario S``
alone. The draws (uniform within the bounds of ``SweepConfig``, config.py):

- the target's first image position: the target moves on the ground by up to
  ``target_shift_px`` * altitude / focal (any direction), so the mission's first detection
  (the path's start) moves as much in the image;
- the take-off point: up to ``start_shift_m`` (any direction);
- the gust: horizontal peak force and direction, vertical force, start, duration;
- image noise, frame-loss rate, the ground texture (``sim.ground``), and when their ranges
  are set the photograph's width and the clutter's density (``sim.ground_photo_m``,
  ``sim.ground_clutter``; else the scenario's);
- with ``command_gap_s`` not (0, 0): a command-link gap (``faults.command_gaps``), its
  length and start, drawn after the rest so that the other draws of a seed stay the same;
- with ``video_latency_s`` not (0, 0): a window of late frames (``faults.video_latencies``),
  its start, length, latency and jitter, drawn after the gap, for the same reason;
- ``sim.seed`` = the run's seed (terrain placement, per-frame noise, link faults).
"""
from __future__ import annotations

import math

import msgspec
import numpy as np

from flatnav.config import CommandGap, Config, VideoLatency

_SEED_TAG = 0xCA4B


def success(cfg: Config, metrics: dict) -> bool:
    """Mission done, the plan made for the right target, and the final horizontal error and
    the longest run of frames without a detection while the plan is flown (the target in
    view) within ``cfg.sweep``'s bounds. Without the plan's target (``plan_target_m``) a
    flight to a wrong blob that tracked its path would count."""
    sw = cfg.sweep
    final, target = metrics.get("final_xy_m"), metrics.get("plan_target_m")
    gap_s = metrics.get("max_missed_run_tracking_frames", 0) / cfg.camera.rate_hz
    return (metrics.get("phase") == "done" and final is not None
            and final <= sw.success_final_xy_m and gap_s <= sw.success_lost_s
            and target is not None and target <= sw.success_plan_target_m)


def perturbed(cfg: Config, seed: int) -> tuple[Config, dict]:
    """(configuration of run ``seed``, the drawn values by name)."""
    sw = cfg.sweep
    rng = np.random.default_rng([seed, _SEED_TAG])

    def uniform(bounds: tuple[float, float]) -> float:
        return float(rng.uniform(bounds[0], bounds[1]))

    def polar(radius: float) -> tuple[float, float]:
        r, a = radius * math.sqrt(rng.random()), rng.uniform(0.0, 2.0 * math.pi)
        return r * math.cos(a), r * math.sin(a)

    m = cfg.mission
    shift_m = sw.target_shift_px * m.altitude_m / cfg.camera.focal_px
    tdx, tdy = polar(shift_m)
    sdx, sdy = polar(sw.start_shift_m)
    force, direction = uniform(sw.gust_force_n), float(rng.uniform(0.0, 2.0 * math.pi))
    fz = uniform(sw.gust_vertical_n)
    g_start, g_len = uniform(sw.gust_start_s), uniform(sw.gust_duration_s)
    noise, drop = uniform(sw.image_noise_std), uniform(sw.drop_rate)
    ground = sw.grounds[int(rng.integers(0, len(sw.grounds)))]
    # drawn last, when set: the earlier draws of a seed stay what they were before these existed
    photo_m = cfg.sim.ground_photo_m if sw.ground_photo_m is None else uniform(sw.ground_photo_m)
    clutter = cfg.sim.ground_clutter if sw.ground_clutter is None else uniform(sw.ground_clutter)
    draws = {"target_dx_m": tdx, "target_dy_m": tdy, "start_dx_m": sdx, "start_dy_m": sdy,
             "gust_force_n": force, "gust_dir_deg": math.degrees(direction), "gust_z_n": fz,
             "gust_start_s": g_start, "gust_duration_s": g_len, "image_noise_std": noise,
             "drop_rate": drop, "ground": ground, "ground_photo_m": photo_m,
             "ground_clutter": clutter}
    gust = msgspec.structs.replace(cfg.sim.gust, start_s=g_start, duration_s=g_len,
                                   force_n=(force * math.cos(direction),
                                            force * math.sin(direction), fz))
    sim = msgspec.structs.replace(cfg.sim, seed=int(seed), image_noise_std=noise,
                                  drop_rate=drop, ground=ground, gust=gust,
                                  ground_photo_m=photo_m, ground_clutter=clutter)
    target = msgspec.structs.replace(cfg.target, xy=(cfg.target.xy[0] + tdx,
                                                     cfg.target.xy[1] + tdy))
    mission = msgspec.structs.replace(m, start_xy=(m.start_xy[0] + sdx, m.start_xy[1] + sdy))
    faults = cfg.faults
    if sw.command_gap_s[1] > 0.0:
        gap = CommandGap(start_s=uniform(sw.command_gap_start_s),
                         duration_s=max(uniform(sw.command_gap_s), 1e-3))
        draws.update(command_gap_start_s=gap.start_s, command_gap_s=gap.duration_s)
        faults = msgspec.structs.replace(faults, command_gaps=(*faults.command_gaps, gap))
    if sw.video_latency_s[1] > 0.0:
        late = VideoLatency(start_s=uniform(sw.video_latency_start_s),
                            duration_s=max(uniform(sw.video_latency_duration_s), 1e-3),
                            latency_s=uniform(sw.video_latency_s),
                            jitter_s=uniform(sw.video_jitter_s))
        draws.update(video_latency_start_s=late.start_s, video_latency_duration_s=late.duration_s,
                     video_latency_s=late.latency_s, video_jitter_s=late.jitter_s)
        faults = msgspec.structs.replace(faults,
                                         video_latencies=(*faults.video_latencies, late))
    return msgspec.structs.replace(cfg, sim=sim, target=target, mission=mission,
                                   faults=faults), draws
