"""The flight's second memory: the last payload of every key under the prefix, answered to
any query, and nothing else (no file, no acknowledgement: nobody waits for it).

A restarted node rebuilds itself from the bus (its checkpoint, the plan, the sim's last
state; services/runtime.py), and the recorder answers every key too. Both are needed when
the recorder dies with that node: killed together in lockstep, a restarted sim found no
state and started over at t = 0 (the flight stalled), and a restarted planner found no
checkpoint and planned the mission again (1.8 m RMS off the first plan). One of the two
outlives any double fault. A restarted memory starts with the latest message of every
latched topic (what may not come again: the plan, the checkpoints); what flows (states,
frames) it has again within a period.
"""

from __future__ import annotations

from flatnav.messages import BY_KEY
from services.runtime import NodeDriver, latest_payloads


class MemoryDriver(NodeDriver):
    def __init__(self, ctx, bus, node=None):
        super().__init__(ctx, bus, node)
        self.latest: dict[str, bytes] = {}
        bus.serve_store(self.latest)
        bus.subscribe_raw(self._handled, on_arrival=self._remember)
        latched = sorted({k for e in ctx.manifest.nodes.values() for k in e.latched})
        for key, payload in latest_payloads(bus, (BY_KEY[k] for k in latched)).items():
            self.latest.setdefault(key, payload)

    def _remember(self, key: str, payload: bytes) -> None:
        """On zenoh's thread, as it arrives: the next query already gets it."""
        self.latest[key] = payload

    def _handled(self, key: str, payload: bytes, _remembered) -> None:
        pass
