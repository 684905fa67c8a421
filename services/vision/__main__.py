"""``python -m services.vision``: the vision node as its own process on Zenoh.

Arguments, config, signals and exit codes: services/runtime.py.
"""

import sys

from services.vision.node import VisionNode
from services.runtime import NodeDriver, run_service


def main(argv: list[str] | None = None) -> int:
    return run_service("vision", lambda cfg, bus, args: NodeDriver(VisionNode(cfg, bus), bus),
                       argv)


if __name__ == "__main__":
    sys.exit(main())
