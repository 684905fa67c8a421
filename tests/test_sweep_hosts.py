"""``flatnav sweep`` across machines: a Dask cluster on three hosts made of network namespaces
(tests/test_hosts.py's ``Hosts``: a bridge in a fourth namespace, 10.201.0.0/24), all
started with Dask's own CLI:

- ``r`` 10.201.0.1: ``dask scheduler``, and ``flatnav sweep --scheduler`` (the client);
- ``a`` 10.201.0.2 and ``b`` 10.201.0.3: one ``dask worker`` each (one thread, no nanny).

Once b has flown a run, b's worker is SIGKILLed (mid-campaign: it has its next run). The
table must hold every seed once, and be byte-identical to the one-worker LocalCluster's on
the test's own host. Teardown, even on failure: every process by pid, whatever is left in
the namespaces, then the namespaces.
"""
from __future__ import annotations

import csv
import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest

from flatnav_app.sweep import sweep
from test_hosts import made_hosts

pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]

SCENARIO = "tests/fixtures/short.toml"
RUNS, FIRST = 6, 0
PORT = 8786
DASK = str(Path(sys.executable).with_name("dask"))


@pytest.fixture
def hosts():
    yield from made_hosts("d")


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_a_three_host_cluster_gives_the_one_host_table_with_a_worker_sigkilled(hosts, tmp_path):
    ref = tmp_path / "ref"
    sweep(SCENARIO, RUNS, 1, FIRST, ref, progress=False)
    env = dict(os.environ)
    scheduler = f"tcp://{hosts.address('r')}:{PORT}"
    logs = {n: open(tmp_path / f"{n}.log", "w") for n in ("scheduler", "a", "b", "sweep")}
    try:
        hosts.popen("r", [DASK, "scheduler", "--host", hosts.address("r"), "--port", str(PORT),
                          "--no-dashboard"], env, logs["scheduler"])
        workers = {h: hosts.popen(h, [DASK, "worker", scheduler, "--nthreads", "1",
                                      "--no-dashboard", "--no-nanny", "--host",
                                      hosts.address(h), "--name", h, "--death-timeout", "60",
                                      "--local-directory", str(tmp_path / h)], env, logs[h])
                   for h in ("a", "b")}
        out = tmp_path / "hosts"
        t0 = time.monotonic()
        client = hosts.popen("r", [sys.executable, "-m", "flatnav_app.cli", "sweep",
                                   "--scheduler", scheduler, "--scenario", SCENARIO,
                                   "--runs", str(RUNS), "--seed", str(FIRST), "--out", str(out),
                                   "--quiet"], env, logs["sweep"])
        b_prefix = f"tcp://{hosts.address('b')}:"
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and client.poll() is None:
            if any(json.loads(f.read_text())["worker"].startswith(b_prefix)
                   for f in (out / "runs").glob("*.json")):
                break
            time.sleep(0.05)
        assert client.poll() is None, "the campaign ended before b's worker was killed"
        workers["b"].send_signal(signal.SIGKILL)
        assert client.wait(timeout=300) == 0, (tmp_path / "sweep.log").read_text()[-2000:]
        wall = time.monotonic() - t0
    finally:
        for f in logs.values():
            f.close()
    assert workers["b"].wait(timeout=10) == -signal.SIGKILL
    timing = {int(r["seed"]): r["worker"] for r in _rows(out / "timing.csv")}
    assert sorted(timing) == list(range(FIRST, FIRST + RUNS))        # every run once
    assert {w.rpartition(":")[0] for w in timing.values()} == {
        f"tcp://{hosts.address('a')}", f"tcp://{hosts.address('b')}"}   # both hosts flew
    assert (out / "runs.csv").read_bytes() == (ref / "runs.csv").read_bytes()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scheduler"] == scheduler and summary["jobs"] == 2
    ref_rpm = json.loads((ref / "summary.json").read_text())["runs_per_minute"]
    print(f"3-namespace cluster: {RUNS} runs in {wall:.1f} s (from the client's start, a "
          f"worker killed), {summary['runs_per_minute']} runs/min; one-worker LocalCluster: "
          f"{ref_rpm} runs/min")
