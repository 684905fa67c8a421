"""``flatnav sweep``: a Monte-Carlo campaign of in-process missions.

Run i of ``--seed K`` flies the scenario with the disturbances of seed K + i
(:func:`flatnav.campaign.perturbed`, bounds in ``SweepConfig``); ``flatnav run --scenario S
--seed K+i`` flies it alone. The runs go to ``--jobs`` worker processes
(ProcessPoolExecutor), each a fresh lockstep ``run_inproc`` whose recording lives in a
temporary folder that is removed after its metrics are read, so the cost is the same for
every run: linear in N.

Outputs in ``--out``: ``runs.csv`` (one row per run: seed, draws, metrics, success),
``summary.json`` (success rate with its Wilson 95 % interval, error percentiles, runs per
minute, the worst runs and the commands that reproduce them), ``histograms.png`` and
``error_vs_disturbance.png``.
"""
from __future__ import annotations

import csv
import json
import math
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn
from scipy.stats import binomtest

from flatnav.campaign import perturbed, success

METRICS = ("phase", "phase_detail", "final_xy_m", "rms_xy_m", "max_xy_m", "rms_image_px",
           "vision_rms_px", "vision_max_px", "detection_rate_in_view", "max_missed_run_frames",
           "max_missed_run_tracking_frames", "max_tilt_deg",
           "saturated_commands", "failsafe_commands", "gap_max_growth_m", "gap_max_recovery_s",
           "wall_s")
PERCENTILES = (50, 90, 95, 99, 100)
WORST_SHOWN = 5


def run_one(scenario: str, seed: int) -> dict:
    """Fly run ``seed`` of ``scenario``; its row (seed, draws, metrics, success)."""
    from services.inproc import run_inproc
    from services.scenarios import load_scenario

    _, base = load_scenario(scenario)
    cfg, draws = perturbed(base, seed)
    with tempfile.TemporaryDirectory(prefix="flatnav-sweep-") as tmp:
        try:
            metrics = run_inproc(cfg, Path(tmp), progress=False)
        except RuntimeError as exc:   # a stalled or diverged mission is a failed run
            metrics = {"phase": "stalled", "phase_detail": str(exc)}
    row = {"seed": seed, **draws}
    row.update({k: metrics.get(k) for k in METRICS})
    row["success"] = success(cfg, metrics)
    return row


def _percentiles(values: list[float]) -> dict:
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    return {f"p{p}": float(np.percentile(a, p)) for p in PERCENTILES} if a.size else {}


def summarize(rows: list[dict], scenario: str, jobs: int, wall_s: float) -> dict:
    n, k = len(rows), sum(1 for r in rows if r["success"])
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson") if n else None
    worst = sorted(rows, key=lambda r: (r["success"], -(r["final_xy_m"] or math.inf)))
    return {
        "scenario": scenario, "runs": n, "successes": k,
        "success_rate": k / n if n else None,
        "success_ci95_wilson": [ci.low, ci.high] if ci else None,
        "final_xy_m": _percentiles([r["final_xy_m"] for r in rows]),
        "rms_xy_m": _percentiles([r["rms_xy_m"] for r in rows]),
        "max_xy_m": _percentiles([r.get("max_xy_m") for r in rows]),
        "vision_max_px": _percentiles([r["vision_max_px"] for r in rows]),
        "jobs": jobs, "wall_s": round(wall_s, 1),
        "runs_per_minute": round(60.0 * n / wall_s, 1) if wall_s > 0 else None,
        "worst": [{"seed": r["seed"], "success": r["success"], "phase": r["phase"],
                   "final_xy_m": r["final_xy_m"],
                   "max_missed_run_tracking_frames": r["max_missed_run_tracking_frames"],
                   "reproduce": f"flatnav run --inproc --scenario {scenario} --seed {r['seed']}"}
                  for r in worst[:WORST_SHOWN]],
    }


def _plots(rows: list[dict], out: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = np.array([r["success"] for r in rows], bool)
    final = np.array([np.nan if r["final_xy_m"] is None else r["final_xy_m"] for r in rows])
    rms = np.array([np.nan if r["rms_xy_m"] is None else r["rms_xy_m"] for r in rows])
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, data, label in ((axes[0], final, "final horizontal error [m]"),
                            (axes[1], rms, "RMS horizontal tracking error [m]")):
        ax.hist(data[np.isfinite(data)], bins=30, color="tab:blue")
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
    fig.tight_layout()
    hist = out / "histograms.png"
    fig.savefig(hist, dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8))
    gust_end = np.array([r["gust_start_s"] + r["gust_duration_s"] for r in rows], float)
    for ax, x, label in ((axes[0], [r["gust_force_n"] for r in rows], "gust horizontal peak [N]"),
                         (axes[1], gust_end, "gust end [s]"),
                         (axes[2], [r["image_noise_std"] for r in rows], "image noise std [grey]"),
                         (axes[3], [r["drop_rate"] for r in rows], "frame-loss rate")):
        x = np.asarray(x, float)
        ax.scatter(x[ok], final[ok], s=10, label="success")
        ax.scatter(x[~ok], final[~ok], s=14, color="tab:red", marker="x", label="failure")
        ax.set_xlabel(label)
        ax.set_ylabel("final horizontal error [m]")
    axes[0].legend()
    fig.tight_layout()
    scatter = out / "error_vs_disturbance.png"
    fig.savefig(scatter, dpi=110)
    plt.close(fig)
    return [hist, scatter]


def sweep(scenario: str, runs: int, jobs: int, seed: int, out: Path,
          progress: bool = True) -> dict:
    """Fly ``runs`` runs (seeds ``seed`` .. ``seed + runs - 1``); write and return the summary."""
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    t0 = time.perf_counter()
    columns = ("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
               TimeRemainingColumn())
    with ProcessPoolExecutor(max_workers=jobs) as pool, \
            Progress(*columns, console=Console(stderr=True), disable=not progress) as bar:
        task = bar.add_task(f"sweep {scenario}", total=runs)
        futures = [pool.submit(run_one, scenario, s) for s in range(seed, seed + runs)]
        for fut in as_completed(futures):
            rows.append(fut.result())
            bar.advance(task)
    wall = time.perf_counter() - t0
    rows.sort(key=lambda r: r["seed"])
    with open(out / "runs.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    summary = summarize(rows, scenario, jobs, wall)
    summary["plots"] = [p.name for p in _plots(rows, out)]
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def summary_text(s: dict) -> str:
    lo, hi = s["success_ci95_wilson"]
    lines = [f"sweep {s['scenario']}: {s['successes']} of {s['runs']} runs succeeded "
             f"({100 * s['success_rate']:.1f} %, Wilson 95 % interval "
             f"{100 * lo:.1f}-{100 * hi:.1f} %)",
             "  final_xy_m   " + "  ".join(f"{k} {v:.3f}" for k, v in s["final_xy_m"].items()),
             f"  {s['runs_per_minute']} runs/min with {s['jobs']} jobs ({s['wall_s']} s)",
             "  worst runs:"]
    lines += [f"    seed {w['seed']}: {w['phase']}, final {w['final_xy_m']}, success "
              f"{w['success']}  ->  {w['reproduce']}" for w in s["worst"]]
    return "\n".join(lines)
