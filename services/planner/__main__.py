"""``python -m services.planner``: the planner node as its own process on Zenoh.

Arguments, config, signals and exit codes: services/runtime.py.
"""

import sys

from services.planner.node import PlannerNode
from services.runtime import NodeDriver, run_service


def main(argv: list[str] | None = None) -> int:
    return run_service("planner", lambda cfg, bus, args: NodeDriver(PlannerNode(cfg, bus), bus),
                       argv, direct=True)   # on the lockstep round trip: no thread hand-off


if __name__ == "__main__":
    sys.exit(main())
