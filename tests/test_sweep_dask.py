"""``flatnav sweep`` on Dask ``distributed`` (flatnav_app/sweep.py): the embedded
LocalCluster, a running cluster started with Dask's own CLI (a worker SIGKILLed mid-campaign),
``--resume``; the same seeds give the same table on one worker or many.

Campaigns are small (6 runs of tests/fixtures/short.toml, 1-4 s each): the machine is shared.
"""
from __future__ import annotations

import csv
import json
import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path

import pytest

from flatnav_app import cli
from flatnav_app.sweep import _Table, sweep

SCENARIO = "tests/fixtures/short.toml"
RUNS, FIRST = 6, 0
DASK = str(Path(sys.executable).with_name("dask"))   # Dask's own CLI, of this venv

pytestmark = [pytest.mark.flight]


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def _workers(out):
    return {r["worker"] for r in _rows(out / "timing.csv")}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The campaign on one worker of the embedded LocalCluster: (folder, runs.csv bytes)."""
    out = tmp_path_factory.mktemp("ref")
    summary = sweep(SCENARIO, RUNS, 1, FIRST, out, progress=False)
    assert summary["runs"] == RUNS and summary["scheduler"] == "LocalCluster"
    return out, (out / "runs.csv").read_bytes()


def test_the_table_is_written_in_seed_order_as_the_rows_arrive(tmp_path):
    path = tmp_path / "runs.csv"
    table = _Table(path, 10)
    table.add({"seed": 12, "x": 2})
    assert path.read_text() == ""          # 10 and 11 are not in yet
    table.add({"seed": 10, "x": 0})
    assert [r["seed"] for r in _rows(path)] == ["10"]
    table.add({"seed": 11, "x": 1})
    assert [r["seed"] for r in _rows(path)] == ["10", "11", "12"]
    table.close()


@pytest.mark.timeout(600)
def test_two_local_workers_give_the_one_worker_table_row_for_row(reference, tmp_path):
    ref_out, ref_table = reference
    assert len(_workers(ref_out)) == 1
    out = tmp_path / "two"
    summary = sweep(SCENARIO, RUNS, 2, FIRST, out, progress=False)
    assert len(_workers(out)) == 2           # both workers flew runs
    assert all(w.startswith("tcp://127.0.0.1:") for w in _workers(out))   # loopback only
    assert (out / "runs.csv").read_bytes() == ref_table
    assert [int(r["seed"]) for r in _rows(out / "runs.csv")] == list(range(FIRST, FIRST + RUNS))
    assert summary["flown"] == RUNS and summary["jobs"] == 2


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cluster(spawn, tmp_path, workers: int, scheduler_env: dict | None = None):
    """``dask scheduler`` and ``workers`` ``dask worker`` processes on loopback, each stopped
    by pid at teardown (the ``spawn`` fixture): (address, {name: worker process})."""
    from distributed import Client

    address = f"tcp://127.0.0.1:{_free_port()}"
    env = dict(os.environ)
    spawn([DASK, "scheduler", "--host", "127.0.0.1", "--port", address.rpartition(":")[2],
           "--no-dashboard"], {**env, **(scheduler_env or {})})
    procs = {}
    for i in range(workers):
        # no nanny: the pid is the worker itself, so that a SIGKILL kills the worker
        procs[f"w{i}"] = spawn([DASK, "worker", address, "--nthreads", "1", "--no-dashboard",
                                "--no-nanny", "--host", "127.0.0.1", "--name", f"w{i}",
                                "--death-timeout", "60",
                                "--local-directory", str(tmp_path / f"w{i}")], env)
    with Client(address, timeout=60) as client:
        client.wait_for_workers(workers, timeout=60)
    return address, procs


def _kill_a_busy_worker(address, out: Path, procs: dict, killed: dict) -> None:
    """Once the first run is in, SIGKILL a worker that is flying a run; note which, and the
    seeds it held, in ``killed``."""
    from distributed import Client

    with Client(address, timeout=30) as client:
        deadline = time.monotonic() + 300
        while not any((out / "runs").glob("*.json")) and time.monotonic() < deadline:
            time.sleep(0.05)
        names = {a: w["name"] for a, w in client.scheduler_info()["workers"].items()}
        while time.monotonic() < deadline:
            busy = {a: keys for a, keys in client.processing().items() if keys}
            if busy:
                addr, keys = next(iter(busy.items()))
                procs[names[addr]].send_signal(signal.SIGKILL)
                killed.update(address=addr, seeds=[int(k.split("-")[2]) for k in keys])
                return
            time.sleep(0.05)


@pytest.mark.timeout(600)
@pytest.mark.parametrize("allowed_failures", [
    None,   # Dask's default (3): the scheduler reschedules the runs of the dead worker
    "0",    # the scheduler gives up at once (KilledWorker): the sweep submits them again
])
def test_a_running_cluster_from_the_dask_cli_finishes_with_a_worker_sigkilled(
        reference, spawn, tmp_path, allowed_failures):
    _, ref_table = reference
    env = ({} if allowed_failures is None
           else {"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": allowed_failures})
    address, procs = _cluster(spawn, tmp_path, 2, env)
    out, killed = tmp_path / "cli", {}
    killer = threading.Thread(target=_kill_a_busy_worker, args=(address, out, procs, killed))
    killer.start()
    try:
        summary = sweep(SCENARIO, RUNS, 1, FIRST, out, progress=False, scheduler=address)
    finally:
        killer.join(timeout=60)
    assert killed, "no worker was busy to be killed"
    assert any(p.poll() == -signal.SIGKILL for p in procs.values())
    assert summary["scheduler"] == address and summary["jobs"] == 2
    # every run once, the one-worker table row for row
    assert (out / "runs.csv").read_bytes() == ref_table
    timing = {int(r["seed"]): r["worker"] for r in _rows(out / "timing.csv")}
    assert sorted(timing) == list(range(FIRST, FIRST + RUNS))
    # a run the killed worker held was flown again by the other one
    assert any(timing[s] != killed["address"] for s in killed["seeds"])


@pytest.mark.timeout(600)
def test_resume_after_ctrl_c_flies_only_the_missing_seeds(reference, spawn, tmp_path, capsys):
    _, ref_table = reference
    out = tmp_path / "cut"
    argv = ["sweep", "--scenario", SCENARIO, "--runs", str(RUNS), "--seed", str(FIRST),
            "--jobs", "1", "--out", str(out), "--quiet"]
    # its own process group, as a terminal's foreground job: Ctrl-C reaches all of it
    proc = spawn([sys.executable, "-m", "flatnav_app.cli", *argv], dict(os.environ),
                 start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while len(list((out / "runs").glob("*.json"))) < 2 and time.monotonic() < deadline:
            assert proc.poll() is None, "the campaign ended before it was interrupted"
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=60) == 130
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    before = {f.name: (f.stat().st_mtime_ns, f.read_bytes()) for f in (out / "runs").glob("*.json")}
    assert 2 <= len(before) < RUNS
    # the same folder without --resume is refused
    assert cli.main(argv) == 2
    assert "--resume" in capsys.readouterr().err
    assert cli.main(["sweep", "--resume", str(out), "--jobs", "1", "--quiet"]) == 0
    # the done seeds were not flown again: their files untouched, the summary counts the rest
    assert {f.name: (f.stat().st_mtime_ns, f.read_bytes())
            for f in (out / "runs").glob("*.json") if f.name in before} == before
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == RUNS and summary["flown"] == RUNS - len(before)
    workers = {int(r["seed"]): r["worker"] for r in _rows(out / "timing.csv")}
    done = {int(name.split(".")[0]) for name in before}
    assert len({workers[s] for s in done} & {workers[s] for s in set(workers) - done}) == 0
    # and the table is the uninterrupted campaign's
    assert (out / "runs.csv").read_bytes() == ref_table


@pytest.mark.timeout(600)
def test_the_benchmark_of_a_campaign_per_worker_count_and_per_task(tmp_path, monkeypatch):
    """``flatnav bench``'s campaign rows (flatnav_app/bench_campaign.py), --quick, on the
    small scenario: one worker then two, one run each; then empty tasks."""
    from flatnav_app import bench_campaign as bc

    monkeypatch.setattr(bc, "CAMPAIGN_SCENARIO", SCENARIO)
    monkeypatch.setattr(bc, "EMPTY_TASKS", 40)
    monkeypatch.setattr(bc, "EMPTY_ROUND_TRIPS", 5)
    rows = {r["name"]: r for r in bc.bench_campaign(1, {"tmp": tmp_path, "quick": True})}
    assert list(rows) == ["campaign_1_workers", "campaign_2_workers", "campaign_task_overhead",
                          "campaign_task_round_trip"]   # no campaign_rows_differ: runs are pure
    one, two = rows["campaign_1_workers"], rows["campaign_2_workers"]
    assert (one["runs"], two["runs"]) == (1, 2)
    for r in (one, two):   # the rate is the runs over the campaign's own wall time
        seeds = range(bc.CAMPAIGN_SEED, bc.CAMPAIGN_SEED + r["runs"])
        folder = tmp_path / "campaign" / f"j{r['runs']}"
        summary = json.loads((folder / "summary.json").read_text())
        assert r["value"] == round(r["runs"] / summary["wall_s"] * 60.0, 1) > 0.0
        assert sorted(int(p.stem) for p in (folder / "runs").glob("*.json")) == list(seeds)
    assert "the same rows as on one worker" in two["detail"]
    assert rows["campaign_task_overhead"]["runs"] == 40
    assert 0.0 < rows["campaign_task_overhead"]["value"] < 1000.0   # ms: not seconds
    assert 0.0 < rows["campaign_task_round_trip"]["value"] < 1000.0
