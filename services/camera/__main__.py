"""``python -m services.camera --source SRC``: the camera node of services/dataflow.yml as its
own process (services/runtime.py). A source that cannot be opened exits 2 with one line,
before joining the bus."""

import argparse
import sys

from services.camera.capture import SourceError, open_source
from services.runtime import main

if __name__ == "__main__":
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--source", default="")
    known, _ = pre.parse_known_args()
    try:
        open_source(known.source).release()
    except SourceError as exc:
        print(f"camera: error: {exc}", file=sys.stderr)
        sys.exit(2)
    sys.exit(main("camera"))
