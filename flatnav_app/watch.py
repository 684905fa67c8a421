"""``flatnav watch``: follow a flight that runs elsewhere, and end with the mission.

``flatnav run`` spawns the services and watches them. When something else starts them
(docker compose, services spread over several hosts: docs/deploy.md) this is the watching
half alone: it joins the router of ``ZENOH_CONNECT`` / ``ZENOH_CONFIG`` (required: it never
starts a router of its own), waits for every node of the manifest to hold its liveliness
token, prints progress from ``sim/target_truth`` and, at the end (``mission/status``
``done``, or ``ABORT_HOVER_S`` after an ``abort``), the mission summary of the messages it
saw, computed as ``flatnav run`` computes it (flatnav/metrics.py). Exit codes as ``flatnav
run``: 0 done, 3 aborted, 1 failed (services not up, nothing new from the sim for the stall
time), 2 bad usage or config (no router named).

It joins the flight, it does not hold it: the sim does not wait for it. A watcher that
comes up after the sim's first state says so and summarises what it saw (docker compose
starts it before the sim: services/compose.py).
"""

from __future__ import annotations

from collections import defaultdict
from typing import Mapping

from flatnav.config import Config
from flatnav.messages import DEFAULT_PREFIX, MISSION_STATUS, SIM_STATE, SIM_TARGET_TRUTH
from services.follow import Follower, Stalled
from services.launcher import LOCKSTEP_TIMEOUT_S, WATCH_S
from services.manifest import Manifest
from services.observers import WATCH_INPUTS
from services.processes import Harness, StartupError
from services.zenoh_bus import ZenohConfigError, ZenohSettings

STARTUP_TIMEOUT_S = 180.0   # every node alive: containers starting together on a busy machine


class WatchError(RuntimeError):
    """The flight could not be followed to its end (services not up, a stall)."""


class Watch(Follower):
    """The messages of a flight as they arrive on ``bus``, and whether it is over."""

    def __init__(self, cfg: Config, bus, progress: bool = False,
                 stall_s: float = LOCKSTEP_TIMEOUT_S):
        super().__init__(cfg, progress, stall_s)
        self.msgs: dict[str, list] = defaultdict(list)
        for topic in WATCH_INPUTS:
            bus.subscribe(topic, lambda msg, key=topic.key: self._on(key, msg))

    def _on(self, key: str, msg) -> None:
        self.msgs[key].append(msg)
        if key == SIM_TARGET_TRUTH.key:
            self.on_clock(msg.t)
        elif key == MISSION_STATUS.key:
            self.on_status(msg)

    def joined_at(self) -> float | None:
        """The time of the first state seen, when it is not the flight's first (0)."""
        states = self.msgs[SIM_STATE.key]
        return states[0].t if states and states[0].t > 0.0 else None


def watch(cfg: Config, manifest: Manifest, env: Mapping[str, str], prefix: str | None = None,
          progress: bool = True, startup_timeout_s: float = STARTUP_TIMEOUT_S,
          stall_s: float = LOCKSTEP_TIMEOUT_S) -> dict:
    """Follow the flight on the router named in ``env`` to its end; its metrics."""
    settings = ZenohSettings.from_env(env)
    if not (settings.connect or settings.config_file):
        raise ZenohConfigError("no router to join: set ZENOH_CONNECT (e.g. tcp/router:7447) or "
                         "ZENOH_CONFIG")
    prefix = prefix or env.get("FLATNAV_PREFIX") or DEFAULT_PREFIX
    harness = Harness(env, prefix, "watch")
    try:
        flight = Watch(cfg, harness.bus, progress, stall_s)
        try:
            harness.wait_alive(manifest.names, timeout_s=startup_timeout_s)
        except StartupError as exc:
            raise WatchError(str(exc)) from None
        flight.start()
        while not flight.over():
            harness.bus.spin(timeout=WATCH_S)
            try:
                flight.check()
            except Stalled as exc:
                raise WatchError(str(exc)) from None
        wall = flight.end()
        while harness.bus.spin(timeout=WATCH_S):   # what is already on its way (the end)
            pass
    finally:
        harness.close()
    metrics = flight.metrics(cfg, flight.msgs, wall)
    metrics["transport"] = "zenoh"
    metrics["watch_joined_at_s"] = flight.joined_at()
    return metrics
