"""What `make test` needs besides the Python packages, checked before any test runs: one line
per missing piece, saying how to get it, and exit 1 (`make test` runs this first).

Capabilities are read from the process's effective set (/proc/self/status ``CapEff``), not
taken from being root: root in a default Docker container has no CAP_SYS_ADMIN, and a user
with RLIMIT_RTPRIO may use SCHED_FIFO without CAP_SYS_NICE.
"""

from __future__ import annotations

import os
import resource
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CAP_NET_ADMIN, CAP_SYS_ADMIN, CAP_SYS_NICE = 12, 21, 23   # linux/capability.h
FIFO_PRIORITY = 50   # the manifest's highest priority (services/dataflow.yml)


def effective_capabilities(status: str) -> int:
    """The CapEff mask of a /proc/<pid>/status text (0 if absent)."""
    for line in status.splitlines():
        if line.startswith("CapEff:"):
            return int(line.split()[1], 16)
    return 0


def has_capability(cap: int, status: str | None = None) -> bool:
    if status is None:
        status = Path("/proc/self/status").read_text()
    return bool(effective_capabilities(status) >> cap & 1)


def may_use_fifo(priority: int = FIFO_PRIORITY, status: str | None = None) -> bool:
    """Whether this process may take SCHED_FIFO at ``priority`` (services/priority.py)."""
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return has_capability(CAP_SYS_NICE, status) or soft == resource.RLIM_INFINITY \
        or soft >= priority


def docker_offline() -> Path:
    """The docker-offline tool tests/test_docker.py starts Docker with."""
    named = os.environ.get("FLATNAV_DOCKER_OFFLINE")
    return Path(named) if named else ROOT.parent / "shared" / "tools" / "docker-offline"


def missing() -> list[str]:
    """One line for each thing the tests need and this machine lacks."""
    out = []
    if shutil.which("openssl") is None:
        out.append("openssl (the TLS tests' certificates): apt-get install openssl")
    if shutil.which("ip") is None:
        out.append("ip (network-namespace hosts): apt-get install iproute2")
    for cap, name in ((CAP_NET_ADMIN, "CAP_NET_ADMIN"), (CAP_SYS_ADMIN, "CAP_SYS_ADMIN")):
        if not has_capability(cap):
            out.append(f"{name} (`ip netns add`, the multi-host tests): run the tests as root "
                       "on the host, or in a container started with --privileged")
    tool = docker_offline()
    if not os.access(tool, os.X_OK):
        out.append(f"{tool} (tests/test_docker.py starts Docker with it): put shared/ beside "
                   "the clone, or name the tool in FLATNAV_DOCKER_OFFLINE")
    if not (shutil.which("chromium") or shutil.which("chromium-browser")):
        out.append("chromium (the report's browser test): make browser")
    return out


def main() -> int:
    lines = missing()
    for line in lines:
        print(f"make test needs {line}", file=sys.stderr)
    if not may_use_fifo():
        # not a failure: the services fall back to normal scheduling, and the test of it
        # expects what this machine allows
        print(f"note: no SCHED_FIFO {FIFO_PRIORITY} here (CAP_SYS_NICE or RLIMIT_RTPRIO): "
              "the services run at normal priority", file=sys.stderr)
    return 1 if lines else 0


if __name__ == "__main__":
    sys.exit(main())
