"""``flatnav sweep``: a Monte-Carlo campaign of in-process missions, on Dask ``distributed``.

Run i of ``--seed K`` flies the scenario with the disturbances of seed K + i
(:func:`flatnav.campaign.perturbed`, bounds in ``SweepConfig``); ``flatnav run --scenario S
--seed K+i`` flies it alone. Each run is one seeded task, :func:`run_config` (a pure function
of the scenario's config and the seed, so the same seeds give the same table on one worker
or many), flown by a fresh lockstep ``run_inproc`` whose recording lives in a temporary
folder that is removed after its metrics are read: the cost is linear in N.

Where the tasks run (docs/campaigns.md):

- by default an embedded ``LocalCluster`` of ``--jobs`` worker processes, one thread each,
  its scheduler on 127.0.0.1 and no dashboard;
- with ``--scheduler tcp://HOST:PORT`` the workers of a running cluster (``dask scheduler``
  and ``dask worker`` started from Dask's own CLI, on as many hosts as wanted).

A task whose worker dies is rescheduled on another worker by the scheduler, up to its
``distributed.scheduler.allowed-failures`` (the embedded cluster sets it to ``--retries``);
past it (``KilledWorker``) the sweep submits the run again, ``--retries`` times. A task that
raises is retried ``--retries`` times by the scheduler (``submit(retries=)``). A run is pure,
so a run flown twice gives the same row: the table holds each seed once.

Outputs in ``--out``, written as the results arrive: ``runs/SEED.json`` (one file per run,
its row and its wall time), ``runs.csv`` (one row per run: seed, draws, metrics, success;
in seed order, each row appended as soon as the runs before it are in), and at the end
``timing.csv`` (seed, wall time, worker), ``summary.json`` (success rate with its Wilson
95 % interval, error percentiles, runs per minute, the worst runs and the commands that
reproduce them), ``histograms.png`` and ``error_vs_disturbance.png``. ``campaign.json`` and
``scenario.json`` (the scenario's whole config) say what the campaign is, so that
``--resume DIR`` finishes an interrupted one: it flies only the seeds without a
``runs/SEED.json``.
"""
from __future__ import annotations

import csv
import json
import logging
import math
import os
import shutil
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn
from scipy.stats import binomtest

from flatnav.campaign import perturbed, success
from flatnav.config import Config

METRICS = ("phase", "phase_detail", "robot", "final_xy_m", "rms_xy_m", "max_xy_m", "rms_image_px",
           "vision_rms_px", "vision_max_px", "detection_rate_in_view", "max_missed_run_frames",
           "max_missed_run_tracking_frames", "max_tilt_deg", "max_range_m", "plan_target_m",
           "saturated_commands", "failsafe_commands", "gap_max_growth_m", "gap_max_recovery_s")
PERCENTILES = (50, 90, 95, 99, 100)
RETRIES = 3                 # a run whose worker died, or that raised, is flown again this often
CONNECT_TIMEOUT_S = 30.0    # to reach the scheduler of --scheduler, and for its first worker
WORST_SHOWN = 5


def run_config(base: Config, seed: int) -> dict:
    """Fly run ``seed`` of the scenario ``base``; its row (seed, draws, metrics, success, and
    ``wall_s``). Pure but for ``wall_s``: a function of ``base`` and ``seed`` only."""
    from services.inproc import run_inproc

    cfg, draws = perturbed(base, seed)
    with tempfile.TemporaryDirectory(prefix="flatnav-sweep-") as tmp:
        try:
            metrics = run_inproc(cfg, Path(tmp), progress=False)
        except RuntimeError as exc:   # a stalled or diverged mission is a failed run
            metrics = {"phase": "stalled", "phase_detail": str(exc)}
    row = {"seed": seed, **draws}
    row.update({k: metrics.get(k) for k in METRICS})
    row["success"] = success(cfg, metrics)
    row["wall_s"] = metrics.get("wall_s")
    return row


def run_one(scenario: str, seed: int) -> dict:
    """Fly run ``seed`` of ``scenario`` (a name or a path); its row, as :func:`run_config`."""
    from services.scenarios import load_scenario

    return run_config(load_scenario(scenario)[1], seed)


def _percentiles(values: list[float]) -> dict:
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    return {f"p{p}": float(np.percentile(a, p)) for p in PERCENTILES} if a.size else {}


def summarize(rows: list[dict], scenario: str, jobs: int, wall_s: float,
              flown: list[int] | None = None) -> dict:
    """The campaign's figures; ``flown``: the seeds flown in ``wall_s`` (default: all rows;
    fewer after ``--resume``), for the runs per minute."""
    n, k = len(rows), sum(1 for r in rows if r["success"])
    m = n if flown is None else len(flown)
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
        "plan_target_m": _percentiles([r.get("plan_target_m") for r in rows]),
        "jobs": jobs, "wall_s": round(wall_s, 1), "flown": m,
        "runs_per_minute": round(60.0 * m / wall_s, 1) if wall_s > 0 and m else None,
        "worst": [{"seed": r["seed"], "success": r["success"], "phase": r["phase"],
                   "final_xy_m": r["final_xy_m"], "plan_target_m": r.get("plan_target_m"),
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


class CampaignError(ValueError):
    """An output folder that does not hold the campaign asked for (or holds another one)."""


class RunFailed(RuntimeError):
    """A run that could not be flown (it raised, or its workers died) after its retries."""


def campaign_of(out: Path) -> dict | None:
    """The campaign recorded in ``out`` (campaign.json), or None."""
    path = out / "campaign.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except ValueError as exc:
        raise CampaignError(f"{path}: not a campaign record: {exc}") from None


def done_seeds(out: Path, first: int, runs: int) -> dict[int, dict]:
    """The results already in ``out/runs`` of the seeds ``first`` .. ``first + runs - 1``."""
    done = {}
    for seed in range(first, first + runs):
        path = out / "runs" / f"{seed}.json"
        if path.is_file():
            result = json.loads(path.read_text())
            if result["row"]["seed"] != seed:
                raise CampaignError(f"{path}: holds seed {result['row']['seed']}")
            done[seed] = result
    return done


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".part")
    tmp.write_text(text)
    os.replace(tmp, path)


class _Table:
    """runs.csv in seed order: a row is appended as soon as every run before it is in."""

    def __init__(self, path: Path, first: int):
        self.path, self.next, self.pending = path, first, {}
        self.file, self.writer = open(path, "w", newline=""), None

    def add(self, row: dict) -> None:
        self.pending[row["seed"]] = row
        while self.next in self.pending:
            row = self.pending.pop(self.next)
            if self.writer is None:
                self.writer = csv.DictWriter(self.file, fieldnames=list(row))
                self.writer.writeheader()
            self.writer.writerow(row)
            self.next += 1
        self.file.flush()

    def close(self) -> None:
        self.file.close()


def _cluster(jobs: int, retries: int, scheduler: str | None, stack: ExitStack):
    """A Dask client: on the running cluster at ``scheduler``, or on an embedded LocalCluster
    of ``jobs`` single-threaded worker processes, loopback only, no dashboard."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        client = stack.enter_context(Client(scheduler, timeout=CONNECT_TIMEOUT_S))
        client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)   # else the campaign would hang
        return client
    stack.enter_context(dask.config.set({"distributed.scheduler.allowed-failures": retries}))
    cluster = stack.enter_context(LocalCluster(
        n_workers=jobs, threads_per_worker=1, processes=True, host="127.0.0.1",
        scheduler_port=0, dashboard_address=None, worker_dashboard_address=None,
        # the scheduler's HTTP routes (/health) start anyway: on a free loopback port, not 8787
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}, silence_logs=logging.ERROR))
    return stack.enter_context(Client(cluster, timeout=CONNECT_TIMEOUT_S))


def _fly(base: Config, seed: int) -> dict:
    """The task: run ``seed``'s row, its wall time and the worker that flew it."""
    try:
        from distributed import get_worker
        worker = get_worker().address
    except ValueError:   # called outside a worker
        worker = None
    t0 = time.perf_counter()
    row = run_config(base, seed)
    return {"row": row, "wall_s": row.pop("wall_s"), "task_s": time.perf_counter() - t0,
            "worker": worker}


def sweep(scenario: str, runs: int, jobs: int, seed: int, out: Path,
          progress: bool = True, scheduler: str | None = None, resume: bool = False,
          retries: int | None = None) -> dict:
    """Fly ``runs`` runs (seeds ``seed`` .. ``seed + runs - 1``) on Dask; write and return the
    summary. ``resume``: ``out`` holds this campaign, interrupted: fly only its missing seeds
    (the config flown is the one recorded in ``out/scenario.json``)."""
    from dask.base import tokenize
    from distributed import KilledWorker, as_completed

    from flatnav.config import config_to_dict
    from services.scenarios import load_scenario

    retries = RETRIES if retries is None else retries
    out.mkdir(parents=True, exist_ok=True)
    record = campaign_of(out)
    if resume:
        want = {"scenario": scenario, "first_seed": seed, "runs": runs}
        if record is None or any(record.get(k) != v for k, v in want.items()):
            raise CampaignError(f"{out} does not hold the campaign {want} (it holds {record})")
        _, base = load_scenario(str(out / "scenario.json"))
        done = done_seeds(out, seed, runs)
    else:
        _, base = load_scenario(scenario)
        shutil.rmtree(out / "runs", ignore_errors=True)
        _write_atomic(out / "scenario.json", json.dumps(config_to_dict(base), indent=1) + "\n")
        _write_atomic(out / "campaign.json", json.dumps(
            {"scenario": scenario, "first_seed": seed, "runs": runs}, indent=1) + "\n")
        done = {}
    (out / "runs").mkdir(exist_ok=True)
    token = tokenize(config_to_dict(base))
    todo = [s for s in range(seed, seed + runs) if s not in done]
    table = _Table(out / "runs.csv", seed)
    for s in sorted(done):
        table.add(dict(done[s]["row"]))
    t0 = time.perf_counter()
    columns = ("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
               TimeRemainingColumn())
    try:
        with ExitStack() as stack:
            bar = stack.enter_context(Progress(*columns, console=Console(stderr=True),
                                               disable=not progress))
            task = bar.add_task(f"sweep {scenario}", total=runs, completed=len(done))
            client = _cluster(jobs, retries, scheduler, stack) if todo else None
            workers = (sum(w["nthreads"] for w in client.scheduler_info()["workers"].values())
                       if client else 0)

            def submit(s: int, attempt: int = 0):
                key = f"flatnav-run-{s}-{token}" + (f"-again{attempt}" if attempt else "")
                return client.submit(_fly, base, s, key=key, retries=retries, pure=False)

            first = [submit(s) for s in todo]
            futures = {f.key: (s, 0) for f, s in zip(first, todo)}   # key: (seed, attempt)
            stream = as_completed(first, with_results=True, raise_errors=False)
            del first
            for fut, result in stream:
                s, attempt = futures.pop(fut.key)
                if fut.status == "error":
                    error = fut.exception()
                    # the scheduler gave up after its allowed-failures (workers that died
                    # flying it): submit it again, --retries times; a run that raised has
                    # had its retries on the scheduler already
                    if isinstance(error, KilledWorker) and attempt < retries:
                        again = submit(s, attempt + 1)
                        futures[again.key] = (s, attempt + 1)
                        stream.add(again)
                        fut.release()
                        continue
                    raise RunFailed(f"run {s} failed after {retries} retries: "
                                    f"{type(error).__name__}: {error}") from error
                _write_atomic(out / "runs" / f"{s}.json", json.dumps(result) + "\n")
                done[s] = result
                table.add(dict(result["row"]))
                bar.advance(task)
                fut.release()
    finally:
        table.close()
    wall = time.perf_counter() - t0
    rows = [done[s]["row"] for s in range(seed, seed + runs)]
    with open(out / "timing.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(("seed", "wall_s", "worker"))
        writer.writerows((s, done[s]["wall_s"], done[s]["worker"]) for s in range(seed, seed + runs))
    summary = summarize(rows, scenario, workers if scheduler else jobs, wall, flown=todo)
    summary["scheduler"] = scheduler or "LocalCluster"
    summary["plots"] = [p.name for p in _plots(rows, out)]
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def summary_text(s: dict) -> str:
    lo, hi = s["success_ci95_wilson"]
    lines = [f"sweep {s['scenario']}: {s['successes']} of {s['runs']} runs succeeded "
             f"({100 * s['success_rate']:.1f} %, Wilson 95 % interval "
             f"{100 * lo:.1f}-{100 * hi:.1f} %)",
             "  final_xy_m   " + "  ".join(f"{k} {v:.3f}" for k, v in s["final_xy_m"].items()),
             "  plan_target_m " + "  ".join(f"{k} {v:.3f}"
                                           for k, v in s.get("plan_target_m", {}).items()),
             f"  {s['runs_per_minute']} runs/min with {s['jobs']} worker threads on "
             f"{s.get('scheduler', 'LocalCluster')} ({s['wall_s']} s"
             + (f"; {s['flown']} runs flown now, {s['runs'] - s['flown']} before)"
                if s.get("flown", s["runs"]) != s["runs"] else ")"),
             "  worst runs:"]
    lines += [f"    seed {w['seed']}: {w['phase']}, final {w['final_xy_m']}, plan's target "
              f"{w.get('plan_target_m')}, success {w['success']}  ->  {w['reproduce']}"
              for w in s["worst"]]
    return "\n".join(lines)
