"""Dockerfile and docker-compose.yml, checked without running Docker.

docker-compose.yml is generated from the dataflow manifest (services/dataflow.yml):
the committed file must be what ``python -m services.compose`` prints, and
it is read back with PyYAML to check what a deployment relies on. The Dockerfile
is read instruction by instruction.
"""
import json
import shlex
import tomllib
from pathlib import PurePosixPath

import pytest
import yaml

from conftest import ROOT
from services import compose_secrets
from services.access import PLAY, PLAY_PREFIXES
from services.compose import (CAMPAIGN, CAMPAIGN_SERVICES, COMPOSE_PROFILES, DASK_PORT, MISSION,
                              REPLAY, compose_file)
from services.manifest import load_manifest
from services.scenarios import available

MANIFEST = load_manifest(everything=True)
IN_COMPOSE = [n for n, e in MANIFEST.nodes.items()
              if not e.profiles or set(e.profiles) & set(COMPOSE_PROFILES)]
SERVICES = ("router", MISSION, *IN_COMPOSE, REPLAY, PLAY, *CAMPAIGN_SERVICES)
IMAGE = "flatnav:latest"


# -- docker-compose.yml ------------------------------------------------------------------
@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_compose_file_is_generated_from_the_manifest():
    assert (ROOT / "docker-compose.yml").read_text() == compose_file(MANIFEST), \
        "docker-compose.yml is stale: python -m services.compose > docker-compose.yml"


def _env(service: dict) -> dict:
    return service.get("environment") or {}


def _runnable(module: str) -> bool:
    """``python -m module`` runs something of the tree: a module file, or a package's
    ``__main__.py``."""
    path = ROOT.joinpath(*module.split("."))
    return path.with_suffix(".py").is_file() or (path / "__main__.py").is_file()


def _port(endpoint: str) -> str:
    proto, _, address = endpoint.partition("/")
    assert proto == "tcp", endpoint
    return address.rsplit(":", 1)[1]


def test_compose_declares_the_router_and_every_node(compose):
    assert set(compose) <= {"services", "volumes", "networks", "secrets"}
    assert set(compose["services"]) == set(SERVICES)


@pytest.mark.parametrize("name", ("router", *IN_COMPOSE))
def test_each_service_runs_its_module_with_arguments_it_accepts(compose, name):
    from services.runtime import build_parser

    command = compose["services"][name]["command"]
    assert isinstance(command, list), "use the exec form: a list"
    entry = ["services.router"] if name == "router" else MANIFEST.entry_point(name)
    assert command[:2 + len(entry)] == ["python", "-m", *entry]
    assert _runnable(entry[0]), f"python -m {entry[0]}: no such module in the image"
    args = command[2 + len(entry):]
    if name == "router":   # its credentials' folder, the rest from its environment
        assert args == ["--credentials", compose_secrets.ROOT]
        return
    entry = MANIFEST.nodes[name]
    parsed = build_parser(name, entry).parse_args(args)   # exits 2 if refused
    assert parsed.scenario == "paper" and "paper" in available()
    assert parsed.profile == compose["services"][name].get("profiles", [None])[0]
    expected = {**entry.args, **entry.profile_args.get(parsed.profile, {}), **entry.compose_args}
    for key, value in expected.items():
        assert getattr(parsed, key) == value


def test_every_client_joins_the_router(compose):
    services = compose["services"]
    router_env = _env(services["router"])
    assert "ZENOH_CONNECT" not in router_env and "ZENOH_CONFIG" not in router_env
    # its config is made with the credentials (services/compose_secrets.py), listening here
    from services.access import DEFAULT_LISTEN
    assert router_env["ZENOH_LISTEN"] == DEFAULT_LISTEN
    port = _port(DEFAULT_LISTEN)
    assert port in " ".join(services["router"]["healthcheck"]["test"]), \
        "the healthcheck probes another port"
    for name in (MISSION, *IN_COMPOSE):
        env = _env(services[name])
        assert env.get("ZENOH_CONNECT") == f"tcp/router:{port}", name
        assert env.get("FLATNAV_PREFIX") == "flatnav", name
        assert "ZENOH_LISTEN" not in env and "ZENOH_CONFIG" not in env, name
        assert services[name]["depends_on"]["router"]["condition"] == "service_healthy", name


def _cli_args(argv: list[str]):
    from flatnav_app.cli import build_parser

    assert argv[:3] == ["python", "-m", "flatnav_app.cli"]
    return build_parser().parse_args(argv[3:])   # exits 2 if refused


def test_the_mission_watcher_ends_up_and_starts_before_the_sim(compose):
    services = compose["services"]
    args = _cli_args(services[MISSION]["command"])
    assert args.command == "watch" and args.scenario == "paper"
    assert "restart" not in services[MISSION], "a one-shot service: up ends with its exit"
    assert services[MANIFEST.leader]["depends_on"][MISSION] == {"condition": "service_started"}
    assert "--exit-code-from mission" in (ROOT / "docker-compose.yml").read_text()
    assert "--exit-code-from mission" in (ROOT / "README.md").read_text()


def test_the_replay_profile_reads_the_recording_read_only(compose):
    services = compose["services"]
    replay = services[REPLAY]
    assert replay["profiles"] == [REPLAY] and "depends_on" not in replay   # no router needed
    args = _cli_args(replay["entrypoint"] + replay["command"])
    assert args.command == "replay" and args.service in MANIFEST.replayable()
    recorder = services["recorder"]
    out = recorder["command"][recorder["command"].index("--out") + 1]
    assert args.log == out
    assert replay["volumes"] == _recording_ro(recorder)   # and no credentials


def _recording_ro(recorder) -> list[str]:
    """The recorder's volumes but its credentials', read-only."""
    return [f"{v}:ro" for v in recorder["volumes"] if not v.startswith("secrets-")]


def test_the_replay_profile_plays_the_recording_onto_the_bus_and_into_foxglove(compose):
    """``docker compose --profile replay up play``: flatnav play of the recorder's file (read
    only) on the router, as the play user, under the play's prefix, with its live view on
    the port and address the live profile's bridge takes in compose."""
    services = compose["services"]
    play = services[PLAY]
    assert play["profiles"] == [REPLAY]
    args = _cli_args(play["entrypoint"] + play["command"])
    recorder = services["recorder"]
    assert args.command == "play" and args.log == recorder["command"][
        recorder["command"].index("--out") + 1]
    assert [v for v in play["volumes"] if not v.startswith("secrets-")] == \
        _recording_ro(recorder)
    assert args.rate == 1.0 and not args.max and args.prefix in PLAY_PREFIXES
    live = services["foxglove"]
    assert args.live == int(live["command"][live["command"].index("--port") + 1])
    assert args.live_host == live["command"][live["command"].index("--host") + 1] == "0.0.0.0"
    assert play["ports"] == live["ports"]
    assert play["depends_on"] == {"router": {"condition": "service_healthy"}}
    assert _env(play)["ZENOH_USER"] == PLAY
    assert _secret_mounts(play) == {compose_secrets.volume(PLAY): f"/secrets/{PLAY}"}
    assert "--profile replay up play" in (ROOT / "docker-compose.yml").read_text()


def test_the_campaign_profile_runs_flatnav_sweep_on_a_dask_scheduler_and_workers(compose):
    services = compose["services"]
    scheduler, worker, sweep = (services[n] for n in ("scheduler", "worker", "sweep"))
    # a bare `docker compose up` does not start them
    assert all(services[n]["profiles"] == [CAMPAIGN] for n in CAMPAIGN_SERVICES)
    assert scheduler["command"][:2] == ["dask", "scheduler"]
    assert scheduler["command"][scheduler["command"].index("--port") + 1] == str(DASK_PORT)
    assert str(DASK_PORT) in " ".join(scheduler["healthcheck"]["test"])
    assert "ports" not in scheduler, "the scheduler stays on the compose network"
    address = f"tcp://scheduler:{DASK_PORT}"
    # workers scale (--scale worker=N): no name, no port, no container_name of their own
    assert worker["command"][:3] == ["dask", "worker", address]
    assert worker["command"][worker["command"].index("--nthreads") + 1] == "1"
    assert not {"container_name", "ports"} & set(worker)
    assert worker["depends_on"] == {"scheduler": {"condition": "service_healthy"}}
    args = _cli_args(sweep["entrypoint"] + sweep["command"])
    assert args.command == "sweep" and args.scheduler == address and args.runs >= 1
    assert args.scenario in available()
    volume, _, path = sweep["volumes"][0].partition(":")
    assert volume in compose["volumes"] and args.out.startswith(path + "/")
    # no router, no Zenoh, no secrets: a run is an in-process mission
    for name in CAMPAIGN_SERVICES:
        assert "router" not in services[name].get("depends_on", {}) and not any(
            v.startswith("secrets-") for v in services[name].get("volumes", [])) and not any(
            k.startswith("ZENOH") for k in _env(services[name]))
    assert "--profile campaign up --scale worker=" in (ROOT / "docker-compose.yml").read_text()


def _secret_mounts(svc) -> dict[str, str]:
    """{volume: mount} of a service's credential volumes."""
    return dict(m.split(":")[:2] for m in svc.get("volumes", []) if m.startswith("secrets-"))


def test_access_control_comes_from_volumes_the_router_fills(compose, tmp_path):
    """The router mounts every user's credential volume and its own; each client mounts its
    user's alone, read-only, and reads its password there; the router's config from the
    first start names the dictionary where the router mounts it."""
    from services import access

    users = compose_secrets.users(MANIFEST)
    router = compose["services"]["router"]
    folders = [compose_secrets.ROUTER, *users]
    assert _secret_mounts(router) == {compose_secrets.volume(f): f"/secrets/{f}"
                                      for f in folders}
    assert all(compose_secrets.volume(f) in compose["volumes"] for f in folders)
    for name in (MISSION, *IN_COMPOSE):
        svc = compose["services"][name]
        user = access.WATCH if name == MISSION else name
        assert _env(svc)["ZENOH_USER"] == user
        assert _secret_mounts(svc) == {compose_secrets.volume(user): f"/secrets/{user}"}
        assert f"{compose_secrets.volume(user)}:/secrets/{user}:ro" in svc["volumes"]
        assert _env(svc)["ZENOH_PASSWORD_FILE"] == f"/secrets/{user}/password"
    assert _secret_mounts(compose["services"][REPLAY]) == {}   # no router: no credentials
    config, _ = compose_secrets.ensure(tmp_path, MANIFEST, "flatnav", access.DEFAULT_LISTEN)
    conf = json.loads(config.read_text())
    assert conf["transport"]["auth"]["usrpwd"]["dictionary_file"] == \
        str(tmp_path / "router" / "users.txt")
    assert "secrets/" in (ROOT / ".dockerignore").read_text().split()


def test_the_recording_lands_in_the_named_volume(compose):
    recorder = compose["services"]["recorder"]
    out = PurePosixPath(recorder["command"][recorder["command"].index("--out") + 1])
    mounts = [m.split(":") for m in recorder["volumes"]]
    assert any(out.is_relative_to(target) and source in (compose.get("volumes") or {})
               for source, target, *_ in mounts), f"{out} is not under a named volume"


def test_the_radio_is_a_hardware_profile_with_the_serial_device(compose):
    radio = compose["services"]["radio"]
    assert radio["profiles"] == ["hardware"]
    port = radio["command"][radio["command"].index("--port") + 1]
    assert [d.split(":")[1] for d in radio["devices"]] == [port]
    assert "card" not in compose["services"]   # the emulator is wired by flatnav run (hil)


def test_one_image_built_once_and_stopped_gently(compose):
    from services.recorder.driver import DRAIN_MAX_S

    services = compose["services"].values()
    assert [s.get("build") for s in services if "build" in s] == ["."]
    for s in services:
        assert s["image"] == IMAGE
        if "build" not in s:   # otherwise compose would try to pull flatnav:latest
            assert s.get("pull_policy") == "never"
        assert s["stop_signal"] == "SIGTERM"
        grace = s["stop_grace_period"]
        assert grace.endswith("s") and float(grace[:-1]) > DRAIN_MAX_S


# -- Dockerfile -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def dockerfile() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) in order, continuation lines joined, comments dropped."""
    out, pending = [], ""
    for raw in (ROOT / "Dockerfile").read_text().splitlines():
        if not pending and (not raw.strip() or raw.lstrip().startswith("#")):
            continue
        pending += raw.rstrip()
        if pending.endswith("\\"):
            pending = pending[:-1] + " "
            continue
        word, _, rest = pending.strip().partition(" ")
        out.append((word.upper(), rest.strip()))
        pending = ""
    assert not pending, "the Dockerfile ends inside a continuation line"
    return out


def _args(rest: str) -> list[str]:
    return json.loads(rest) if rest.startswith("[") else shlex.split(rest)


def _copies(dockerfile):
    """(source, absolute destination) of every COPY from the build context."""
    workdir, out = PurePosixPath("/"), []
    for word, rest in dockerfile:
        if word == "WORKDIR":
            workdir = workdir / rest
        elif word in ("COPY", "ADD"):
            parts = [p for p in _args(rest) if not p.startswith("--")]
            assert not any(p.startswith("--from") for p in _args(rest)), "multi-stage: update this test"
            *sources, dest = parts
            for src in sources:   # a directory's contents go to dest; a file into dest/
                target = workdir / dest
                into = dest.endswith("/") or dest == "." or len(sources) > 1
                if into and not (ROOT / src).is_dir():
                    target = target / PurePosixPath(src).name
                out.append((src, target))
    return out


def test_dockerfile_base_user_and_workdir(dockerfile):
    assert dockerfile[0] == ("FROM", "python:3.11-slim")
    assert ("WORKDIR", "/app") in dockerfile
    users = [rest for w, rest in dockerfile if w == "USER"]
    assert users and users[-1].split(":")[0] not in ("root", "0")


def test_dockerfile_runs_the_router_module(dockerfile):
    assert not [w for w, _ in dockerfile if w == "ENTRYPOINT"]
    cmd = [rest for w, rest in dockerfile if w == "CMD"]
    assert len(cmd) == 1
    argv = json.loads(cmd[0])   # the exec form: no shell between the signal and python
    assert argv[:2] == ["python", "-m"]
    assert argv[2] == "services.router"
    assert _runnable(argv[2])


def test_dockerfile_copies_what_exists_and_what_the_install_needs(dockerfile):
    copies = _copies(dockerfile)
    assert copies
    for src, _ in copies:
        assert (ROOT / src).exists(), f"COPY {src}: not in the repository"
    copied = {PurePosixPath(src.rstrip("/")).as_posix() for src, _ in copies}
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    needed = {"pyproject.toml", project["project"]["readme"]}
    needed |= {p.rstrip("*") for p in project["tool"]["setuptools"]["packages"]["find"]["include"]}
    assert needed <= copied, f"not copied: {sorted(needed - copied)}"


def test_the_image_runs_a_regular_install_not_the_sources(dockerfile):
    # The data the services read is package data (tests/test_packaging.py), so the image
    # installs a copy and drops the sources: what runs is what a user's pip install gives.
    dest = {src.rstrip("/"): target for src, target in _copies(dockerfile)}
    src = dest["pyproject.toml"].parent
    installs = [rest for w, rest in dockerfile if w == "RUN" and "pip install" in rest]
    assert len(installs) == 1
    argv = shlex.split(installs[0])
    assert not {"-e", "--editable"} & set(argv), "a regular install, not an editable one"
    assert argv[argv.index("install"):].count(".") == 1, "installs the copied project"
    assert f"rm -rf {src}" in installs[0], "the sources go once installed"
    workdirs = [PurePosixPath(rest) for w, rest in dockerfile if w == "WORKDIR"]
    assert workdirs[-1] != src and src not in workdirs[-1].parents, \
        "python -m would import the sources of the working directory, not the install"
