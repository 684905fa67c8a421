"""The dataflow manifest: its checks, what derives from it, and a new node added by one entry.

The new node (``heartbeat``: a package written to a temporary folder, one manifest entry
and nothing else) must run in process and over Zenoh as its own process, be waited for by
the sim, be recorded, and get a docker compose service.
"""
import os
import textwrap

import pytest
import yaml

from prerequisites import may_use_fifo
from conftest import FIXTURES, ROOT, unique_prefix
from flatnav.messages import RADIO_STATUS
from services.compose import compose_file
from services.manifest import DEFAULT_MANIFEST, ManifestError, load_manifest
from services.mcap_log import load_messages
from services.scenarios import load_scenario

HEARTBEAT_NODE = '''
"""A stand-in for a new service: radio/status once every ``every_s`` of sim/state time."""
from flatnav.messages import RADIO_STATUS, SIM_STATE, RadioStatus


class Heartbeat:
    def __init__(self, cfg, bus, every_s=1.0):
        self.bus, self.every_s, self.next_t, self.sent = bus, every_s, 0.0, 0
        bus.subscribe(SIM_STATE, self.on_state)

    def on_state(self, state):
        if state.t >= self.next_t:
            self.sent += 1
            self.next_t += self.every_s
            self.bus.publish(RADIO_STATUS, RadioStatus(t=state.t, connected=True,
                                                       frames_sent=self.sent, errors=0,
                                                       failsafe=False))
'''
HEARTBEAT_MAIN = '''
import sys

from services.runtime import main

sys.exit(main("heartbeat"))
'''
HEARTBEAT_ENTRY = {"node": "heartbeat_svc.node:Heartbeat", "module": "heartbeat_svc",
                   "inputs": ["sim/state"], "outputs": ["radio/status"],
                   "args": {"every_s": 1.0}}


def _write_manifest(path, **extra_nodes):
    data = yaml.safe_load(DEFAULT_MANIFEST.read_text())
    data["nodes"].update(extra_nodes)
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture
def heartbeat(tmp_path, monkeypatch):
    """(manifest path, PYTHONPATH) with the heartbeat package in a temporary folder."""
    pkg = tmp_path / "pkgs" / "heartbeat_svc"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "node.py").write_text(textwrap.dedent(HEARTBEAT_NODE))
    (pkg / "__main__.py").write_text(textwrap.dedent(HEARTBEAT_MAIN))
    monkeypatch.syspath_prepend(str(tmp_path / "pkgs"))
    pythonpath = os.pathsep.join([str(tmp_path / "pkgs"), str(ROOT)])
    return _write_manifest(tmp_path / "dataflow.yml", heartbeat=HEARTBEAT_ENTRY), pythonpath


def test_the_default_manifest_derives_the_flight():
    m = load_manifest()
    assert m.names == ["sim", "vision", "planner", "control", "estimator", "memory",
                       "recorder"]
    assert m.leader == "sim"
    assert m.lockstep_members() == ("planner", "estimator", "recorder")
    # the sim learns who control may fly on from the manifest, not from a name in the core;
    # on the in-process bus the recorder is the bus's tap, not a member
    assert m.node_kwargs("sim") == {"mode": "lockstep", "thrust_from": "control/command",
                                    "lockstep_members": ("planner", "estimator"),
                                    "in_loop_members": ("estimator",)}
    assert m.node_kwargs("sim", in_process=False)["lockstep_members"] == (
        "planner", "estimator", "recorder")
    assert m.node_kwargs("estimator")["service"] == "estimator"
    assert m.others("sim") == {"vision", "planner", "control", "estimator", "memory",
                             "recorder"}
    assert m.replayable() == ["vision", "planner", "control", "estimator"]
    assert m.in_process() == ["sim", "vision", "planner", "control", "estimator"]
    assert m.stop_groups() == [["sim", "vision", "planner", "control", "estimator"],
                               ["memory", "recorder"]]
    assert [t.key for t in m.latched_inputs("control")] == ["planner/plan"]
    assert m.latched_inputs("planner") == []


def _refused(tmp_path, change, error):
    """The default manifest with ``change`` (node -> fields) is refused with ``error``."""
    data = yaml.safe_load(DEFAULT_MANIFEST.read_text())
    for node, fields in change.items():
        data["nodes"][node].update(fields)
    path = tmp_path / "bad.yml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ManifestError, match=error.replace("(", r"\(").replace("`", ".")):
        load_manifest(path)


@pytest.mark.parametrize("change, error", [
    ({"planner": {"inputs": ["sim/nope"]}}, "planner.inputs: unknown topic 'sim/nope'"),
    ({"control": {"latched": ["sim/state"]}}, "control.latched: only outputs can be latched"),
    ({"vision": {"lockstep": "leader"}}, "exactly one node must be the lockstep leader"),
    ({"vision": {"node": None}}, "vision: needs a node or a driver"),
    ({"vision": {"node": "services.vision.node.VisionNode"}}, "vision.node: expected module:Class"),
    ({"vision": {"delivery": "sometimes"}}, "node vision: Invalid enum value 'sometimes'"),
    ({"vision": {"colour": "red"}}, "node vision: Object contains unknown field `colour`"),
], ids=["unknown-topic", "latched-input", "two-leaders", "no-node", "bad-class-path",
        "bad-delivery", "unknown-field"])
def test_a_wrong_manifest_is_refused_with_its_reason(tmp_path, change, error):
    _refused(tmp_path, change, error)


def test_a_new_node_runs_in_process_from_its_entry_alone(heartbeat, tmp_path):
    from services.inproc import run_inproc

    manifest_path, _ = heartbeat
    _, cfg = load_scenario(str(FIXTURES / "short.toml"))
    metrics = run_inproc(cfg, tmp_path / "inproc", progress=False,
                         manifest=load_manifest(manifest_path))
    assert metrics["phase"] == "done" and "heartbeat" in metrics["nodes"]
    beats = load_messages(tmp_path / "inproc" / "flight.mcap")[RADIO_STATUS.key]
    assert [b.frames_sent for b in beats] == list(range(1, len(beats) + 1))
    assert len(beats) == int(metrics["sim_s"]) + 1   # one at t = 0, then every simulated second


@pytest.mark.integration
def test_a_new_node_runs_over_zenoh_is_waited_for_and_recorded(heartbeat, tmp_path):
    from services.launcher import run_zenoh
    from services.processes import clean_env

    manifest_path, pythonpath = heartbeat
    manifest = load_manifest(manifest_path)
    scenario = str(FIXTURES / "short.toml")
    _, cfg = load_scenario(scenario)
    env = {**clean_env(os.environ), "PYTHONPATH": pythonpath, "FLATNAV_PREFIX": unique_prefix()}
    out = tmp_path / "zenoh"
    metrics = run_zenoh(cfg, scenario, out, progress=False, env=env, manifest=manifest)
    assert metrics["phase"] == "done"
    assert "heartbeat" in (out / "sim.log").read_text().split("alive: starting")[0]
    assert "heartbeat INFO running on" in (out / "heartbeat.log").read_text()
    beats = load_messages(out / "flight.mcap", env["FLATNAV_PREFIX"])[RADIO_STATUS.key]
    assert [b.frames_sent for b in beats] == list(range(1, len(beats) + 1))
    assert len(beats) == int(metrics["sim_s"]) + 1
    inproc = load_messages(_inproc_flight(manifest, cfg, tmp_path))[RADIO_STATUS.key]
    assert beats == inproc   # the same node, the same messages on both transports


def _inproc_flight(manifest, cfg, tmp_path):
    from services.inproc import run_inproc

    run_inproc(cfg, tmp_path / "inproc", progress=False, manifest=manifest)
    return tmp_path / "inproc" / "flight.mcap"


def test_a_new_node_gets_a_compose_service(heartbeat):
    manifest_path, _ = heartbeat
    services = yaml.safe_load(compose_file(load_manifest(manifest_path)))["services"]
    assert services["heartbeat"]["command"] == ["python", "-m", "heartbeat_svc", "--scenario",
                                                "paper", "--every-s", "1.0"]
    assert services["heartbeat"]["depends_on"] == {"router": {"condition": "service_healthy"}}


def test_a_priority_beyond_sched_fifos_range_is_refused(tmp_path):
    data = yaml.safe_load((ROOT / "services" / "dataflow.yml").read_text())
    data["nodes"]["control"]["priority"] = 100
    bad = tmp_path / "dataflow.yml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ManifestError, match="priority"):
        load_manifest(bad)


def test_the_critical_path_runs_at_real_time_priority_unless_told_not_to():
    """set_priority in a child process (never in the test's own): SCHED_FIFO when the
    process may (root, CAP_SYS_NICE), else a log line and normal priority; never with
    FLATNAV_REALTIME_PRIORITY=0."""
    import subprocess
    import sys

    m = load_manifest(None, "hil")
    assert all(m.nodes[n].priority > 0 for n in ("sim", "estimator", "control", "radio", "card"))
    assert all(m.nodes[n].priority == 0 for n in ("planner", "recorder"))
    assert 0 < m.nodes["vision"].priority < m.nodes["sim"].priority   # frames, below the loop
    code = ("import logging, os, sys; from services.priority import set_priority; "
            "ok = set_priority(40, os.environ, logging.getLogger('t')); "
            "print(ok, os.sched_getscheduler(0) == os.SCHED_FIFO)")
    for env_value, allowed in (("", True), ("0", False)):
        env = {**os.environ, "FLATNAV_REALTIME_PRIORITY": env_value}
        out = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, text=True,
                             capture_output=True, timeout=60).stdout.split()
        may = may_use_fifo(40)   # the capability (or RLIMIT_RTPRIO), not being root
        assert out == ([str(allowed and may)] * 2), out


@pytest.mark.parametrize("change, error", [
    ({"radio": {"actuator": {"status": "control/command"}}},
     "radio.actuator.status: must be one of its outputs, with a failsafe field"),
    ({"recorder": {"records": "file"}}, "recorder.records: 'file' is not one of its args"),
    ({"vision": {"clock": {"progress": "vision/target"}}},
     "exactly one node of a flight must be its clock"),
    ({"sim": {"args": {"mode": "fast", "thrust_from": "control/command"}}},
     "sim.args: Invalid enum value 'fast'"),
    ({"sim": {"args": {"mode": "lockstep", "thrust_from": "card/output"}}},
     "sim.args: thrusts from card/output .* need mode realtime"),
    ({"camera": {"args": {"source": "", "fps": 30}}}, "camera.args: Object contains unknown"),
], ids=["actuator-status-not-an-output", "records-no-such-arg", "two-clocks", "bad-arg-value",
        "args-rule", "unknown-arg"])
def test_a_wrong_role_or_arg_is_refused_when_the_manifest_is_read(tmp_path, change, error):
    _refused(tmp_path, change, error)


def _renamed_manifest(tmp_path):
    """The default manifest with every node renamed (its entry kept, so `python -m
    services.node NAME_x` runs it): what the launcher does must follow from the entries'
    roles alone."""
    data = yaml.safe_load(DEFAULT_MANIFEST.read_text())
    data["nodes"] = {f"{name}_x": e for name, e in data["nodes"].items()}
    path = tmp_path / "renamed.yml"
    path.write_text(yaml.safe_dump(data))
    return path


def _flags(argv):
    """The ``--flag value`` pairs of a service's command line."""
    return {a: b for a, b in zip(argv, argv[1:]) if a.startswith("--")}


def test_the_launcher_knows_the_nodes_by_their_roles_not_their_names(tmp_path):
    from services.launcher import Launcher, SerialPair

    path = _renamed_manifest(tmp_path)
    _, cfg = load_scenario(str(FIXTURES / "short.toml"))
    env = {"FLATNAV_MANIFEST": str(path)}
    sim = Launcher(cfg, "short", tmp_path / "sim", False, env, live_port=0)
    assert (sim.endpoint, sim.clock, sim.wall_clock, sim.realtime) == ("sim", "sim_x", False,
                                                                        False)
    assert sim.progress_topic.key == "sim/target_truth"
    assert sim._argv("sim_x")[1:4] == ["-m", "services.node", "sim_x"]
    assert _flags(sim._argv("recorder_x"))["--out"] == str(tmp_path / "sim" / "flight.mcap")
    assert _flags(sim._argv("recorder_x"))["--out"] == str(tmp_path / "sim" / "flight.part1.mcap")
    assert _flags(sim._argv("foxglove_x"))["--port"] == "0"   # --live 0: a free port
    assert sim.recorder_parts == [tmp_path / "sim" / "flight.mcap",
                                  tmp_path / "sim" / "flight.part1.mcap"]

    radio = Launcher(cfg, "short", tmp_path / "radio", False, env, endpoint="radio",
                     port="/dev/ttyTEST", camera="clip.avi")
    assert (radio.clock, radio.wall_clock, radio.realtime, radio.actuator) == (
        "camera_x", True, True, "radio_x")
    assert radio.progress_topic.key == "state/estimate"
    assert radio.manifest.commanders("radio_x") == ["control_x"]   # stopped before the radio
    assert _flags(radio._argv("radio_x"))["--port"] == "/dev/ttyTEST"
    assert _flags(radio._argv("camera_x"))["--source"] == "clip.avi"

    hil = Launcher(cfg, "short", tmp_path / "hil", False, env, endpoint="hil")
    assert (hil.clock, hil.wall_clock, hil.realtime) == ("sim_x", False, True)
    hil.serial = SerialPair()
    try:
        assert _flags(hil._argv("radio_x"))["--port"] == hil.serial.device
        assert _flags(hil._argv("card_x"))["--port"] == f"fd:{hil.serial.master}"
        assert _flags(hil._argv("sim_x"))["--mode"] == "realtime"
    finally:
        hil.serial.close()


RECORDER_MAIN = '''
import sys

from services.runtime import main

sys.exit(main("recorder2"))
'''


@pytest.mark.integration
def test_a_second_recorder_is_one_folder_and_one_entry(tmp_path, monkeypatch):
    """A node with a role (records): started with its own file, given the rights its inputs
    need, stopped with the recorder; the flight's recording stays the first recorder's."""
    from services.launcher import run_zenoh
    from services.processes import clean_env

    pkg = tmp_path / "pkgs" / "recorder2_svc"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "__main__.py").write_text(textwrap.dedent(RECORDER_MAIN))
    entry = {"driver": "services.recorder.driver:RecorderDriver", "module": "recorder2_svc",
             "inputs": ["**"], "delivery": "batched", "stop": 1, "records": "out",
             "args": {"out": "/data/second.mcap"},
             "args_type": "services.recorder.args:RecorderArgs"}
    manifest = load_manifest(_write_manifest(tmp_path / "dataflow.yml", recorder2=entry))
    scenario = str(FIXTURES / "short.toml")
    _, cfg = load_scenario(scenario)
    env = {**clean_env(os.environ), "FLATNAV_PREFIX": unique_prefix(),
           "PYTHONPATH": os.pathsep.join([str(tmp_path / "pkgs"), str(ROOT)])}
    out = tmp_path / "zenoh"
    metrics = run_zenoh(cfg, scenario, out, progress=False, env=env, manifest=manifest)
    assert metrics["phase"] == "done" and metrics["recording_parts"] == ["flight.mcap"]
    first = load_messages(out / "flight.mcap", env["FLATNAV_PREFIX"])
    second = load_messages(out / "recorder2.mcap", env["FLATNAV_PREFIX"])
    assert len(second["sim/state"]) == len(first["sim/state"]) > 0


@pytest.mark.parametrize("doc_path", ["docs/architecture.md", "README.md"])
def test_the_dataflow_picture_is_generated_from_the_manifest(doc_path):
    from services.manifest import mermaid

    doc = (ROOT / doc_path).read_text()
    assert f"```mermaid\n{mermaid(load_manifest(everything=True))}```" in doc, \
        f"{doc_path} is stale: paste `python -m services.manifest mermaid` into it"


@pytest.mark.parametrize("argv, error", [
    (["--mode", "fast"], "sim.args: Invalid enum value 'fast' - at `$.mode`"),
    (["--mode", "lockstep", "--thrust-from", "card/output"],
     "sim.args: thrusts from card/output (hardware in the loop) need mode realtime"),
], ids=["bad-value", "args-rule"])
def test_a_service_refuses_a_wrong_arg_before_any_bus_in_one_line(argv, error):
    import subprocess
    import sys

    from services.processes import clean_env

    # no router anywhere: a service that got as far as its session would not exit at once
    env = {**clean_env(os.environ), "ZENOH_CONNECT": "tcp/127.0.0.1:9"}
    proc = subprocess.run([sys.executable, "-m", "services.node", "sim", *argv], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if " ERROR " in line]
    assert len(errors) == 1 and error in errors[0], proc.stderr
    assert "Traceback" not in proc.stderr and "running on" not in proc.stderr


def test_a_services_help_says_what_each_arg_means():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "services.node", "estimator", "--help"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60).stdout
    assert "the commands reach the vehicle through the radio link's codes" in " ".join(
        out.split())


@pytest.mark.parametrize("argv", [["nosuch"], []], ids=["unknown", "none"])
def test_an_unknown_node_exits_2_with_one_line_naming_the_manifests_nodes(argv):
    """``python -m services.node NAME``: a NAME the manifest does not have (or none) is
    refused before any bus, in one line that names the nodes there are."""
    import subprocess
    import sys

    from services.processes import clean_env

    env = {**clean_env(os.environ), "ZENOH_CONNECT": "tcp/127.0.0.1:9"}   # no router
    proc = subprocess.run([sys.executable, "-m", "services.node", *argv], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert all(name in lines[0] for name in load_manifest().names), proc.stderr
