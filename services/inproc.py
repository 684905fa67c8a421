"""``flatnav run --inproc``: every node of the manifest in one process on the in-process
bus, lockstep.

The same node classes run as separate processes on Zenoh (services/<name>/); here
the recorder is the bus's tap. Deterministic: the queue delivers messages in
publication order. The recording is written on a thread of its own (services/log_writer.py),
and what a service imports after its liveliness token (the manifest's ``warm``) is imported
here before the flight's clock starts: in one thread, the first detection would wait for it
(filterpy, about 0.6 s, in the wall time of every in-process flight).
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path

from flatnav.config import Config, config_to_dict
from flatnav.messages import MISSION_STATUS
from services.bus import InprocBus
from services.follow import Follower
from services.log_writer import BackgroundLog
from services.manifest import Manifest, load_manifest
from services.foxglove.convert import FoxgloveView
from services.mcap_log import McapLog, load_messages

SPIN_BATCH = 200   # messages delivered between progress checks


def run_inproc(cfg: Config, out: Path, progress: bool = True,
               manifest: Manifest | None = None) -> dict:
    manifest = manifest or load_manifest()
    for module in manifest.warm_modules(manifest.in_process()):
        importlib.import_module(module)
    out.mkdir(parents=True, exist_ok=True)
    bus = InprocBus()
    log = BackgroundLog(McapLog(out / "flight.mcap", bus.prefix, config=config_to_dict(cfg),
                                view=FoxgloveView(cfg)))
    bus.tap(log.write)
    follow = Follower(cfg, progress)   # no stall on the wall clock: the bus runs dry instead
    nodes = {name: manifest.build_node(name, cfg, bus) for name in manifest.in_process()}
    sim = nodes[manifest.leader]
    bus.subscribe(MISSION_STATUS, follow.on_status)
    follow.start()
    try:
        sim.start()
        while bus.spin(max_messages=SPIN_BATCH):
            follow.on_clock(sim.state.t)
            follow.check()
        if not sim.finished:
            raise RuntimeError(f"the mission stalled at t = {sim.state.t:.3f} s "
                               f"(diverged: {sim.diverged})")
    finally:
        log.close()
    follow.on_clock(sim.state.t)
    wall = follow.end()
    metrics = follow.metrics(cfg, load_messages(out / "flight.mcap"), wall)
    metrics["dropped_messages"] = bus.drops.total
    metrics["nodes"] = list(nodes)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return metrics
