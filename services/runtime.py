"""What every ``python -m services.node NAME`` runs: its manifest entry on a Zenoh session.

:func:`main` reads the node's entry in the dataflow manifest (services/manifest.py)
and builds, from (config, bus, entry):

- the node (``node``), on a bus that delivers as the entry says (``direct``,
  ``queued`` or ``batched``);
- the latched outputs it serves and the latched inputs it fetches when it starts
  (a restarted control gets the planner's plan);
- for a node with a ``checkpoint``: the latest one on the bus (the recorder remembers it
  when the node that published it died), the node built from it, then its
  ``catch_up`` with the latest message of each input;
- its driver (``driver``), or a :class:`NodeDriver` for a node that only reacts;
- once it is alive, the modules it needs only later (``warm``), imported (:func:`warm_up`)
  before its first message is handled: vision's filter (filterpy, and scipy's statistics
  behind it) is built at the first detection, and its token does not wait for 0.7 s of
  imports; its messages wait in the inbox meanwhile (in a background thread beside the
  handling, a first use racing the import lost vision once).

Until its latched inputs are delivered, the bus holds what arrives (:meth:`ZenohBus.hold`),
then delivers it in order before the catch-up: in real time the sim's states keep coming
while a restarted node starts, and a control without its plan yet would command them
towards the climb's reference (measured: three hover commands to the take-off point
2.5 m away after a SIGKILL of control in the path).

The loop delivers bus messages on the main thread and calls ``driver.poll(now)``
(monotonic wall seconds; returns how long it may sleep, or None) between
deliveries, until SIGTERM or SIGINT, or until the driver's ``done`` is true (its work is
over: the camera at the end of a video file); then ``driver.finish()`` (a node first
handles the messages already received, so the log is complete) and the session
is closed. Configuration: ``--scenario`` (name, TOML or JSON path, default
``paper``), ``--manifest``, one ``--<arg>`` per manifest arg, and the environment,
read here once (``FLATNAV_PREFIX``, ``FLATNAV_MANIFEST``, ``ZENOH_*``, see
services/zenoh_bus.py).

A service still running ``STUCK_DUMP_S`` after the signal writes every thread's stack to
its log (stderr), before the launcher's SIGKILL at ``STOP_TIMEOUT_S``: a service that does
not stop says where it is stuck.

Exit codes: 0 stopped by a signal (or the driver finished), 1 the service
failed, 2 bad arguments or config, 4 no zenoh session (router unreachable).
"""

from __future__ import annotations

import argparse
import faulthandler
import gc
import importlib
import logging
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Iterable, Mapping, Protocol

from flatnav.config import Config, ConfigError
from flatnav.messages import BY_KEY, DEFAULT_PREFIX, Topic, encode
from services.manifest import (Manifest, ManifestError, NodeEntry, arg_flag, load_class,
                               load_manifest)
from services.priority import set_priority
from services.scenarios import load_scenario
from services.zenoh_bus import ZenohBus, ZenohConfigError, ZenohSettings, open_session

EXIT_OK, EXIT_FAILED, EXIT_CONFIG, EXIT_BUS = 0, 1, 2, 4
SPIN_S = 0.05    # longest wait for a message, so a signal is seen promptly
BATCH_S = 0.02   # batched delivery: one wake-up per batch, not one per message
# SIGTERM to exit, then the launcher's SIGKILL (services/processes.py); defined here: the
# imports of services/processes.py (access control, subprocess, sockets) cost 30 ms a start
STOP_TIMEOUT_S = 10.0
STUCK_DUMP_S = 0.5 * STOP_TIMEOUT_S   # still running this long after the signal: stacks


class Driver(Protocol):
    def poll(self, now: float) -> float | None: ...
    def finish(self) -> None: ...


@dataclass(frozen=True)
class ServiceContext:
    """What a driver is built from."""
    name: str
    cfg: Config
    entry: NodeEntry
    manifest: Manifest
    args: dict          # the node's args as given on the command line, typed (args_type)


class StopRequest:
    """A stop asked for by a signal handler, which runs in the main thread between two of its
    bytecodes: it must take no lock. ``threading.Event.set`` takes the lock that the same
    thread holds inside ``Event.wait`` once its timeout is up, so a SIGTERM landing there
    hung the service until the launcher's SIGKILL (a recorder, its file left unfinished)."""

    def __init__(self):
        self._signals: list[int] = []   # list.append takes no lock

    def request(self, signum: int = signal.SIGTERM) -> None:
        self._signals.append(signum)

    @property
    def requested(self) -> bool:
        return bool(self._signals)

    def pause(self, s: float) -> None:
        """Wait ``s`` seconds, a signal handler free to run meanwhile."""
        time.sleep(s)


class NodeDriver:
    """A node that only reacts to messages; on stop it first handles what has arrived."""

    def __init__(self, ctx: ServiceContext, bus: ZenohBus, node):
        self.node, self.bus = node, bus

    def poll(self, now: float) -> float | None:
        return None

    def finish(self) -> None:
        while self.bus.spin():
            pass


def latest_of_each(topic, msgs: list) -> list:
    """What a starting node takes over of a latched input: its latest message, or, on a key
    several services publish to (``lockstep/ack``: a message naming its ``service``), the
    latest of each, in time order (a restarted sim's barrier needs every member's)."""
    if "service" not in topic.type.__struct_fields__:
        return [max(msgs, key=lambda m: m.time_s())] if msgs else []
    latest = {}
    for m in msgs:
        if m.service not in latest or m.time_s() > latest[m.service].time_s():
            latest[m.service] = m
    return sorted(latest.values(), key=lambda m: m.time_s())


def latest_payloads(bus, topics: Iterable[Topic]) -> dict[str, bytes]:
    """``bus.fetch_latest`` of each of ``topics``, encoded, by full key (in the order of
    ``topics``; those no peer holds left out): what a starting memory takes over."""
    latest = ((topic, bus.fetch_latest(topic)) for topic in topics)
    return {topic.full_key(bus.prefix): encode(msg) for topic, msg in latest
            if msg is not None}


def _arg_type(default):
    if isinstance(default, bool):
        return lambda s: s.lower() in ("1", "true", "yes", "on")
    return type(default)


def build_parser(name: str, entry: NodeEntry,
                 arg_help: Mapping[str, str] | None = None) -> argparse.ArgumentParser:
    """``arg_help``: what each arg means (:meth:`Manifest.arg_help`)."""
    p = argparse.ArgumentParser(prog=f"python -m services.node {name}",
                                description=f"flatnav {name} service on Zenoh")
    p.add_argument("--scenario", default=None,
                   help="scenario name, TOML or JSON path (default: paper)")
    p.add_argument("--prefix", default=None,
                   help=f"key prefix (default: $FLATNAV_PREFIX or {DEFAULT_PREFIX})")
    p.add_argument("--manifest", default=None,
                   help="dataflow manifest (default: $FLATNAV_MANIFEST or services/dataflow.yml)")
    p.add_argument("--profile", default=None,
                   help="the endpoint flown (hil, hardware; default: the simulator alone)")
    p.add_argument("--log-level", default="INFO", help="logging level (default: INFO)")
    for key, default in entry.args.items():
        what = (arg_help or {}).get(key)
        p.add_argument(arg_flag(key), dest=key, type=_arg_type(default), default=default,
                       help=f"{what} (default: {default})" if what else f"default: {default}")
    return p


def warm_up(modules: list[str], log: logging.Logger) -> threading.Thread | None:
    """Import ``modules`` in a daemon thread: what a node needs only later, after its token.
    A use before the import is done waits for it (the import lock); a failed import is
    logged, and the use then fails as it would have at the start."""
    if not modules:
        return None

    def run() -> None:
        start = time.perf_counter()
        for module in modules:
            try:
                importlib.import_module(module)
            except Exception:
                log.exception("warm import of %s failed", module)
                return
        log.info("warm imports in %.0f ms: %s", 1e3 * (time.perf_counter() - start),
                 ", ".join(modules))

    thread = threading.Thread(target=run, name="warm-imports", daemon=True)
    thread.start()
    return thread


def _manifest_for(argv: list[str], env: Mapping[str, str]) -> Manifest:
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--manifest", default=None)
    pre.add_argument("--profile", default=None)
    known, _ = pre.parse_known_args(argv)
    return load_manifest(known.manifest or env.get("FLATNAV_MANIFEST"), known.profile)


def main(name: str, argv: list[str] | None = None, env: Mapping[str, str] = os.environ) -> int:
    argv = sys.argv[1:] if argv is None else argv
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format=f"%(asctime)s {name} %(levelname)s %(message)s")
    log = logging.getLogger(f"flatnav.{name}")
    try:
        manifest = _manifest_for(argv, env)
        entry = manifest.nodes[name]
        arg_help = manifest.arg_help(name)
    except ManifestError as exc:
        log.error("%s", exc)
        return EXIT_CONFIG
    except KeyError:
        log.error("no node %r in the manifest for this endpoint (nodes: %s; a node with "
                  "profiles needs --profile)", name, ", ".join(manifest.names))
        return EXIT_CONFIG
    args = build_parser(name, entry, arg_help).parse_args(argv)
    logging.getLogger().setLevel(args.log_level.upper())
    try:   # before any bus: a wrong value is one line naming the node and the arg
        node_args = manifest.typed_args(name, {k: getattr(args, k) for k in entry.args})
    except ManifestError as exc:
        log.error("%s", exc)
        return EXIT_CONFIG
    try:
        _, cfg = load_scenario(args.scenario)
        settings = ZenohSettings.from_env(env)
    except ConfigError as exc:
        log.error("%s", exc)
        return EXIT_CONFIG
    prefix = args.prefix or env.get("FLATNAV_PREFIX") or DEFAULT_PREFIX
    set_priority(entry.priority, env, log)
    try:
        session = open_session(settings)
    except ZenohConfigError as exc:
        log.error("%s", exc)
        return EXIT_BUS

    stop = StopRequest()

    def on_signal(signum, _frame):
        log.info("%s received: stopping", signal.Signals(signum).name)
        faulthandler.dump_traceback_later(STUCK_DUMP_S)   # to stderr, the log
        stop.request()

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, on_signal)
    bus = ZenohBus(session, prefix, name, direct=entry.delivery == "direct")
    bus.hold()   # nothing is handled before the node has its latched inputs (the plan)
    try:
        ctx = ServiceContext(name, cfg, entry, manifest, node_args)
        checkpoint = bus.fetch_latest(BY_KEY[entry.checkpoint]) if entry.checkpoint else None
        if checkpoint is not None:
            log.info("restarted: going on from the checkpoint of t = %.3f s", checkpoint.t)
        try:
            node = manifest.build_node(name, cfg, bus, node_args, restore=checkpoint,
                                       in_process=False)
        except (ValueError, ManifestError) as exc:
            log.error("%s", exc)
            return EXIT_CONFIG
        for key in entry.latched:
            bus.serve_latest(BY_KEY[key])
        for topic in manifest.latched_inputs(name):
            for msg in latest_of_each(topic, bus.fetch_each(topic)):
                log.info("took over the latest %s (t = %.3f s)", topic.key, msg.time_s())
                with bus.lock:
                    bus.deliver(topic, msg)
        bus.release()   # what arrived meanwhile, in order, now that the node has the plan
        if checkpoint is not None and hasattr(node, "catch_up"):
            latest = {k: bus.fetch_latest(BY_KEY[k]) for k in entry.inputs}
            with bus.lock:
                node.catch_up(latest)
        try:
            driver = (load_class(entry.driver) if entry.driver else NodeDriver)(ctx, bus, node)
        except ConfigError as exc:   # what it needs besides the config (a key file)
            log.error("%s", exc)
            return EXIT_CONFIG
        gc.collect()
        gc.freeze()   # start-up objects (modules, textures, tables) leave the GC's scans
        bus.declare_alive(name)
        warming = warm_up(entry.warm, log)
        if warming is not None:
            # its first message waits for them: a first use racing the import on another
            # thread lost vision once in a fresh-clone CI run (2 of 33 targets, then none)
            warming.join()
        log.info("running on %s (prefix %s)", settings.connect or settings.config_file, prefix)
        batched = entry.delivery == "batched"
        while not stop.requested and not getattr(driver, "done", False):
            with bus.lock:   # a direct bus delivers under it: the node is never entered twice
                wait = driver.poll(time.monotonic())
            if batched:   # not on the critical path: wake once per batch, not per message
                stop.pause(BATCH_S)
                bus.spin()
            else:
                bus.spin(timeout=SPIN_S if wait is None else max(0.0, min(SPIN_S, wait)))
        with bus.lock:
            driver.finish()
        return EXIT_OK
    except Exception:
        log.exception("%s failed", name)
        return EXIT_FAILED
    finally:
        if bus.drops.total:
            log.info("dropped %d invalid messages: %s", bus.drops.total, dict(bus.drops.counts))
        bus.close()
