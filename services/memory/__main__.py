"""``python -m services.memory``: the memory node of services/dataflow.yml as its own process
(arguments, config, signals and exit codes: services/runtime.py)."""

import sys

from services.runtime import main

if __name__ == "__main__":
    sys.exit(main("memory"))
