"""Access control on the bus (services/access.py): the rules derive from the manifest, and
the router refuses a client without credentials and a service that puts or reads what its
manifest entry does not declare (zenoh usrpwd + ACL on the embedded router)."""
import json
import os

import msgspec

import pytest

from conftest import hover_state, spin_until, unique_prefix, wait_until
from flatnav.messages import (CONTROL_COMMAND, MISSION_STATUS, SIM_STATE, VISION_TARGET,
                              ControlCommand, MissionStatus, RefPoint, VisionTarget)
from services.access import (PLAY, PLAY_PREFIXES, access_control, launcher_role, observer_roles,
                             roles, watcher_role)
from services.manifest import load_manifest
from services.processes import Harness, clean_env
from services.zenoh_bus import ZenohBus, ZenohConfigError, ZenohSettings, open_session

pytestmark = pytest.mark.timeout(300)
ZERO = ControlCommand(t=1.0, u=[0.0] * 4, thrust=[0.0] * 4,
                      ref=RefPoint(x=0.0, y=0.0, z=0.0, yaw=0.0), mode="track", saturated=False)


def _rule_users(acl, message, flow, key):
    """Users whose rules allow ``message`` on ``key`` (exactly named) in ``flow``."""
    ids = {r["id"] for r in acl["rules"] if message in r["messages"] and flow in r["flows"]
           and key in r["key_exprs"]}
    return {p["subjects"][0] for p in acl["policies"] if ids & set(p["rules"])}


def test_the_rules_derive_from_the_manifest():
    manifest = load_manifest(everything=True)
    acl = access_control(roles(manifest), "p")
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert _rule_users(acl, "put", "ingress", "p/control/command") == {"control"}
    readers = {n for n in manifest.names if "control/command" in manifest.nodes[n].inputs}
    # the vehicle's two command paths, and the estimator (its model is driven by the
    # commanded thrusts: docs/flying.md, flying on the estimate); the live-view bridge does not need them
    assert readers == {"sim", "radio", "estimator"}
    assert _rule_users(acl, "declare_subscriber", "ingress", "p/control/command") == readers
    assert _rule_users(acl, "declare_subscriber", "ingress", "p/**") == {"memory", "recorder"}
    assert _rule_users(acl, "put", "ingress", "p/sim/state") == {"sim"}
    # a node added to the manifest gets exactly what its entry declares
    for name, role in roles(manifest).items():
        assert set(role.put) == set(manifest.nodes[name].outputs)
        assert role.tokens == (name,)


def test_the_play_puts_only_under_its_own_prefixes_and_its_cache_answers_there():
    """flatnav play (docker compose's replay profile) may put any topic, but only under
    play's prefixes: a recording played on a flight's router cannot command its vehicle."""
    manifest = load_manifest(everything=True)
    acl = access_control({**roles(manifest), PLAY: observer_roles(manifest)[PLAY]}, "p")
    rules = [r for r in acl["rules"] if r["id"].startswith(f"{PLAY}:")]
    assert rules and all(k.split("/")[0] == "play" for r in rules for k in r["key_exprs"])
    assert _rule_users(acl, "put", "ingress", "p/control/command") == {"control"}
    for prefix in PLAY_PREFIXES:
        assert _rule_users(acl, "put", "ingress", f"{prefix}/**") == {PLAY}
        # its publishers' caches (zenoh.ext) answer under it too
        assert _rule_users(acl, "declare_queryable", "ingress", f"{prefix}/**/@adv/**") == {PLAY}


def test_the_observers_may_read_what_they_subscribe_to_and_no_more(tmp_path):
    """The launcher's rights follow the manifest's roles (each clock's progress topic, the
    mission's end, the actuator's status); the watcher's are its declared inputs."""
    import yaml

    from flatnav.messages import BY_KEY
    from services.manifest import DEFAULT_MANIFEST
    from services.observers import WATCH_INPUTS

    launcher = launcher_role(load_manifest(everything=True))
    assert set(launcher.subscribe) == {"sim/target_truth", "state/estimate", "mission/status",
                                       "radio/status"} and not launcher.put and launcher.watch
    assert watcher_role().subscribe == tuple(t.key for t in WATCH_INPUTS)
    assert "control/command" not in watcher_role().subscribe   # only its readers get it
    data = yaml.safe_load(DEFAULT_MANIFEST.read_text())
    data["nodes"]["sim"]["clock"] = {"progress": "sim/state"}
    path = tmp_path / "dataflow.yml"
    path.write_text(yaml.safe_dump(data))
    moved = launcher_role(load_manifest(path, everything=True))
    assert "sim/state" in moved.subscribe and "sim/target_truth" not in moved.subscribe
    assert all(k in BY_KEY for k in moved.subscribe)


def test_the_router_config_is_json_that_zenohd_reads(tmp_path):
    import zenoh

    from services.access import Credentials

    manifest = load_manifest(everything=True)
    users = {**roles(manifest), "launcher": launcher_role(manifest)}
    creds = Credentials.fresh(tmp_path / "acc", users)
    path = creds.write_router_config(users, "p", ["tcp/127.0.0.1:0"])
    conf = json.loads(path.read_text())
    assert conf["transport"]["auth"]["usrpwd"]["dictionary_file"] == str(creds.dictionary)
    zenoh.Config.from_file(str(path))   # zenoh parses it (zenohd -c reads the same)
    lines = creds.dictionary.read_text().splitlines()
    assert sorted(line.split(":")[0] for line in lines) == sorted(users)
    assert oct(os.stat(creds.dictionary).st_mode & 0o777) == "0o600"
    again = Credentials.fresh(tmp_path / "acc2", users)
    assert again.dictionary.read_text() != creds.dictionary.read_text()   # fresh per run


@pytest.fixture
def guarded():
    """A router with access control; buses as given users; everything closed at teardown."""
    prefix = unique_prefix()
    h = Harness(clean_env(os.environ), prefix, "launcher", role=launcher_role(load_manifest(everything=True)))
    buses = []

    def bus(user=None, password=None, direct=True):
        env = {"ZENOH_CONNECT": h.endpoint}
        if user:
            env.update(h.credentials.env(user))
        if password is not None:
            path = h.credentials.directory / "forged.password"
            path.write_text(password)
            env["ZENOH_PASSWORD_FILE"] = str(path)
        b = ZenohBus(open_session(ZenohSettings.from_env(env)), prefix, user or "-",
                     direct=direct)
        buses.append(b)
        return b

    try:
        yield h, bus
    finally:
        for b in buses:
            b.close()
        h.close()


def test_a_client_without_credentials_or_with_a_wrong_password_is_refused(guarded):
    _, bus = guarded
    with pytest.raises(ZenohConfigError):
        bus()
    with pytest.raises(ZenohConfigError):
        bus("control", password="guessed")


def _target(t: float) -> VisionTarget:
    return VisionTarget(t=t, detected=False, u=None, v=None, area=None, est_u=None, est_v=None,
                        est_area=None)


def test_only_control_puts_commands_and_only_their_readers_get_them(guarded):
    _, bus = guarded
    got = {u: [] for u in ("sim", "vision")}
    for user in ("sim", "vision"):
        bus(user).subscribe(CONTROL_COMMAND, got[user].append)
    rec = bus("recorder", direct=False)
    recorded = []
    rec.subscribe_raw(lambda k, p: recorded.append((k.rsplit("/", 2)[-2:], json.loads(p))))
    control, vision, planner = bus("control"), bus("vision"), bus("planner")

    def seen(topic: str, t: float) -> bool:
        return [topic.split("/"), t] in [[k, p["t"]] for k, p in recorded]

    def ready() -> bool:
        """The subscriptions are in place once a command of control's reaches both readers."""
        control.publish(CONTROL_COMMAND, msgspec.structs.replace(ZERO, t=0.0))
        rec.spin(timeout=0.05)
        return seen("control/command", 0.0) and bool(got["sim"])

    assert wait_until(ready, 10.0, 0.0)
    for t, who in enumerate((vision, planner, control, vision), start=1):
        who.publish(CONTROL_COMMAND, msgspec.structs.replace(ZERO, t=float(t)))
    # each refused publisher's own output, put after its refused commands on the same
    # session: once it is recorded, the router has handled (and refused) what preceded it
    vision.publish(VISION_TARGET, _target(10.0))
    planner.publish(MISSION_STATUS, MissionStatus(t=10.0, phase="track", detail=""))
    assert spin_until(rec, lambda: seen("vision/target", 10.0) and seen("mission/status", 10.0)
                      and seen("control/command", 3.0) and 3.0 in [m.t for m in got["sim"]])
    assert [m.t for m in got["sim"] if m.t > 0.0] == [3.0]   # control's, not vision's or planner's
    assert got["vision"] == []                          # vision may not read commands
    commands = [p["t"] for k, p in recorded if k == ["control", "command"]]
    assert set(commands) == {0.0, 3.0} and commands.count(3.0) == 1
    vision.publish(SIM_STATE, hover_state(1.0))   # not vision's output
    vision.publish(VISION_TARGET, _target(11.0))
    assert spin_until(rec, lambda: seen("vision/target", 11.0))
    assert not any(k == ["sim", "state"] for k, _ in recorded)


def test_a_new_node_gets_what_its_entry_declares_and_nothing_else():
    from services.manifest import Manifest, NodeEntry

    base = load_manifest()
    bridge = NodeEntry(inputs=["control/command", "sim/state"], driver="x:Bridge")
    acl = access_control(roles(Manifest({**base.nodes, "foxglove": bridge})), "p")
    assert "foxglove" in _rule_users(acl, "declare_subscriber", "ingress", "p/control/command")
    assert "foxglove" in _rule_users(acl, "put", "egress", "p/sim/state")
    assert "foxglove" not in _rule_users(acl, "put", "ingress", "p/control/command")
    assert "foxglove" not in _rule_users(acl, "declare_subscriber", "ingress", "p/vision/target")


@pytest.mark.integration
def test_flatnav_run_joins_a_deployment_router_with_access_control(tmp_path, spawn):
    """The deployment path: ``python -m services.access DIR`` writes the credentials and the
    router config, ``python -m services.router`` reads it (as zenohd would), and
    ``flatnav run`` joins it with FLATNAV_CREDENTIALS, each service as its own user."""
    import subprocess

    from conftest import FIXTURES, flatnav_argv, processes_with, service_argv, wait_until
    from services import access
    from services.processes import free_port

    prefix, port = unique_prefix(), free_port()
    secrets = tmp_path / "secrets"
    assert access.main([str(secrets), "--prefix", prefix, "--listen",
                        f"tcp/127.0.0.1:{port}"]) == 0
    env = {**clean_env(os.environ), "FLATNAV_PREFIX": prefix}
    router = spawn(service_argv("router", "--label", prefix),
                   {**env, "ZENOH_CONFIG": str(secrets / "router.json5")},
                   stderr=subprocess.DEVNULL)

    def listening():
        try:
            __import__("socket").create_connection(("127.0.0.1", port), 0.2).close()
            return True
        except OSError:
            return False

    assert wait_until(listening, 20.0)
    with pytest.raises(ZenohConfigError):   # no credentials: no session
        open_session(ZenohSettings.from_env({"ZENOH_CONNECT": f"tcp/127.0.0.1:{port}"}))
    run = spawn(flatnav_argv("run", "--scenario", str(FIXTURES / "short.toml"), "--out",
                             str(tmp_path / "out"), "--quiet", "--no-report"),
                {**env, "ZENOH_CONNECT": f"tcp/127.0.0.1:{port}",
                 "FLATNAV_CREDENTIALS": str(secrets)},
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out, err = run.communicate(timeout=240)
    assert run.returncode == 0, err[-2000:]
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["phase"] == "done" and metrics["rms_xy_m"] < 0.01
    assert router.poll() is None
    assert wait_until(lambda: processes_with(prefix) == [router.pid], 10.0)
