"""The dataflow manifest (services/dataflow.yml): every node declared once, typed.

Everything that needs to know the nodes derives from :class:`Manifest`: the
launcher (what to spawn, restart and stop, in which order, and each node's part in the
flight: its clock, the actuator, the recorder, the pseudo-terminal's ends), the in-process
run, replay (each node's inputs and outputs), the sim's wait list, access control
(services/access.py), the CLI's choices and docker-compose.yml (services/compose.py).
Each node's args are typed (``args_type``, services/args.py). ``python -m
services.manifest mermaid`` prints the dataflow as a mermaid diagram (docs/architecture.md).
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from typing import Annotated, Literal

import msgspec
import yaml

from flatnav.messages import BY_KEY, Topic
from services.args import NodeArgs, as_kwargs, descriptions, typed_args

DEFAULT_MANIFEST = Path(__file__).resolve().parent / "dataflow.yml"
ALL_TOPICS = "**"
LIVE_PROFILE = "live"   # the Foxglove live view (flatnav run --live), with any endpoint
Arg = str | int | float | bool


class ManifestError(ValueError):
    """A manifest that cannot be used (one line naming the node and the field)."""


class Clock(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The flight's clock: the node whose time the flight runs on (one per endpoint)."""
    progress: str          # the small, steady topic the launcher follows the flight's time on
    # wall time (no simulator): the node starts last, once every other is alive (its first
    # output is t = 0); its clean exit ends the flight, as do the mission's end and a
    # signal, and then the actuator is put in failsafe before anything stops
    wall: bool = False


class Actuator(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The node that drives the vehicle: at the end of a wall-clock flight the nodes that
    command it stop first, then it, once ``status`` (one of its outputs, with a
    ``failsafe`` field) says it sends failsafe frames."""
    status: str


class Endpoint(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """``flatnav run --endpoint NAME``: the profile it flies, and whether on wall time."""
    profile: str | None = None
    wall_time: bool = False   # a serial link or a real vehicle: never lockstep


class NodeEntry(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    inputs: list[str]
    outputs: list[str] = []
    node: str | None = None            # module:Class, built as Class(cfg, bus, **args)
    driver: str | None = None          # module:Class that runs it as a process
    module: str | None = None          # what `python -m` runs (default: services.node NAME)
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
    args_type: str | None = None       # module:Struct, the args typed (services/args.py)
    clock: Clock | None = None         # the flight's clock
    actuator: Actuator | None = None   # drives the vehicle
    records: str | None = None         # the arg naming the file it records the flight to
    run_args: dict[str, str] = {}      # arg -> the `flatnav run` option that sets it, if given
    pty: dict[str, Literal["device", "fd"]] = {}   # arg -> end of the launcher's pty pair
    in_loop: bool = False              # a lockstep member control may fly on (the estimator)
    warm: list[str] = []               # modules imported after it is alive, in the background


def load_class(path: str) -> type:
    """The class named ``module:Class``."""
    module, _, name = path.partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise ManifestError(f"cannot load {path}: {exc}") from None


class Manifest:
    def __init__(self, nodes: dict[str, NodeEntry], path: Path | None = None,
                 selected: bool = False, endpoints: dict[str, Endpoint] | None = None):
        """``selected``: the nodes of one endpoint (:meth:`select`), which may have no
        lockstep leader (the real Phantom: no simulator, everything on wall time), and have
        exactly one clock."""
        self.nodes = nodes
        self.path = path
        self.endpoints = endpoints if endpoints is not None else {"sim": Endpoint()}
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
            if e.in_loop and e.lockstep != "member":
                raise ManifestError(f"{name}.in_loop: only a lockstep member can be in the loop")
            if e.checkpoint is not None and e.checkpoint not in e.latched:
                raise ManifestError(f"{name}.checkpoint: must be one of its latched outputs")
            if e.node is None and e.driver is None:
                raise ManifestError(f"{name}: needs a node or a driver")
            for field in ("node", "driver", "args_type"):
                value = getattr(e, field)
                if value is not None and ":" not in value:
                    raise ManifestError(f"{name}.{field}: expected module:Class, got {value!r}")
            self._check_roles(name, e)
        leaders = [n for n, e in self.nodes.items() if e.lockstep == "leader"]
        if len(leaders) > 1 or not (leaders or selected):
            raise ManifestError(f"exactly one node must be the lockstep leader, got {leaders}")
        plain = [n for n, e in self.endpoints.items() if e.profile is None]
        if len(plain) != 1:
            raise ManifestError(f"exactly one endpoint must have no profile (the default), "
                                f"got {plain}")
        clocks = [n for n, e in self.nodes.items() if e.clock is not None]
        if selected and len(clocks) != 1:
            raise ManifestError(f"exactly one node of a flight must be its clock, got {clocks}")

    def _check_roles(self, name: str, e: NodeEntry) -> None:
        if e.clock is not None and e.clock.progress not in BY_KEY:
            raise ManifestError(f"{name}.clock.progress: unknown topic {e.clock.progress!r}")
        if e.actuator is not None and (e.actuator.status not in e.outputs or "failsafe" not in
                                       BY_KEY[e.actuator.status].type.__struct_fields__):
            raise ManifestError(f"{name}.actuator.status: must be one of its outputs, with a "
                                f"failsafe field")
        for field, named in (("records", [e.records] if e.records else []),
                             ("run_args", list(e.run_args)), ("pty", list(e.pty))):
            for arg in named:
                if arg not in e.args:
                    raise ManifestError(f"{name}.{field}: {arg!r} is not one of its args")
        if e.args_type is not None:
            try:
                typed_args(load_class(e.args_type), e.args)
                for args in e.profile_args.values():
                    typed_args(load_class(e.args_type), {**e.args, **args})
            except ValueError as exc:
                raise ManifestError(f"{name}.args: {exc}") from None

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
        return Manifest(nodes, self.path, selected=True, endpoints=self.endpoints)

    # -- derived views ---------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        return list(self.nodes)

    @property
    def default_endpoint(self) -> str:
        """The endpoint without a profile: what ``load_manifest()`` selects."""
        return next(n for n, e in self.endpoints.items() if e.profile is None)

    def flight_profile(self, endpoint: str | None = None, live: bool = False) -> str | None:
        """The profile(s) a flight selects: its endpoint's, and the live view's."""
        e = self.endpoints[endpoint or self.default_endpoint]
        return ",".join(p for p in (e.profile, LIVE_PROFILE if live else None) if p) or None

    def entry_point(self, name: str) -> list[str]:
        """What follows ``python -m`` to run the node as its own process: its own
        ``module``, or ``services.node NAME`` (services/node.py)."""
        module = self.nodes[name].module
        return [module] if module else ["services.node", name]

    @property
    def leader(self) -> str | None:
        """The lockstep leader (the sim); None on an endpoint without one (hardware)."""
        return next((n for n, e in self.nodes.items() if e.lockstep == "leader"), None)

    @property
    def clock(self) -> str | None:
        """The flight's clock (one per endpoint's selection; None: every profile's)."""
        clocks = [n for n, e in self.nodes.items() if e.clock is not None]
        return clocks[0] if len(clocks) == 1 else None

    @property
    def actuator(self) -> str | None:
        return next((n for n, e in self.nodes.items() if e.actuator is not None), None)

    @property
    def recorders(self) -> list[str]:
        """The nodes that record the flight to a file, the flight's own recording first."""
        return [n for n, e in self.nodes.items() if e.records]

    def publishers(self, key: str) -> list[str]:
        """The nodes that publish topic ``key``."""
        return [n for n, e in self.nodes.items() if key in e.outputs]

    def commanders(self, name: str) -> list[str]:
        """The nodes that publish what ``name`` takes in (what commands the actuator)."""
        return [n for n in self.nodes if n != name
                and set(self.nodes[n].outputs) & set(self.nodes[name].inputs)]

    def lockstep_members(self, in_process: bool = False) -> tuple[str, ...]:
        """The members; ``in_process``: only those that run on the in-process bus (there
        the recorder is the bus's tap, not a member)."""
        return tuple(n for n, e in self.nodes.items() if e.lockstep == "member"
                     and (e.node or not in_process))

    def in_loop_members(self) -> tuple[str, ...]:
        return tuple(n for n, e in self.nodes.items() if e.lockstep == "member" and e.in_loop)

    def others(self, name: str) -> set[str]:
        return set(self.nodes) - {name}

    def replayable(self) -> list[str]:
        return [n for n, e in self.nodes.items() if e.replay and e.node]

    def in_process(self) -> list[str]:
        """Nodes that run on the in-process bus (the recorder is the bus's tap there)."""
        return [n for n, e in self.nodes.items() if e.node]

    def warm_modules(self, names) -> list[str]:
        """What the nodes ``names`` import after they are alive (``warm``), each once."""
        return list(dict.fromkeys(m for n in names for m in self.nodes[n].warm))

    def stop_groups(self) -> list[list[str]]:
        """Node names grouped by stop order, first group first."""
        orders = sorted({e.stop for e in self.nodes.values()})
        return [[n for n, e in self.nodes.items() if e.stop == o] for o in orders]

    def latched_inputs(self, name: str) -> list[Topic]:
        """Inputs of ``name`` that another node latches (fetched when it starts)."""
        latched = {k for n, e in self.nodes.items() if n != name for k in e.latched}
        return [BY_KEY[k] for k in self.nodes[name].inputs if k in latched]

    def arg_help(self, name: str) -> dict[str, str]:
        """What each of the node's args means (its args_type's descriptions)."""
        e = self.nodes[name]
        return descriptions(self._args_type(name)) if e.args_type else {}

    def _args_type(self, name: str) -> type[NodeArgs]:
        cls = load_class(self.nodes[name].args_type)
        if not (isinstance(cls, type) and issubclass(cls, NodeArgs)):
            raise ManifestError(f"{name}.args_type: {self.nodes[name].args_type} is not a "
                                f"services.args.NodeArgs")
        return cls

    def typed_args(self, name: str, args: dict[str, Arg] | None = None) -> dict[str, Arg]:
        """The node's args (``args``: as given on its command line), checked against its
        ``args_type``, with the struct's defaults for those the manifest leaves out."""
        e = self.nodes[name]
        values = dict(e.args if args is None else args)
        if e.args_type is None:
            return values
        cls = self._args_type(name)
        try:
            return as_kwargs(typed_args(cls, values))
        except ValueError as exc:
            raise ManifestError(f"{name}.args: {exc}") from None

    def node_kwargs(self, name: str, args: dict[str, Arg] | None = None,
                    in_process: bool = True) -> dict:
        """Keyword arguments of the node class: its args, and its lockstep role
        (``in_process``: the flight's nodes are those of :meth:`in_process`)."""
        e = self.nodes[name]
        kwargs = self.typed_args(name, args)
        if e.lockstep == "leader":
            kwargs["lockstep_members"] = self.lockstep_members(in_process)
            kwargs["in_loop_members"] = self.in_loop_members()
        elif e.lockstep == "member":
            kwargs["service"] = name
        return kwargs

    def build_node(self, name: str, cfg, bus, args: dict[str, Arg] | None = None,
                   restore=None, in_process: bool = True):
        """The node; ``restore``: its checkpoint, for a node restarted mid-flight;
        ``in_process``: on the in-process bus with the others (False: its own process)."""
        e = self.nodes[name]
        if e.node is None:
            return None
        kwargs = self.node_kwargs(name, args, in_process)
        if restore is not None:
            kwargs["restore"] = restore
        return load_class(e.node)(cfg, bus, **kwargs)


def load_manifest(path: str | Path | None = None, profile: str | None = None,
                  everything: bool = False) -> Manifest:
    """The manifest's nodes for endpoint ``profile`` (see :meth:`Manifest.select`), or
    ``everything`` declared (docker compose)."""
    manifest = _read_manifest(Path(path) if path else DEFAULT_MANIFEST)
    return manifest if everything else manifest.select(profile)


def load_flight(path: str | Path | None = None, endpoint: str | None = None,
                live: bool = False) -> Manifest:
    """The nodes that fly with ``endpoint`` (None: the default), and the live view."""
    manifest = load_manifest(path, everything=True)
    return manifest.select(manifest.flight_profile(endpoint, live))


# libyaml's safe loader where PyYAML has it: the same data, read in a tenth of the time (every
# service reads the manifest as it starts)
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _read_manifest(p: Path) -> Manifest:
    try:
        data = yaml.load(p.read_text(encoding="utf-8"), Loader=_YAML_LOADER)
    except (OSError, yaml.YAMLError) as exc:
        raise ManifestError(f"{p}: cannot read the manifest: {exc}") from None
    if not isinstance(data, dict) or not set(data) <= {"nodes", "endpoints"} \
            or not isinstance(data.get("nodes"), dict):
        raise ManifestError(f"{p}: expected a mapping 'nodes' of node names to entries (and "
                            f"'endpoints')")
    try:
        endpoints = msgspec.convert(data.get("endpoints") or {"sim": {}}, dict[str, Endpoint])
    except msgspec.ValidationError as exc:
        raise ManifestError(f"{p}: endpoints: {exc}") from None
    nodes = {}
    for name, raw in data["nodes"].items():
        try:
            nodes[str(name)] = msgspec.convert(raw, NodeEntry)
        except msgspec.ValidationError as exc:
            raise ManifestError(f"{p}: node {name}: {exc}") from None
    try:
        return Manifest(nodes, p, endpoints=endpoints)
    except ManifestError as exc:
        raise ManifestError(f"{p}: {exc}") from None


def arg_flag(key: str) -> str:
    """The command-line flag of a node arg (``every_s`` -> ``--every-s``)."""
    return "--" + key.replace("_", "-")


def arg_flags(args: dict[str, Arg]) -> list[str]:
    """A node's args as ``python -m services.node NAME`` takes them."""
    return [x for key, value in args.items() for x in (arg_flag(key), str(value))]


def mermaid(manifest: Manifest) -> str:
    """The dataflow as a mermaid flowchart: an edge per topic from each node that publishes
    it to each node that takes it in; a node that takes every topic in (the recorder) is
    drawn once, from the bus; a node with profiles is labelled with them."""
    lines = ["flowchart LR"]
    for name, e in manifest.nodes.items():
        label = f"{name}<br/><i>{', '.join(e.profiles)}</i>" if e.profiles else name
        lines.append(f'  {name}["{label}"]')
    edges: dict[tuple[str, str], list[str]] = {}
    for name, e in manifest.nodes.items():
        for key in e.inputs:
            for pub in manifest.publishers(key):
                if key != ALL_TOPICS and pub != name:
                    edges.setdefault((pub, name), []).append(key)
    for (pub, sub), keys in edges.items():
        lines.append(f'  {pub} -- "{"<br/>".join(keys)}" --> {sub}')
    for name, e in manifest.nodes.items():
        if ALL_TOPICS in e.inputs:
            lines.append(f"  bus((every topic)) -.-> {name}")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    if argv[:1] != ["mermaid"]:
        print("usage: python -m services.manifest mermaid [MANIFEST]", file=sys.stderr)
        return 2
    sys.stdout.write(mermaid(load_manifest(argv[1] if len(argv) > 1 else None,
                                           everything=True)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
