"""The dataflow manifest (services/dataflow.yml): every node declared once, typed.

Everything that needs to know the nodes derives from :class:`Manifest`: the
launcher (what to spawn, restart and stop, in which order), the in-process run,
replay (each node's inputs and outputs), the sim's wait list, the CLI's choices
and docker-compose.yml (:func:`compose_file`; ``python -m services.manifest
compose`` prints it, and a test checks the committed file against it).
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from typing import Annotated, Literal

import msgspec
import yaml

from flatnav.messages import BY_KEY, Topic

DEFAULT_MANIFEST = Path(__file__).resolve().parent / "dataflow.yml"
ALL_TOPICS = "**"
ROUTER_PORT = 7447   # the deployment router's port inside the compose network
Arg = str | int | float | bool


class ManifestError(ValueError):
    """A manifest that cannot be used (one line naming the node and the field)."""


class NodeEntry(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    inputs: list[str]
    outputs: list[str] = []
    node: str | None = None            # module:Class, built as Class(cfg, bus, **args)
    driver: str | None = None          # module:Class that runs it as a process
    module: str | None = None          # what `python -m` runs (default services.<name>)
    latched: list[str] = []
    checkpoint: str | None = None      # an output it restores from when restarted
    delivery: Literal["direct", "queued", "batched"] = "queued"
    restart: int = 3
    lockstep: Literal["leader", "member"] | None = None
    replay: bool = False
    replay_order: Literal["recorded", "time"] = "recorded"
    stop: int = 0
    args: dict[str, Arg] = {}
    volumes: list[str] = []
    devices: list[str] = []            # docker compose devices (host:container), hardware
    profiles: list[str] = []           # runs only with one of these endpoints (none: always)
    without: list[str] = []            # ... and never with these (the sim: not on hardware)
    profile_args: dict[str, dict[str, Arg]] = {}   # args that an endpoint overrides
    compose_args: dict[str, Arg] = {}  # args a container overrides (docker compose)
    ports: list[str] = []              # docker compose ports (host:container), on loopback
    priority: Annotated[int, msgspec.Meta(ge=0, le=99)] = 0   # SCHED_FIFO (1-99): the loop's path


def load_class(path: str) -> type:
    """The class named ``module:Class``."""
    module, _, name = path.partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise ManifestError(f"cannot load {path}: {exc}") from None


class Manifest:
    def __init__(self, nodes: dict[str, NodeEntry], path: Path | None = None,
                 selected: bool = False):
        """``selected``: the nodes of one endpoint (:meth:`select`), which may have no
        lockstep leader (the real Phantom: no simulator, everything on wall time)."""
        self.nodes = nodes
        self.path = path
        self._check(selected)

    def _check(self, selected: bool) -> None:
        for name, e in self.nodes.items():
            for field in ("inputs", "outputs", "latched"):
                for key in getattr(e, field):
                    if key != ALL_TOPICS and key not in BY_KEY:
                        raise ManifestError(f"{name}.{field}: unknown topic {key!r} (known: "
                                            f"{', '.join(BY_KEY)}; new topics go in "
                                            f"flatnav/messages.py)")
            if not set(e.latched) <= set(e.outputs):
                raise ManifestError(f"{name}.latched: only outputs can be latched")
            if e.checkpoint is not None and e.checkpoint not in e.latched:
                raise ManifestError(f"{name}.checkpoint: must be one of its latched outputs")
            if e.node is None and e.driver is None:
                raise ManifestError(f"{name}: needs a node or a driver")
            for field in ("node", "driver"):
                value = getattr(e, field)
                if value is not None and ":" not in value:
                    raise ManifestError(f"{name}.{field}: expected module:Class, got {value!r}")
        leaders = [n for n, e in self.nodes.items() if e.lockstep == "leader"]
        if len(leaders) > 1 or not (leaders or selected):
            raise ManifestError(f"exactly one node must be the lockstep leader, got {leaders}")

    def select(self, profile: str | None) -> "Manifest":
        """The nodes that fly with ``profile`` (None: the simulator alone; several joined
        by commas, e.g. ``hil,live``: an endpoint and the live view), with their args."""
        chosen = [p for p in (profile or "").split(",") if p]
        nodes = {}
        for name, e in self.nodes.items():
            if e.profiles and not set(chosen) & set(e.profiles) or set(chosen) & set(e.without):
                continue
            args = dict(e.args)
            for p in chosen:
                args.update(e.profile_args.get(p, {}))
            nodes[name] = msgspec.structs.replace(e, args=args)
        return Manifest(nodes, self.path, selected=True)

    # -- derived views ---------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        return list(self.nodes)

    def module(self, name: str) -> str:
        return self.nodes[name].module or f"services.{name}"

    @property
    def leader(self) -> str | None:
        """The lockstep leader (the sim); None on an endpoint without one (hardware)."""
        return next((n for n, e in self.nodes.items() if e.lockstep == "leader"), None)

    def lockstep_members(self) -> tuple[str, ...]:
        return tuple(n for n, e in self.nodes.items() if e.lockstep == "member")

    def others(self, name: str) -> set[str]:
        return set(self.nodes) - {name}

    def replayable(self) -> list[str]:
        return [n for n, e in self.nodes.items() if e.replay and e.node]

    def in_process(self) -> list[str]:
        """Nodes that run on the in-process bus (the recorder is the bus's tap there)."""
        return [n for n, e in self.nodes.items() if e.node]

    def stop_groups(self) -> list[list[str]]:
        """Node names grouped by stop order, first group first."""
        orders = sorted({e.stop for e in self.nodes.values()})
        return [[n for n, e in self.nodes.items() if e.stop == o] for o in orders]

    def latched_inputs(self, name: str) -> list[Topic]:
        """Inputs of ``name`` that another node latches (fetched when it starts)."""
        latched = {k for n, e in self.nodes.items() if n != name for k in e.latched}
        return [BY_KEY[k] for k in self.nodes[name].inputs if k in latched]

    def node_kwargs(self, name: str, args: dict[str, Arg] | None = None) -> dict:
        """Keyword arguments of the node class: its args, and its lockstep role."""
        e = self.nodes[name]
        kwargs = dict(e.args if args is None else args)
        if e.lockstep == "leader":
            kwargs["lockstep_members"] = self.lockstep_members()
        elif e.lockstep == "member":
            kwargs["service"] = name
        return kwargs

    def build_node(self, name: str, cfg, bus, args: dict[str, Arg] | None = None,
                   restore=None):
        """The node; ``restore``: its checkpoint, for a node restarted mid-flight."""
        e = self.nodes[name]
        if e.node is None:
            return None
        kwargs = self.node_kwargs(name, args)
        if restore is not None:
            kwargs["restore"] = restore
        return load_class(e.node)(cfg, bus, **kwargs)


COMPOSE_PROFILES = ("hardware", "live")   # profiles docker compose offers


def load_manifest(path: str | Path | None = None, profile: str | None = None,
                  everything: bool = False) -> Manifest:
    """The manifest's nodes for endpoint ``profile`` (see :meth:`Manifest.select`), or
    ``everything`` declared (docker compose)."""
    manifest = _read_manifest(Path(path) if path else DEFAULT_MANIFEST)
    return manifest if everything else manifest.select(profile)


def _read_manifest(p: Path) -> Manifest:
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ManifestError(f"{p}: cannot read the manifest: {exc}") from None
    if not isinstance(data, dict) or set(data) != {"nodes"} or not isinstance(data["nodes"], dict):
        raise ManifestError(f"{p}: expected one mapping, 'nodes', of node names to entries")
    nodes = {}
    for name, raw in data["nodes"].items():
        try:
            nodes[str(name)] = msgspec.convert(raw, NodeEntry)
        except msgspec.ValidationError as exc:
            raise ManifestError(f"{p}: node {name}: {exc}") from None
    try:
        return Manifest(nodes, p)
    except ManifestError as exc:
        raise ManifestError(f"{p}: {exc}") from None


# -- docker compose --------------------------------------------------------------------

def arg_flag(key: str) -> str:
    """The command-line flag of a node arg (``every_s`` -> ``--every-s``)."""
    return "--" + key.replace("_", "-")


def arg_flags(args: dict[str, Arg]) -> list[str]:
    """A node's args as ``python -m services.<name>`` takes them."""
    return [x for key, value in args.items() for x in (arg_flag(key), str(value))]


def _service_command(manifest: Manifest, name: str, scenario: str, args: dict,
                     profiles: list[str]) -> list[str]:
    cmd = ["python", "-m", manifest.module(name), "--scenario", scenario]
    if profiles:
        cmd += ["--profile", profiles[0]]
    return cmd + arg_flags(args)


IMAGE = "flatnav:latest"   # built locally by the router's service, never pulled
MISSION = "mission"   # the compose service that follows the flight and ends `up` with its code
REPLAY = "replay"     # the compose profile (and service) that replays the recording


def _compose_client(**depends_on: str) -> dict:
    """What every client of the router shares (built anew each time: no YAML anchors)."""
    return {"environment": {"ZENOH_CONNECT": f"tcp/router:{ROUTER_PORT}",
                            "FLATNAV_PREFIX": "flatnav"},
            "depends_on": {name: {"condition": c} for name, c in
                           {"router": "service_healthy", **depends_on}.items()},
            **_compose_stop()}


def _compose_stop() -> dict:
    return {"init": True, "stop_signal": "SIGTERM", "stop_grace_period": "15s"}


def _compose_watch(scenario: str) -> dict:
    """The one-shot service ``docker compose up --exit-code-from mission`` ends with:
    ``flatnav watch`` prints progress and the summary, and exits with the mission's code;
    compose then stops the others (the recorder finishes the file in the volume)."""
    return {"image": IMAGE, "pull_policy": "never",
            "command": ["python", "-m", "flatnav_app.cli", "watch", "--scenario", scenario],
            **_compose_client()}


def _compose_replay(manifest: Manifest, volumes: list[str], out: str) -> dict:
    """``docker compose run --rm replay [--service NAME]``: a recorded flight fed again to a
    fresh node (in its container, no router), its outputs compared with the recording."""
    return {"image": IMAGE, "pull_policy": "never",
            "entrypoint": ["python", "-m", "flatnav_app.cli", "replay", out],
            "command": ["--service", manifest.replayable()[0]],
            "volumes": [f"{v}:ro" for v in volumes], "profiles": [REPLAY], **_compose_stop()}
SECRETS_DIR = "secrets"          # next to docker-compose.yml, written by services.access
SECRET_PREFIX = "flatnav-"
RUN_SECRETS = "/run/secrets"     # where compose mounts them


def _secrets_hook(services: dict) -> dict:
    """Compose's side of access control: the router reads its config (and through it the
    user dictionary) from secrets, each client its own password (a node as itself, the
    mission watcher as ``watch``; the replay uses no router); the compose file's
    ``secrets`` section, pointing at the files ``python -m services.access`` writes."""
    from services.access import DICTIONARY, PASSWORD_SUFFIX, ROUTER_CONFIG, WATCH

    # zenoh reads a config file by its extension: the secret's name keeps it
    files = {"router.json5": ROUTER_CONFIG, "users": DICTIONARY}
    router = services["router"]
    router["environment"] = {"ZENOH_CONFIG": f"{RUN_SECRETS}/{SECRET_PREFIX}router.json5"}
    router["secrets"] = [f"{SECRET_PREFIX}router.json5", f"{SECRET_PREFIX}users"]
    for name, svc in services.items():
        if name in ("router", REPLAY):
            continue
        user = WATCH if name == MISSION else name
        files[user] = user + PASSWORD_SUFFIX
        svc["environment"].update({"ZENOH_USER": user, "ZENOH_PASSWORD_FILE":
                                   f"{RUN_SECRETS}/{SECRET_PREFIX}{user}"})
        svc["secrets"] = [SECRET_PREFIX + user]
    # ${FLATNAV_SECRETS}: another folder of them (a test's); compose's own interpolation
    return {SECRET_PREFIX + k: {"file": f"${{FLATNAV_SECRETS:-./{SECRETS_DIR}}}/{f}"}
            for k, f in files.items()}


def compose_file(manifest: Manifest, scenario: str = "paper") -> str:
    """docker-compose.yml for the manifest: the router, one container per node, the
    mission watcher and the replay profile."""
    services = {"router": {
        "build": ".", "image": IMAGE, "pull_policy": "build",
        "command": ["python", "-m", "services.router"],
        "environment": {"ZENOH_LISTEN": f"tcp/0.0.0.0:{ROUTER_PORT}"},
        "healthcheck": {"test": ["CMD", "python", "-c", "import socket; socket.create_connection"
                                 f"(('127.0.0.1', {ROUTER_PORT}), 1)"],
                        "interval": "1s", "timeout": "2s", "retries": 30},
        **_compose_stop()},
        MISSION: _compose_watch(scenario)}
    volumes = {}
    for name, e in manifest.nodes.items():
        profiles = [p for p in e.profiles if p in COMPOSE_PROFILES]
        if e.profiles and not profiles:
            continue   # hardware in the loop: the launcher wires it (a pseudo-terminal)
        args = {**e.args, **(e.profile_args.get(profiles[0], {}) if profiles else {}),
                **e.compose_args}
        # the leader starts after the watcher: it is subscribed before the first state
        after = {MISSION: "service_started"} if name == manifest.leader else {}
        svc = {"image": IMAGE, "pull_policy": "never",
               "command": _service_command(manifest, name, scenario, args, profiles),
               **_compose_client(**after)}
        if e.volumes:
            svc["volumes"] = list(e.volumes)
            volumes.update({v.split(":", 1)[0]: None for v in e.volumes})
        if profiles:
            svc["profiles"] = profiles
        if e.devices:
            svc["devices"] = list(e.devices)
        if e.ports:
            svc["ports"] = list(e.ports)
        services[name] = svc
    recorder = manifest.nodes.get("recorder")
    if recorder is not None and recorder.volumes and manifest.replayable():
        services[REPLAY] = _compose_replay(manifest, recorder.volumes, str(recorder.args["out"]))
    secrets = _secrets_hook(services)
    header = ("# Generated from services/dataflow.yml by `python -m services.manifest compose`;\n"
              "# tests/test_deploy_files.py checks that it is up to date. Do not edit by hand.\n"
              "#   docker compose build\n"
              "#   docker compose up --exit-code-from mission   # flies the `paper` mission,\n"
              "#       prints progress and the summary, ends with the mission's exit code\n"
              "#   docker compose --profile hardware up --exit-code-from mission   # + the radio\n"
              "#   docker compose --profile live up --exit-code-from mission   # + the Foxglove\n"
              "#       live view on ws://127.0.0.1:8765\n"
              "#   docker compose run --rm replay [--service NAME]   # replay the recording\n"
              "#   docker compose down -v   # remove the containers and the recording's volume\n"
              "# One image, built once by the router service, shared by every service\n"
              "# (pull_policy: never on the others: nothing is pulled from a registry). The\n"
              "# router listens on 0.0.0.0 inside its container, on the compose network only.\n"
              "# docs/deploy.md: several hosts, routers per site, TLS.\n"
              "# Access control (services/access.py): make the secrets first, fresh, with\n"
              f"#   python -m services.access {SECRETS_DIR} --readable --dictionary "
              f"{RUN_SECRETS}/{SECRET_PREFIX}users\n"
              "#   (or FLATNAV_SECRETS=DIR for another folder of them)\n")
    body = yaml.safe_dump({"services": services, "volumes": volumes, "secrets": secrets},
                          sort_keys=False, default_flow_style=None, width=100)
    return header + body.replace("null\n", "{}\n")


def main(argv: list[str]) -> int:
    if argv[:1] != ["compose"]:
        print("usage: python -m services.manifest compose [MANIFEST]", file=sys.stderr)
        return 2
    sys.stdout.write(compose_file(load_manifest(argv[1] if len(argv) > 1 else None,
                                                everything=True)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
