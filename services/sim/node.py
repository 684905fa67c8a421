"""sim service: the vehicle and camera of flatnav/sim/simulation.py on the bus.

Two ways to advance one control period (ZOH thrusts):

- ``lockstep``: when the command for the last published state has arrived and
  the lockstep barrier (flatnav/lockstep.py) is open: every member has
  acknowledged the states it asked to see, and, while the mission still uses
  targets (``TARGET_PHASES``), the target of each frame. A state that follows a
  frame is published only once that frame's target is acknowledged, so the
  planner always sees a frame's target after the states before the frame and
  before the states after it. The sim never runs ahead of the mission logic:
  the same flight on every transport and at every speed.
- ``realtime``: the service calls :meth:`SimNode.tick` every control period of
  wall time, with the latest command received.

In both, the thrusts a period applies are the vehicle link's (flatnav/vehicle_link.py): the
latest command received, or, once it is older than ``sim.link_loss_s``, the vehicle's own
levelling descent, so a dead link is never a frozen stick; a scheduled
``faults.command_gaps`` window loses the commands of its states in lockstep as in real
time. Each gap is logged when it starts and when commands are back: the steps without a
fresh command, the drift and the tilt meanwhile.

The thrusts come from ``control/command`` (endpoint ``sim``) or, in hardware in the loop,
from the joystick card's ``card/output`` (``thrust_from``): what the card drives, after
the radio, the serial link and the DAC's 16-bit codes.

The sim stops advancing when the mission is done, or ``ABORT_HOVER_S`` after
an abort (so the log shows the hover).
"""

from __future__ import annotations

import logging
import math
from typing import Callable, Iterable

from flatnav.config import Config, estimator_in_loop
from flatnav.lockstep import Barrier
from flatnav.messages import (CARD_OUTPUT, CONTROL_COMMAND, LOCKSTEP_ACK, MISSION_STATUS,
                              SENSORS_ALTIMETER, SENSORS_IMU, SIM_ALTIMETER, SIM_CAMERA,
                              SIM_STATE, SIM_TARGET_TRUTH, VISION_TARGET, CardOutput,
                              ControlCommand, ImuSample, LockstepAck, MissionStatus)
from flatnav.mission import TARGET_PHASES
from flatnav.sim.simulation import Frame, FrameSlot, Simulation
from flatnav.vehicle_link import VehicleLink
from services.bus import Bus

log = logging.getLogger("flatnav.sim")

ABORT_HOVER_S = 1.0   # keep flying this long after an abort


class SimNode:
    def __init__(self, cfg: Config, bus: Bus, mode: str = "lockstep",
                 lockstep_members: Iterable[str] = ("planner",),
                 thrust_from: str = CONTROL_COMMAND.key, in_loop_members: Iterable[str] = ()):
        """Args as services/sim/args.py types them; ``in_loop_members``: the lockstep
        members control may fly on (their manifest entries' ``in_loop``)."""
        self.cfg, self.bus, self.mode = cfg, bus, mode
        self.sim = Simulation(cfg)
        self.link = VehicleLink(cfg)
        self.barrier = Barrier(lockstep_members)
        # members that acknowledge every frame's target in every phase: the estimator, when
        # control flies on it (the targets it fuses must not race the states)
        self._target_members = [m for m in lockstep_members
                                if m in in_loop_members and estimator_in_loop(cfg)]
        self._mission_members = [m for m in lockstep_members if m not in in_loop_members]
        self._gate_members = self._mission_members + self._target_members   # while gated
        # realtime: renders the frame slots a step reached away from the stepping thread
        # (services/sim/driver.py), which must not wait for them; None: rendered here
        self.frame_worker: Callable[[list[FrameSlot]], None] | None = None
        self.stale_commands = 0
        self.late_commands = 0
        self.link_lost_steps = 0
        self._lost: tuple | None = None   # realtime: (state, last command's t) at a lost link
        self.finished = False
        self.started = False
        self.held = False   # lockstep: a node of the flight is missing, the world waits
        self._abort_t: float | None = None
        self._phase = "climb"
        # lockstep: the command for the state; realtime: the latest command or card output
        self._command: ControlCommand | CardOutput | None = None
        self._state_published = False
        self._due: list[FrameSlot] = []   # frame slots reached, not yet rendered
        self._unacked: dict[float, Frame] = {}   # lockstep: frames whose targets are awaited
        if thrust_from == CARD_OUTPUT.key:
            bus.subscribe(CARD_OUTPUT, self.on_command)
        else:
            bus.subscribe(CONTROL_COMMAND, self.on_command)
        bus.subscribe(MISSION_STATUS, self.on_status)
        if mode == "lockstep":
            bus.subscribe(LOCKSTEP_ACK, self.on_ack)

    @property
    def state(self):
        return self.sim.state

    @property
    def diverged(self) -> bool:
        return self.sim.diverged

    @property
    def can_step(self) -> bool:
        return not (self.finished or self.sim.diverged)

    @property
    def _frames_gate(self) -> bool:
        return self.mode == "lockstep" and self._phase in TARGET_PHASES

    def resume(self, state) -> None:
        """Before :meth:`start`: go on from ``state``, the last state the sim published
        before it was restarted (the mission status and the latest ack are delivered too,
        from the bus's memory), instead of from the ground at t = 0."""
        self.sim.resume(state)
        self.link.resume()
        log.info("resuming from the state at t = %.3f s", state.t)

    def start(self) -> None:
        self.started = True
        self._due = self.sim.frames_due()
        self._publish_step()

    def _publish_state(self) -> None:
        """Publish the current state, unless a frame's target is still being waited for."""
        self._state_published = False
        if self.mode == "lockstep":
            if self.barrier.waits_for(VISION_TARGET.key):
                return   # on_ack publishes it
            self.barrier.state_published(self.state.t)
        self._state_published = True
        self.bus.publish(SIM_STATE, self.state)

    def resend_waiting(self) -> None:
        """Lockstep: send again what the barrier waits on (a node was restarted, or the router
        was, and what was in flight is lost): the frames whose targets are awaited and the
        state waiting for its command."""
        if self.mode != "lockstep" or not self.can_step:
            return
        for frame in self._unacked.values():
            self.bus.publish(SIM_ALTIMETER, frame.altimeter)
            self.bus.publish(SIM_CAMERA, frame.image)
        if self._state_published:
            self.bus.publish(SIM_STATE, self.state)

    def on_status(self, msg: MissionStatus) -> None:
        self._phase = msg.phase
        if msg.phase == "abort" and self._abort_t is None:
            self._abort_t = msg.t
        if not self.started:
            return
        if self.mode == "lockstep" and self._phase not in TARGET_PHASES:
            # the planner no longer waits for frames (the estimator still does)
            self.barrier.release(VISION_TARGET.key, self._mission_members)
            self._unacked = {t: f for t, f in self._unacked.items()
                             if self.barrier.awaits(VISION_TARGET.key, t)}
            if not self._state_published:
                self._publish_state()
        if msg.phase == "done":
            self.finished = True
        if self.mode == "lockstep":
            self._try_lockstep()

    def on_ack(self, msg: LockstepAck) -> None:
        self.barrier.on_ack(msg)
        self._unacked = {t: f for t, f in self._unacked.items()
                         if self.barrier.awaits(VISION_TARGET.key, t)}
        if not self.started:
            return
        if not self._state_published:
            self._publish_state()
        self._try_lockstep()

    def on_command(self, cmd: ControlCommand | CardOutput) -> None:
        if not self.started:
            return
        if self.mode == "realtime":
            if cmd.t <= self.state.t:
                self._command = cmd
            return
        if cmd.t != self.state.t or not self.can_step:
            self.stale_commands += 1
            return
        self._command = cmd
        self._try_lockstep()

    def hold(self, held: bool) -> None:
        """Lockstep: do not step while ``held`` (a node of the flight is not alive), so that
        nothing it should see or record goes by meanwhile."""
        self.held = held
        if not held and self.mode == "lockstep" and self.started:
            self._try_lockstep()

    def _try_lockstep(self) -> None:
        if (self._command is not None and self._state_published and self.barrier.open
                and self.can_step and not self.held):
            cmd, self._command = self._command, None
            self._advance_with(cmd)

    def tick(self) -> None:
        """Realtime: one control period with the latest command (no thrust before the first)."""
        if not self.can_step:
            return
        cmd, t = self._command, self.state.t
        self._advance_with(cmd)
        if cmd is not None and self._lost is None and cmd.t != t:
            self.late_commands += 1   # the command for this state has not arrived in time

    def _advance_with(self, cmd: ControlCommand | CardOutput | None) -> None:
        """One period with the thrusts the vehicle's link rule gives for ``cmd``
        (flatnav/vehicle_link.py); each gap is logged when it starts and ends."""
        state = self.state
        step = (self.link.step(state) if cmd is None
                else self.link.step(state, cmd.t, cmd.thrust))
        if step.lost:
            if self._lost is None:
                self._lost = (state, self.link.last_t)
                log.warning("no fresh command since t = %s s: levelling and descending at "
                            "t = %.3f s", "-" if self.link.last_t is None
                            else f"{self.link.last_t:.3f}", state.t)
            self.link_lost_steps += 1
        elif self._lost is not None:
            self._log_link_back()
        self._advance(step.thrust)

    def _log_link_back(self) -> None:
        (lost, last_t), s = self._lost, self.state
        self._lost = None
        last_t = lost.t if last_t is None else last_t
        log.warning("commands back at t = %.3f s: %d steps without a fresh command (since "
                    "t = %.3f s); meanwhile drifted %.3f m horizontally, tilt %.4f -> %.4f rad, "
                    "vz %.3f m/s", s.t, round((s.t - last_t) * self.cfg.control.rate_hz),
                    last_t, math.hypot(s.x - lost.x, s.y - lost.y),
                    math.hypot(lost.roll, lost.pitch), math.hypot(s.roll, s.pitch), s.vz)

    def _emit_frames(self) -> None:
        if self.frame_worker is not None:
            self.frame_worker(self._due)
            self._due = []
            return
        gate = self._frames_gate
        for slot in self._due:
            frame = self.sim.frame(slot)
            if frame.image is not None and (gate or (self.mode == "lockstep"
                                                     and self._target_members)):
                self.barrier.expect(VISION_TARGET.key, frame.truth.t,
                                    self._gate_members if gate else self._target_members)
                if self.barrier.awaits(VISION_TARGET.key, frame.truth.t):
                    self._unacked[frame.truth.t] = frame
            self.publish_frame(frame)
        self._due = []

    def publish_frame(self, frame: Frame) -> None:
        """A rendered frame's messages: its truth, and its altimeter and image unless the
        link lost it."""
        self.bus.publish(SIM_TARGET_TRUTH, frame.truth)
        if frame.image is not None:
            self.bus.publish(SIM_ALTIMETER, frame.altimeter)
            self.bus.publish(SIM_CAMERA, frame.image)

    def _publish_step(self) -> None:
        """The frames of the step and its final state. While frames gate the step, frames
        first (the state waits for their targets); otherwise the state first, so the
        command is computed while the frames render. The sensor samples of the step go
        first: the estimator has them before the state that closes the step."""
        for sample in self.sim.take_samples():
            self.bus.publish(SENSORS_IMU if isinstance(sample, ImuSample) else SENSORS_ALTIMETER,
                             sample)
        if self._frames_gate:
            self._emit_frames()
            self._publish_state()
        else:
            self._publish_state()
            self._emit_frames()

    def _advance(self, thrust) -> None:
        self._due += self.sim.advance(thrust)
        if self.sim.diverged:
            log.error("vehicle state diverged at t = %.3f s", self.sim.diverged_at)
            return
        if self._abort_t is not None and self.state.t >= self._abort_t + ABORT_HOVER_S:
            self.finished = True
        self._publish_step()
