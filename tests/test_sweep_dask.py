"""``flatnav sweep`` on Dask ``distributed`` (flatnav_app/sweep.py): the embedded
LocalCluster, a running cluster started with Dask's own CLI (a worker SIGKILLed mid-campaign),
``--resume``; the same seeds give the same table on one worker or many.

Campaigns are small (4 runs of tests/fixtures/short.toml, 1-4 s each): the machine is shared.
"""
from __future__ import annotations

import csv

import pytest

from flatnav_app.sweep import _Table, sweep

SCENARIO = "tests/fixtures/short.toml"
RUNS, FIRST = 4, 0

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
