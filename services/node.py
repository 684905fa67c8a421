"""``python -m services.node NAME [ARGS]``: node NAME of the dataflow manifest
(services/dataflow.yml) as its own process; arguments, config, signals and exit codes:
services/runtime.py. What the launcher, docker compose and replay run for every node
without a ``module`` of its own (:meth:`services.manifest.Manifest.entry_point`). An
unknown NAME exits 2 with one line naming the manifest's nodes."""

from __future__ import annotations

import os
import sys

from services.manifest import ManifestError, load_manifest
from services.runtime import EXIT_CONFIG, main


def run(argv: list[str], env=os.environ) -> int:
    if not argv or argv[0].startswith("-"):
        try:
            names = ", ".join(load_manifest(env.get("FLATNAV_MANIFEST"), everything=True).names)
        except ManifestError as exc:
            names = str(exc)
        print(f"usage: python -m services.node NAME [ARGS] (NAME: a node of the manifest: "
              f"{names})", file=sys.stderr)
        return EXIT_CONFIG
    return main(argv[0], argv[1:], env)


if __name__ == "__main__":
    sys.exit(run(sys.argv[1:]))
