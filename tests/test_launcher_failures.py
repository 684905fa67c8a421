"""What the launcher does when a service misbehaves: a crash loop, a service that ignores
SIGTERM, a launcher killed with SIGKILL, a recorder whose file cannot grow."""
import os
import resource
import signal
import subprocess
import textwrap

import pytest
import yaml

from conftest import FIXTURES, ROOT, flatnav_argv, processes_with, unique_prefix, wait_until
from services.manifest import DEFAULT_MANIFEST, load_manifest
from services.mcap_log import read_log
from services.scenarios import load_scenario

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]
SHORT = str(FIXTURES / "short.toml")

MISBEHAVING = {
    # exits with code 1 as soon as it is built: a crash loop
    "crasher": '''
        class Node:
            def __init__(self, cfg, bus):
                raise SystemExit(1)
    ''',
    # ignores SIGTERM once running (the runtime's handler is replaced)
    "stubborn": '''
        import signal

        class Node:
            def __init__(self, cfg, bus):
                signal.signal(signal.SIGTERM, signal.SIG_IGN)
    ''',
    # its driver takes 7 s to finish once stopped (past the runtime's STUCK_DUMP_S)
    "stuck": '''
        import time

        class Node:
            def __init__(self, cfg, bus):
                pass

        class Driver:
            def __init__(self, ctx, bus, node):
                pass

            def poll(self, now):
                return None

            def finish(self):
                time.sleep(7.0)
    ''',
}


@pytest.fixture
def misbehaving(tmp_path, monkeypatch):
    """make(name) -> a manifest with the default nodes and the misbehaving node ``name``."""
    def make(name):
        pkg = tmp_path / "pkgs" / f"{name}_svc"
        pkg.mkdir(parents=True)
        (pkg / "__init__.py").write_text("")
        (pkg / "node.py").write_text(textwrap.dedent(MISBEHAVING[name]))
        (pkg / "__main__.py").write_text(
            f"import sys\nfrom services.runtime import main\nsys.exit(main({name!r}))\n")
        data = yaml.safe_load(DEFAULT_MANIFEST.read_text())
        data["nodes"][name] = {"node": f"{name}_svc.node:Node", "module": f"{name}_svc",
                               "inputs": ["sim/state"], "restart": 2}
        if "class Driver" in MISBEHAVING[name]:
            data["nodes"][name]["driver"] = f"{name}_svc.node:Driver"
        path = tmp_path / f"{name}.yml"
        path.write_text(yaml.safe_dump(data))
        monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(tmp_path / "pkgs"), str(ROOT)]))
        return load_manifest(path)
    return make


def _run(manifest, out, monkeypatch, **constants):
    from services import launcher

    prefix = unique_prefix()
    monkeypatch.setenv("FLATNAV_PREFIX", prefix)
    for name, value in constants.items():
        monkeypatch.setattr(launcher, name, value)
    _, cfg = load_scenario(SHORT)
    return prefix, lambda: launcher.run_zenoh(cfg, SHORT, out, progress=False,
                                              manifest=manifest)


def test_a_crash_loop_beyond_the_restart_limit_ends_with_a_clear_message(
        misbehaving, tmp_path, monkeypatch):
    from services.launcher import LaunchError

    prefix, fly = _run(misbehaving("crasher"), tmp_path, monkeypatch)
    with pytest.raises(LaunchError) as err:
        fly()
    assert str(err.value) == (f"crasher exited with code 1 and was restarted 2 times already; "
                              f"see {tmp_path / 'crasher'}.log")
    assert (tmp_path / "crasher.log").read_text().count("SystemExit") == 0   # a clean exit
    assert wait_until(lambda: processes_with(prefix) == [], 10.0)


def test_a_service_that_ignores_sigterm_is_killed_after_the_grace_period(
        misbehaving, tmp_path, monkeypatch, caplog):
    prefix, fly = _run(misbehaving("stubborn"), tmp_path, monkeypatch, STOP_TIMEOUT_S=1.0)
    metrics = fly()
    assert metrics["phase"] == "done"
    assert "did not stop on SIGTERM: killing it" in caplog.text
    assert wait_until(lambda: processes_with(prefix) == [], 10.0)


def test_a_service_stuck_after_sigterm_writes_where_to_its_log(misbehaving, tmp_path,
                                                              monkeypatch):
    from services.runtime import STUCK_DUMP_S

    prefix, fly = _run(misbehaving("stuck"), tmp_path, monkeypatch)
    assert fly()["phase"] == "done"
    log = (tmp_path / "stuck.log").read_text()
    assert f"Timeout (0:00:{STUCK_DUMP_S:02.0f})!" in log
    assert "in finish" in log.split("Timeout")[1], log   # the stack of the stuck driver
    assert wait_until(lambda: processes_with(prefix) == [], 10.0)


def test_the_children_die_with_a_sigkilled_launcher(tmp_path, spawn):
    prefix = unique_prefix()
    env = {k: v for k, v in os.environ.items() if not k.startswith("ZENOH_")}
    env["FLATNAV_PREFIX"] = prefix
    launcher = spawn(flatnav_argv("run", "--realtime", "--scenario", SHORT, "--out",
                                  str(tmp_path), "--quiet"), env,
                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sim_log = tmp_path / "sim.log"
    assert wait_until(lambda: sim_log.exists() and "starting" in sim_log.read_text(), 60.0)
    children = [p for p in processes_with(prefix) if p != launcher.pid]
    from services.manifest import load_manifest

    # the router, its warm spare and every node of the flight
    assert len(children) == 2 + len(load_manifest().names), children
    launcher.send_signal(signal.SIGKILL)
    launcher.wait(10)
    assert wait_until(lambda: processes_with(prefix) == [], 15.0), processes_with(prefix)


def test_a_recorder_whose_file_cannot_grow_reports_it_and_the_flight_goes_on(
        tmp_path, monkeypatch):
    from services import launcher

    limit = 2_000_000   # bytes: a few seconds of the flight (frames are 100 kB each)
    spawn = launcher.Launcher._spawn

    def spawn_limited(self, name):
        spawn(self, name)
        if name == "recorder":
            resource.prlimit(self.children[name].proc.pid, resource.RLIMIT_FSIZE, (limit, limit))

    monkeypatch.setattr(launcher.Launcher, "_spawn", spawn_limited)
    prefix, fly = _run(None, tmp_path, monkeypatch)
    metrics = fly()
    assert metrics["phase"] == "done" and metrics["restarts"] == {}
    log = (tmp_path / "recorder.log").read_text()
    assert log.count("cannot grow") == 1 and "File too large" in log
    recording = read_log(tmp_path / "flight.mcap")
    assert (tmp_path / "flight.mcap").stat().st_size <= limit
    assert len(recording.records) > 100   # what was written before reads back
    assert wait_until(lambda: processes_with(prefix) == [], 10.0)
