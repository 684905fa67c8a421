"""``flatnav bench``'s campaign rows: what a run costs on Dask and what a worker adds.

- runs per minute of ``flatnav sweep`` (:func:`flatnav_app.sweep.sweep`, the embedded
  ``LocalCluster``) against the number of workers, each worker flying the same number of
  runs; the cluster's start is in the wall time, as in a user's campaign. Beside it, the
  share of the workers' time spent flying (the runs' own seconds over workers x wall), and
  whether the seeds every campaign flew gave the same rows (they must: a run is pure);
- the scheduler's cost per task: tasks that do nothing, submitted all at once to one
  single-threaded worker (throughput), and one at a time (a task's round trip).

Hosts made of network namespaces are not benchmarked here (they need root and iproute2);
tests/test_sweep_hosts.py flies a campaign on them.
"""

from __future__ import annotations

import json
import os
import statistics
import time
from contextlib import ExitStack
from pathlib import Path

CAMPAIGN_SCENARIO = "gust"
CAMPAIGN_SEED = 1000
CAMPAIGN_WORKERS = (1, 2, 4)
CAMPAIGN_WORKERS_QUICK = (1, 2)
EMPTY_TASKS = 400      # submitted at once, for the throughput
EMPTY_ROUND_TRIPS = 50  # submitted one after the other, for the latency


def empty_task(i: int) -> int:
    """A task that does nothing: what the scheduler costs without a flight in it."""
    return i


def campaign_cost(workers: int, runs_per_worker: int, out: Path, scenario: str,
                  seed: int) -> dict:
    """One campaign of ``workers * runs_per_worker`` runs on ``workers`` local workers."""
    from flatnav_app.sweep import sweep

    runs = workers * runs_per_worker
    summary = sweep(scenario, runs, workers, seed, out, progress=False)
    done = [json.loads((out / "runs" / f"{s}.json").read_text())
            for s in range(seed, seed + runs)]
    flying_s = sum(d["task_s"] for d in done)
    return {"workers": workers, "runs": runs, "wall_s": summary["wall_s"],
            "runs_per_minute": runs / summary["wall_s"] * 60.0,
            "mean_run_s": flying_s / runs,
            "busy_share": flying_s / (workers * summary["wall_s"]),
            "rows": [d["row"] for d in done]}


def task_overhead(n_tasks: int, n_round_trips: int) -> dict:
    """Seconds per empty task on one single-threaded local worker: all at once, and one
    round trip at a time (median)."""
    from flatnav_app.sweep import RETRIES, _cluster

    with ExitStack() as stack:
        client = _cluster(1, RETRIES, None, stack)
        client.submit(empty_task, -1, pure=False).result()   # the worker warmed up
        t0 = time.perf_counter()
        client.gather(client.map(empty_task, range(n_tasks), pure=False))
        throughput = (time.perf_counter() - t0) / n_tasks
        trips = []
        for i in range(n_round_trips):
            t0 = time.perf_counter()
            client.submit(empty_task, i, pure=False).result()
            trips.append(time.perf_counter() - t0)
    return {"per_task_s": throughput, "round_trip_s": statistics.median(trips),
            "tasks": n_tasks, "round_trips": n_round_trips}


def bench_campaign(repeat: int, ctx: dict) -> list[dict]:
    """The rows: runs per minute per worker count, and the scheduler's cost per task."""
    from flatnav_app.bench import _row

    quick = ctx.get("quick", False)
    per_worker = 1 if quick else 3
    results = [campaign_cost(j, per_worker, ctx["tmp"] / "campaign" / f"j{j}",
                             CAMPAIGN_SCENARIO, CAMPAIGN_SEED)
               for j in (CAMPAIGN_WORKERS_QUICK if quick else CAMPAIGN_WORKERS)]
    one = results[0]
    same = all(r["rows"][:per_worker] == one["rows"] for r in results)
    rows = [_row(f"campaign_{r['workers']}_workers", r["runs_per_minute"], "runs/min", None,
                 None, r["runs"],
                 f"flatnav sweep --scenario {CAMPAIGN_SCENARIO} --jobs {r['workers']}: "
                 f"{r['runs']} runs from seed {CAMPAIGN_SEED} in {r['wall_s']:.1f} s, the "
                 f"cluster's start included; {r['runs_per_minute'] / one['runs_per_minute']:.2f}x "
                 f"the one worker's rate; a run {r['mean_run_s']:.2f} s on average, the workers "
                 f"flying {100 * r['busy_share']:.0f} % of the time ({os.cpu_count()} cores)"
                 + (f"; seeds {CAMPAIGN_SEED}-{CAMPAIGN_SEED + per_worker - 1} the same rows "
                    "as on one worker" if r is not one else ""), 1)
            for r in results]
    if not same:
        rows.append(_row("campaign_rows_differ", 1, "campaigns", None, False, len(results),
                         "a seed gave different rows on different worker counts: a run is "
                         "not pure", 0))
    cost = task_overhead(EMPTY_TASKS, EMPTY_ROUND_TRIPS)
    rows += [_row("campaign_task_overhead", cost["per_task_s"] * 1e3, "ms", None, None,
                  cost["tasks"], f"the scheduler's cost per task: {cost['tasks']} empty tasks "
                  "submitted at once to one single-threaded local worker, wall / tasks", 3),
             _row("campaign_task_round_trip", cost["round_trip_s"] * 1e3, "ms", None, None,
                  cost["round_trips"], "one empty task submitted and its result back, one "
                  "at a time, median", 3)]
    return rows
