"""``flatnav run --inproc``: every node of the manifest in one process on the in-process
bus, lockstep.

The same node classes run as separate processes on Zenoh (services/<name>/); here
the recorder is the bus's tap. Deterministic: the queue delivers messages in
publication order.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from flatnav.config import Config, config_to_dict
from flatnav.messages import MISSION_STATUS, MissionStatus
from flatnav.metrics import compute_metrics
from services.bus import InprocBus
from services.manifest import Manifest, load_manifest
from services.foxglove.convert import FoxgloveView
from services.mcap_log import McapLog, load_messages

PROGRESS_EVERY_S = 1.0     # wall seconds between progress lines


class Progress:
    def __init__(self, enabled: bool, stream=sys.stderr):
        self.enabled, self.stream = enabled, stream
        self._last = -1e9
        self._tty = enabled and stream.isatty()

    def show(self, t: float, phase: str, wall: float, force: bool = False) -> None:
        if not self.enabled or (wall - self._last < PROGRESS_EVERY_S and not force):
            return
        self._last = wall
        rate = f"{t / wall:5.1f}x real time" if wall > 0 else ""
        line = f"  t = {t:6.2f} s  phase {phase:<8} {rate}"
        self.stream.write(("\r" + line) if self._tty else line + "\n")
        if self._tty and force:
            self.stream.write("\n")
        self.stream.flush()


SPIN_BATCH = 200   # messages delivered between progress checks


def run_inproc(cfg: Config, out: Path, progress: bool = True,
               manifest: Manifest | None = None) -> dict:
    manifest = manifest or load_manifest()
    out.mkdir(parents=True, exist_ok=True)
    bus = InprocBus()
    log = McapLog(out / "flight.mcap", bus.prefix, config=config_to_dict(cfg),
                  view=FoxgloveView(cfg))
    bus.tap(log.write)
    phase = {"phase": "climb", "t": 0.0}

    def on_status(msg: MissionStatus) -> None:
        phase.update(phase=msg.phase, t=msg.t)

    nodes = {name: manifest.build_node(name, cfg, bus) for name in manifest.in_process()}
    sim = nodes[manifest.leader]
    bus.subscribe(MISSION_STATUS, on_status)
    bar = Progress(progress)
    wall0 = time.perf_counter()
    try:
        sim.start()
        while bus.spin(max_messages=SPIN_BATCH):
            bar.show(sim.state.t, phase["phase"], time.perf_counter() - wall0)
        if not sim.finished:
            raise RuntimeError(f"the mission stalled at t = {sim.state.t:.3f} s "
                               f"(diverged: {sim.diverged})")
    finally:
        log.close()
    wall = time.perf_counter() - wall0
    bar.show(sim.state.t, phase["phase"], wall, force=True)
    metrics = compute_metrics(cfg, load_messages(out / "flight.mcap"), wall)
    metrics["dropped_messages"] = bus.drops.total
    metrics["nodes"] = list(nodes)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return metrics
