"""What the processes that follow a flight take in: the launcher and ``flatnav watch``.

Neither is a node of the manifest. Each subscribes to what is declared here, and access
control (services/access.py) grants each exactly that, nothing written twice.
"""

from __future__ import annotations

from flatnav.messages import (BY_KEY, MISSION_STATUS, PLANNER_PLAN, SIM_CAMERA, SIM_STATE,
                              SIM_TARGET_TRUTH, VISION_TARGET, Topic)
from services.manifest import Manifest

# `flatnav watch`: what compute_metrics reads (sim/camera only for the count and times of the
# frames), but control/command: access control keeps it to the nodes that act on it and the
# recorder, so the summary's figures against the commanded reference (tracking error, u1,
# thrusts) are n/a there; the recording has them (flatnav plot, replay)
WATCH_INPUTS = (SIM_STATE, VISION_TARGET, SIM_TARGET_TRUTH, PLANNER_PLAN, MISSION_STATUS,
                SIM_CAMERA)


def launcher_inputs(manifest: Manifest) -> list[Topic]:
    """The launcher's: the mission's status (its end), each clock's progress topic, and each
    actuator's status (its failsafe frames at the end of a wall-clock flight)."""
    keys = [MISSION_STATUS.key]
    for e in manifest.nodes.values():
        keys += [e.clock.progress] if e.clock else []
        keys += [e.actuator.status] if e.actuator else []
    return [BY_KEY[k] for k in dict.fromkeys(keys)]
