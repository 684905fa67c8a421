"""Which CLOCK_MONOTONIC a time belongs to: the host's boot. Two processes on the same boot
share the clock (one machine, or containers on it), so a time one of them publishes on it is
the other's too; across hosts or reboots it means nothing."""

from __future__ import annotations

BOOT_ID = "/proc/sys/kernel/random/boot_id"


def boot_id(path: str = BOOT_ID) -> str:
    """This host's boot (its CLOCK_MONOTONIC's identity); "": unknown (never matches)."""
    try:
        with open(path) as f:
            return f.read().strip()
    except OSError:
        return ""
