"""Services across machines: three hosts made of network namespaces, plain TCP and TLS.

Hosts (``ip netns``), each with one veth to a bridge that lives in a fourth namespace (the
switch), on 10.201.0.0/24, all inside namespaces this test creates and deletes:

- ``r`` 10.201.0.1: ``python -m services.router``;
- ``a`` 10.201.0.2: the sim and the recorder (and ``flatnav watch``, which ends the flight);
- ``b`` 10.201.0.3: vision, planner, the estimator, control and the memory (apart from the
  recorder, the other memory).

``short`` (``paper`` with the path in 10 s) flies in lockstep across them; the recording's
``sim/state`` must be byte-identical to ``flatnav run --inproc`` on one host. With TLS, the router listens on ``tls/`` only, with
certificates this test makes (``openssl``: an authority, the router's certificate for its
address, one client certificate per host), and asks for client certificates (mutual TLS):
a client without one is refused. Routers per site: a and b each run a router that their
services join on loopback (plain TCP), and only the site routers cross to r, over TLS. The zenoh settings come from the environment
(services/zenoh_bus.py), as on real machines (docs/deploy.md). Teardown, even on failure:
every process by pid (SIGTERM, then SIGKILL), whatever is left in the namespaces, then the
namespaces (their veths and the bridge go with them).
"""
import os
import signal
import subprocess
import sys

import pytest

from conftest import ROOT, unique_prefix, wait_until
from tls_certs import make_certificates
from flatnav.messages import SIM_STATE
from services.manifest import arg_flags, load_manifest
from services.mcap_log import read_log
from services.processes import stop_all, stop_process

pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]

SUBNET = "10.201.0"
HOSTS = {"r": 1, "a": 2, "b": 3}                 # host -> last byte of its address
PLACEMENT = {"a": ("sim", "recorder"),
             "b": ("vision", "planner", "estimator", "control", "memory")}
PORT = 7447
SCENARIO = "short"
ROUTER_UP_S = 30.0
FLIGHT_TIMEOUT_S = 300.0


def _ip(*args: str) -> None:
    proc = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, f"ip {' '.join(args)}: {proc.stderr.strip()}"


class Hosts:
    """Namespaces joined by a bridge in a switch namespace, and the processes started in them."""

    def __init__(self, tag: str):
        self.tag = tag
        self.ns = {h: f"{tag}-{h}" for h in HOSTS}
        self.switch = f"{tag}-sw"
        self.created: list[str] = []
        self.procs: list[subprocess.Popen] = []

    def address(self, host: str) -> str:
        return f"{SUBNET}.{HOSTS[host]}"

    def create(self) -> None:
        for ns in (self.switch, *self.ns.values()):
            _ip("netns", "add", ns)
            self.created.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.switch, "link", "set", "br0", "up")
        for host, ns in self.ns.items():
            port = f"p{host}"
            _ip("-n", self.switch, "link", "add", port, "type", "veth", "peer", "name", "eth0",
                "netns", ns)
            _ip("-n", self.switch, "link", "set", port, "master", "br0", "up")
            _ip("-n", ns, "addr", "add", f"{self.address(host)}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")

    def popen(self, host: str, argv: list[str], env: dict, log) -> subprocess.Popen:
        proc = subprocess.Popen(["ip", "netns", "exec", self.ns[host], *argv], env=env, cwd=ROOT,
                                stdin=subprocess.DEVNULL, stdout=log, stderr=log)
        self.procs.append(proc)   # `ip netns exec` execs: the pid is the service's
        return proc

    def delete(self) -> None:
        try:
            stop_all(self.procs)
        finally:
            for ns in self.created:   # anything still in them (it can only be ours)
                out = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True)
                for pid in out.stdout.split():
                    try:
                        os.kill(int(pid), signal.SIGKILL)
                    except ProcessLookupError:
                        pass
            for ns in reversed(self.created):
                subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=30)


def made_hosts(letter: str):
    """Three namespace hosts tagged ``f<letter>...`` (unique per test process), deleted at
    the end; none may be left behind."""
    h = Hosts(f"f{letter}{os.getpid() % 100000}{unique_prefix()[-4:]}")
    try:
        h.create()
        yield h
    finally:
        h.delete()
    left = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert h.tag not in left, f"namespaces left behind: {left}"


@pytest.fixture
def hosts():
    yield from made_hosts("n")


@pytest.fixture(scope="module")
def one_host_states(tmp_path_factory):
    out = tmp_path_factory.mktemp("inproc")
    proc = subprocess.run([sys.executable, "-m", "flatnav_app.cli", "run", "--inproc", "--quiet",
                           "--no-report", "--scenario", SCENARIO, "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-1500:]
    return _states(out / "flight.mcap", "flatnav")


def _states(path, prefix: str) -> list[bytes]:
    return [p for k, p, _, _ in read_log(path).records if k == SIM_STATE.full_key(prefix)]


def _base_env(prefix: str) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("ZENOH_", "FLATNAV_"))}
    env["FLATNAV_PREFIX"] = prefix
    return env


def _tail(path, n: int = 3000) -> str:
    return path.read_text(errors="replace")[-n:] if path.exists() else "(no log)"


def _start_router(hosts: Hosts, host: str, env: dict, log_path, label: str):
    with open(log_path, "ab") as log:
        router = hosts.popen(host, [sys.executable, "-m", "services.router", "--label", label],
                             env, log)
    assert wait_until(lambda: "router up on" in _tail(log_path) or router.poll() is not None,
                      ROUTER_UP_S), f"the router on {host} is not up: {_tail(log_path)}"
    assert router.poll() is None, f"the router on {host} exited: {_tail(log_path)}"


def fly_across(hosts: Hosts, tmp_path, transport: str, sites: bool) -> tuple[str, list[bytes]]:
    """Router on r, sim+recorder on a, vision+planner+control on b, ``flatnav watch`` on a
    until the mission ends; then stop the nodes, the recorder last. With ``sites``, a and b
    each run a router of their own that their services join on loopback, linked to r's.
    Returns (prefix, the recorded states)."""
    prefix = unique_prefix()
    base = _base_env(prefix)
    hub = f"{transport}/{hosts.address('r')}:{PORT}"
    tls = (make_certificates(tmp_path / "certs", hosts.address("r"), list(PLACEMENT))
           if transport == "tls" else {})
    logs = tmp_path / "logs"
    logs.mkdir()
    _start_router(hosts, "r", {**base, **tls.get("router", {}), "ZENOH_LISTEN": hub},
                  logs / "router.log", prefix)

    if transport == "tls":   # mutual TLS: a host without a client certificate is refused
        stranger = subprocess.run(
            ["ip", "netns", "exec", hosts.ns["a"], sys.executable, "-m", "flatnav_app.cli",
             "watch", "--quiet", "--startup-timeout", "1"],
            env={**base, "ZENOH_CONNECT": hub,
                 "ZENOH_TLS_ROOT_CA": tls["a"]["ZENOH_TLS_ROOT_CA"]},
            cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert stranger.returncode == 2 and "cannot open a zenoh session" in stranger.stderr, \
            f"a client without a certificate got in: {stranger.returncode} {stranger.stderr}"

    if sites:   # the site's router carries the certificate; its services stay on loopback
        local = f"tcp/127.0.0.1:{PORT}"
        for host in PLACEMENT:
            _start_router(hosts, host, {**base, **tls.get(host, {}), "ZENOH_LISTEN": local,
                                        "ZENOH_CONNECT": hub}, logs / f"router-{host}.log", prefix)
        env = {host: {**base, "ZENOH_CONNECT": local} for host in PLACEMENT}
    else:
        env = {host: {**base, **tls.get(host, {}), "ZENOH_CONNECT": hub} for host in PLACEMENT}

    manifest = load_manifest()
    recording = tmp_path / "flight.mcap"
    nodes = {}
    for host, names in PLACEMENT.items():
        for name in names:
            args = dict(manifest.nodes[name].args)
            if name == "recorder":
                args["out"] = str(recording)
            argv = [sys.executable, "-m", *manifest.entry_point(name), "--scenario", SCENARIO,
                    "--prefix", prefix, *arg_flags(args)]
            with open(logs / f"{name}.log", "ab") as log:
                nodes[name] = hosts.popen(host, argv, env[host], log)
    assert sorted(nodes) == sorted(manifest.names), "every node of the manifest is placed"

    watch = subprocess.run(
        ["ip", "netns", "exec", hosts.ns["a"], sys.executable, "-m", "flatnav_app.cli", "watch",
         "--scenario", SCENARIO], env=env["a"], cwd=ROOT,
        capture_output=True, text=True, timeout=FLIGHT_TIMEOUT_S)
    crashed = {n: p.returncode for n, p in nodes.items() if p.poll() is not None}
    assert watch.returncode == 0 and not crashed, (
        f"watch exited {watch.returncode}: {watch.stderr[-1500:]}\ncrashed: {crashed}\n"
        + "\n".join(f"--- {n}\n{_tail(logs / f'{n}.log', 1500)}" for n in nodes))
    assert "mission done" in watch.stdout, watch.stdout

    stop_all([p for n, p in nodes.items() if n != "recorder"])
    assert stop_process(nodes["recorder"]) == 0, _tail(logs / "recorder.log")
    log = read_log(recording)
    assert log.truncated is None
    for host, names in PLACEMENT.items():   # each joined where it was told to, on its host
        for name in names:
            text = (logs / f"{name}.log").read_text()
            assert f"running on ('{env[host]['ZENOH_CONNECT']}',)" in text, text[-500:]
    return prefix, _states(recording, prefix)


@pytest.mark.parametrize("transport, sites", [("tcp", False), ("tls", False), ("tls", True)],
                         ids=["tcp", "tls", "tls-routers-per-site"])
def test_a_flight_across_three_hosts_flies_the_one_host_states(hosts, tmp_path, transport, sites,
                                                            one_host_states):
    _, states = fly_across(hosts, tmp_path, transport, sites)
    assert len(states) > 1600   # short: 16.8 s of flight, a state every 10 ms
    assert states == one_host_states
