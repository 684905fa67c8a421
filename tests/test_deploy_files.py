"""Dockerfile and docker-compose.yml, checked without Docker (no engine here, no PyYAML).

docker-compose.yml is read by a small parser of the block-YAML subset it uses
(mappings, ``- item`` lists, JSON flow lists and quoted strings, comments); it
rejects anything else, so a malformed or unexpectedly written file fails here
rather than silently passing. The Dockerfile is read instruction by instruction.
"""
import json
import shlex
import tomllib
from pathlib import PurePosixPath

import pytest

from conftest import ROOT

SERVICES = ("router", "sim", "vision", "planner", "control", "recorder")
IMAGE = "flatnav:latest"


# -- a block-YAML subset ----------------------------------------------------------------
def _strip_comment(line: str) -> str:
    quoted = False
    for i, c in enumerate(line):
        if c == '"' and (i == 0 or line[i - 1] != "\\"):
            quoted = not quoted
        elif c == "#" and not quoted and (i == 0 or line[i - 1] in " \t"):
            return line[:i]
    return line


def _scalar(text: str, n: int):
    if text[0] in '["':
        return json.loads(text)   # JSON flow lists and double-quoted strings
    if text[0] in "{'&*|>!%@`" or ": " in text or text.endswith(":"):
        raise ValueError(f"line {n}: unsupported YAML: {text!r}")
    return text


def _block(lines, i: int, indent: int):
    if lines[i][2].startswith("-"):
        items = []
        while i < len(lines) and lines[i][1] == indent and lines[i][2].startswith("-"):
            n, _, text = lines[i]
            if not text.startswith("- ") or not text[2:].strip():
                raise ValueError(f"line {n}: list items must be '- scalar'")
            items.append(_scalar(text[2:].strip(), n))
            i += 1
        return items, i
    out = {}
    while i < len(lines) and lines[i][1] == indent:
        n, _, text = lines[i]
        key, sep, rest = text.partition(":")
        if not sep or not key or key.startswith("-") or (rest and not rest.startswith(" ")):
            raise ValueError(f"line {n}: expected 'key: value' or 'key:', got {text!r}")
        if key in out:
            raise ValueError(f"line {n}: duplicate key {key!r}")
        i += 1
        if rest.strip():
            out[key] = _scalar(rest.strip(), n)
        elif i < len(lines) and lines[i][1] > indent:
            out[key], i = _block(lines, i, lines[i][1])
        else:
            out[key] = None
    return out, i


def parse_yaml(text: str) -> dict:
    lines = []
    for n, raw in enumerate(text.splitlines(), 1):
        if "\t" in raw[: len(raw) - len(raw.lstrip())]:
            raise ValueError(f"line {n}: tab in indentation")
        line = _strip_comment(raw).rstrip()
        if line.strip():
            lines.append((n, len(line) - len(line.lstrip(" ")), line.strip()))
    if not lines:
        raise ValueError("empty document")
    doc, i = _block(lines, 0, lines[0][1])
    if lines[0][1] != 0 or i != len(lines) or not isinstance(doc, dict):
        raise ValueError(f"line {lines[min(i, len(lines) - 1)][0]}: bad indentation")
    return doc


def test_the_parser_rejects_what_it_does_not_understand():
    assert parse_yaml("a:\n  b: [1, \"x # y\"]  # c\n  c:\n    - d\n") == \
        {"a": {"b": [1, "x # y"], "c": ["d"]}}
    for bad in ("a:\n  b: 1\n   c: 2\n", "a:\n  b: 1\n c: 2\n", "a: 1\na: 2\n", "a\n",
                "a:\n  - b: 1\n", "a: [1, 2\n", "a:\n\tb: 1\n", "a: {b: 1}\n", "  a: 1\n"):
        with pytest.raises(ValueError):
            parse_yaml(bad)


# -- docker-compose.yml ------------------------------------------------------------------
@pytest.fixture(scope="module")
def compose() -> dict:
    return parse_yaml((ROOT / "docker-compose.yml").read_text())


def _env(service: dict) -> dict:
    env = service.get("environment") or {}
    if isinstance(env, list):   # the "- KEY=value" form
        env = dict(item.split("=", 1) for item in env)
    return env


def _port(endpoint: str) -> str:
    proto, _, address = endpoint.partition("/")
    assert proto == "tcp", endpoint
    return address.rsplit(":", 1)[1]


def _depends(service: dict) -> set:
    dep = service.get("depends_on") or []
    return set(dep) if isinstance(dep, (list, dict)) else {dep}


def test_compose_declares_the_six_services(compose):
    assert set(compose) <= {"services", "volumes", "networks"}
    assert set(compose["services"]) == set(SERVICES)


@pytest.mark.parametrize("name", SERVICES)
def test_each_service_runs_its_module_with_arguments_it_accepts(compose, name, monkeypatch):
    import importlib

    command = compose["services"][name]["command"]
    assert isinstance(command, list), "use the exec form: a JSON list"
    assert command[:3] == ["python", "-m", f"services.{name}"]
    assert (ROOT / "services" / name / "__main__.py").is_file()
    args = command[3:]
    if name == "router":
        assert args == [], "the router takes no arguments (its environment configures it)"
        return
    # parse the arguments with the service's own parser (run_service is replaced, nothing starts)
    module = importlib.import_module(f"services.{name}.__main__")
    from services.runtime import base_parser
    monkeypatch.setattr(module, "run_service", lambda n, build, argv, parser=None, **_:
                        (parser or base_parser(n)).parse_args(argv))
    parsed = module.main(args)
    assert parsed.scenario == "paper" and (ROOT / "scenarios" / "paper.toml").is_file()
    if name == "sim":
        assert parsed.mode == "lockstep"


def test_every_client_joins_the_router(compose):
    services = compose["services"]
    router_env = _env(services["router"])
    assert "ZENOH_CONNECT" not in router_env and "ZENOH_CONFIG" not in router_env
    listen = router_env["ZENOH_LISTEN"]
    port = _port(listen)
    health = services["router"].get("healthcheck")
    if health:
        assert port in " ".join(health["test"]), "the healthcheck probes another port"
    for name in SERVICES[1:]:
        env = _env(services[name])
        assert env.get("ZENOH_CONNECT") == f"tcp/router:{port}", name
        assert env.get("FLATNAV_PREFIX") == "flatnav", name
        assert "ZENOH_LISTEN" not in env and "ZENOH_CONFIG" not in env, name
        assert "router" in _depends(services[name]), name


def test_the_recording_lands_in_the_named_volume(compose):
    recorder = compose["services"]["recorder"]
    out = PurePosixPath(recorder["command"][recorder["command"].index("--out") + 1])
    mounts = [m.split(":") for m in recorder["volumes"]]
    assert any(out.is_relative_to(target) and source in (compose.get("volumes") or {})
               for source, target, *_ in mounts), f"{out} is not under a named volume"


def test_one_image_built_once_and_stopped_gently(compose):
    from services.recorder.__main__ import DRAIN_MAX_S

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
    module = argv[2].split(".")
    assert argv[2] == "services.router"
    assert (ROOT.joinpath(*module) / "__main__.py").is_file()


def test_dockerfile_copies_what_exists_and_what_the_install_needs(dockerfile):
    copies = _copies(dockerfile)
    assert copies
    for src, _ in copies:
        assert (ROOT / src).exists(), f"COPY {src}: not in the repository"
    copied = {PurePosixPath(src.rstrip("/")).as_posix() for src, _ in copies}
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    needed = {"pyproject.toml", project["project"]["readme"], "scenarios"}
    needed |= {p.rstrip("*") for p in project["tool"]["setuptools"]["packages"]["find"]["include"]}
    assert needed <= copied, f"not copied: {sorted(needed - copied)}"


def test_the_installed_package_finds_the_scenarios(dockerfile):
    # flatnav/scenarios.py: SCENARIO_DIR = <flatnav package>/../scenarios. A regular install
    # would move flatnav/ into site-packages, away from scenarios/: it must be editable, with
    # scenarios/ beside flatnav/ in the image.
    from pathlib import Path

    from flatnav import scenarios

    assert scenarios.SCENARIO_DIR == Path(scenarios.__file__).resolve().parent.parent / "scenarios"
    dest = {src.rstrip("/"): target for src, target in _copies(dockerfile)}
    assert dest["flatnav"].parent == dest["scenarios"].parent
    assert dest["flatnav"].name == "flatnav" and dest["scenarios"].name == "scenarios"
    installs = [rest for w, rest in dockerfile if w == "RUN" and "pip install" in rest]
    assert installs and all(" -e " in f" {r} " for r in installs), \
        "install in editable mode (a site-packages copy has no scenarios/ beside it)"
    workdir = [PurePosixPath(rest) for w, rest in dockerfile if w == "WORKDIR"][-1]
    assert dest["flatnav"].parent == workdir, "the editable install (pip install -e .) is of WORKDIR"
