"""``python -m services.planner``: the planner node as its own process on Zenoh.

It also answers queries for the latest ``planner/plan``: a restarted control
service fetches the plan it would otherwise have missed. Arguments, config,
signals and exit codes: services/runtime.py.
"""

import sys

from flatnav.messages import PLANNER_PLAN
from services.planner.node import PlannerNode
from services.runtime import NodeDriver, run_service


def _build(cfg, bus, args) -> NodeDriver:
    bus.serve_latest(PLANNER_PLAN)
    return NodeDriver(PlannerNode(cfg, bus), bus)


def main(argv: list[str] | None = None) -> int:
    return run_service("planner", _build, argv,
                       direct=True)   # on the lockstep round trip: no thread hand-off


if __name__ == "__main__":
    sys.exit(main())
