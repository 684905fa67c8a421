"""Real-time scheduling for what carries the loop (state -> command -> vehicle).

A node with a ``priority`` in services/dataflow.yml runs its process under SCHED_FIFO at
that priority, and the zenoh router, which carries every one of their messages, at the
highest of them (:func:`router_priority`; services/router, the launcher's router process),
so that vision, the recorder, a progress line or a busy neighbour never delay a step on a
loaded machine. Set at the start of the process, before its zenoh session opens, so that
zenoh's threads inherit it. Without the right (CAP_SYS_NICE: not root, a container without it)
everything runs at normal priority, said once in the log; ``FLATNAV_REALTIME_PRIORITY=0``
turns it off.
"""

from __future__ import annotations

import logging
import os
from typing import Mapping

from services.manifest import Manifest

REALTIME_PRIORITY_ENV = "FLATNAV_REALTIME_PRIORITY"   # "0": every process at normal priority


def set_priority(priority: int, env: Mapping[str, str], log: logging.Logger) -> bool:
    """SCHED_FIFO at ``priority`` for the calling thread and the threads it starts; False
    (normal priority) when ``priority`` is 0, turned off, or not permitted."""
    if priority <= 0 or env.get(REALTIME_PRIORITY_ENV, "") == "0":
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:   # PermissionError: no CAP_SYS_NICE
        log.info("real-time scheduling not permitted (%s): normal priority", exc.strerror)
        return False
    log.info("real-time scheduling: SCHED_FIFO priority %d", priority)
    return True


def router_priority(manifest: Manifest) -> int:
    """The router carries every node's messages: the highest priority of them."""
    return max((e.priority for e in manifest.nodes.values()), default=0)
