"""``python -m services.control``: the control node as its own process on Zenoh.

Arguments, config, signals and exit codes: services/runtime.py.
"""

import sys

from services.control.node import ControlNode
from services.runtime import NodeDriver, run_service


def main(argv: list[str] | None = None) -> int:
    return run_service("control", lambda cfg, bus, args: NodeDriver(ControlNode(cfg, bus), bus),
                       argv, direct=True)   # on the lockstep round trip: no thread hand-off


if __name__ == "__main__":
    sys.exit(main())
