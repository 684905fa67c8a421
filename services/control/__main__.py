"""``python -m services.control``: the control node as its own process on Zenoh.

On start it asks the planner for the latest plan, so a restarted control
service goes on tracking instead of falling back to the climb reference.
Arguments, config, signals and exit codes: services/runtime.py.
"""

import logging
import sys

from flatnav.messages import PLANNER_PLAN
from services.control.node import ControlNode
from services.runtime import NodeDriver, run_service

log = logging.getLogger("flatnav.control")


def _build(cfg, bus, args) -> NodeDriver:
    node = ControlNode(cfg, bus)
    plan = bus.fetch_latest(PLANNER_PLAN)
    if plan is not None:
        log.info("took over the plan of t = %.3f s from the planner", plan["t"])
        node.on_plan(plan)
    return NodeDriver(node, bus)


def main(argv: list[str] | None = None) -> int:
    return run_service("control", _build, argv,
                       direct=True)   # on the lockstep round trip: no thread hand-off


if __name__ == "__main__":
    sys.exit(main())
