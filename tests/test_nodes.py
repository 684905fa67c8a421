"""Node tests on the in-process bus: bad input never crashes a node."""
import math
import json

import msgspec
import numpy as np

from flatnav.config import Config
from flatnav.messages import (CONTROL_COMMAND, LOCKSTEP_ACK, PLANNER_PLAN, SIM_CAMERA, SIM_STATE,
                              VISION_TARGET, ControlCommand, LockstepAck, RawImage, RefPoint,
                              encode, stamp, to_builtins)
from flatnav.state import VehicleState
from services.bus import InprocBus
from services.control.node import ControlNode
from services.sim.node import SimNode
from services.vision.node import VisionNode


def _collect(bus, topic):
    got = []
    bus.subscribe(topic, got.append)
    return got


def _hover_state(t=10.0, z=15.0):
    return VehicleState(t=t, x=0.0, y=0.0, z=z, vx=0.0, vy=0.0, vz=0.0, roll=0.0, pitch=0.0,
                        yaw=0.0, roll_rate=0.0, pitch_rate=0.0, yaw_rate=0.0)


def test_bus_drops_and_counts_bad_payloads():
    bus = InprocBus("t1")
    got = _collect(bus, SIM_STATE)
    key = SIM_STATE.full_key("t1")
    state = to_builtins(_hover_state())
    for payload in (b"{not json", b'{"t": 1.0}', json.dumps({**state, "x": "a"}).encode(),
                    b'{"t": NaN}', json.dumps(state).replace("0.0", "1e400", 1).encode(),
                    b"[" * 100000):
        bus.publish_raw(key, payload)
    bus.publish(SIM_STATE, _hover_state())
    bus.spin()
    assert len(got) == 1 and bus.drops.counts["sim/state"] == 6


def test_control_goes_to_failsafe_on_an_invalid_state():
    bus = InprocBus("t2")
    ControlNode(Config(), bus)
    cmds = _collect(bus, CONTROL_COMMAND)
    bus.publish(SIM_STATE, _hover_state())
    bus.spin()
    assert cmds[-1].mode == "hover"
    bad = encode(_hover_state(t=10.01)).replace(b'"x":0.0', b'"x":NaN')
    assert b'"x":NaN' in bad
    bus.publish_raw(SIM_STATE.full_key("t2"), bad)
    bus.spin()
    assert cmds[-1].mode == "failsafe"
    assert all(np.isfinite(cmds[-1].thrust))


def test_control_ignores_an_infeasible_plan_and_tracks_a_feasible_one():
    from flatnav_app.cli import plan_from_scenario
    from flatnav.planner import plan_message
    from services.scenarios import load_scenario

    bus = InprocBus("t3")
    node = ControlNode(Config(), bus)
    bus.publish(PLANNER_PLAN, plan_message(plan_from_scenario(load_scenario("paper-experiment")[1])))
    bus.spin()
    assert node.commander.trajectory is None
    bus.publish(PLANNER_PLAN, plan_message(plan_from_scenario(load_scenario("paper")[1])))
    bus.spin()
    assert node.commander.trajectory is not None
    cmds = _collect(bus, CONTROL_COMMAND)
    bus.publish(SIM_STATE, _hover_state(t=7.0))
    bus.spin()
    assert cmds[-1].mode == "rejoin"     # still, beside a plan that moves: a transition onto it
    assert node.commander.rejoin is not None and node.commander.rejoin.t0 == 7.0


def _frame_msg(t, img):
    return RawImage.mono8(t, img)


def test_vision_reports_no_detection_on_degenerate_frames():
    cfg = Config()
    bus = InprocBus("t4")
    VisionNode(cfg, bus)
    out = _collect(bus, VISION_TARGET)
    h, w = cfg.camera.height, cfg.camera.width
    frames = [np.zeros((h, w), np.uint8), np.full((h, w), 255, np.uint8)]
    for i, img in enumerate(frames):
        bus.publish(SIM_CAMERA, _frame_msg(0.1 * (i + 1), img))
    empty = RawImage(timestamp=stamp(0.3), frame_id="camera", width=0, height=0,
                     encoding="mono8", step=0, data=b"")
    wrong = msgspec.structs.replace(_frame_msg(0.4, frames[0]), width=10)
    garbage = msgspec.structs.replace(_frame_msg(0.5, frames[0]), data=b"!!not an image!!")
    for msg in (empty, wrong, garbage):
        bus.publish(SIM_CAMERA, msg)
    # data that is not base64 on the wire: the bus drops it, the node never sees it
    not_base64 = to_builtins(_frame_msg(0.6, frames[0]))
    not_base64["data"] = "!!not base64!!"
    bus.publish_raw(SIM_CAMERA.full_key("t4"), json.dumps(not_base64).encode())
    bus.spin()
    assert len(out) == 5 and not any(m.detected for m in out)
    assert bus.drops.counts["sim/camera"] == 1


def _ack(bus, topic, t):
    bus.publish(LOCKSTEP_ACK, LockstepAck(t=t, service="planner", input=topic.key, input_t=t,
                                          next_t=0.0))
    bus.spin()


def test_sim_holds_a_state_after_a_frame_until_the_target_is_acknowledged():
    cfg = Config()
    bus = InprocBus("t5")
    sim = SimNode(cfg, bus)
    states = _collect(bus, SIM_STATE)
    frames = _collect(bus, SIM_CAMERA)
    sim.start()
    bus.spin()
    assert len(frames) == 1 and states == []   # frame 0 is out, state 0 waits for its target
    _ack(bus, VISION_TARGET, 0.0)
    assert [s.t for s in states] == [0.0]


def test_sim_waits_for_the_command_of_its_last_state_and_the_planner_acks():
    cfg = Config()
    bus = InprocBus("t6")
    sim = SimNode(cfg, bus)
    states = _collect(bus, SIM_STATE)
    sim.start()
    bus.spin()
    _ack(bus, VISION_TARGET, 0.0)
    hover = [cfg.vehicle.m * cfg.vehicle.g / 4] * 4
    cmd = ControlCommand(t=-1.0, u=[9.81, 0.0, 0.0, 0.0], thrust=hover,
                         ref=RefPoint(x=0.0, y=0.0, z=0.0, yaw=0.0), mode="hover",
                         saturated=False)
    bus.publish(CONTROL_COMMAND, cmd)  # not for the last state: ignored
    bus.spin()
    assert len(states) == 1 and sim.stale_commands == 1
    bus.publish(CONTROL_COMMAND, msgspec.structs.replace(cmd, t=0.0))
    bus.spin()
    assert len(states) == 1  # the planner has not acknowledged state 0 yet
    _ack(bus, SIM_STATE, 0.0)
    assert len(states) == 2 and np.isclose(states[-1].t, 1.0 / cfg.control.rate_hz)
    assert states[-1].z == 0.0  # hover thrust does not lift it off the ground


def test_drops_are_counted_each_time_and_logged_at_most_once_a_second(caplog):
    from services.bus import DropCounter

    now = [100.0]
    drops = DropCounter("t", clock=lambda: now[0])
    with caplog.at_level("WARNING", logger="flatnav.bus"):
        for dt in (0.0, 0.3, 0.6, 1.1, 1.2):
            now[0] = 100.0 + dt
            drops.drop("sim/state", "malformed")
    assert drops.counts["sim/state"] == 5 and drops.total == 5
    logged = [r.getMessage() for r in caplog.records]
    assert len(logged) == 2 and "(1 so far)" in logged[0] and "(4 so far)" in logged[1]


def test_the_planner_answers_an_input_sent_again_with_its_ack_and_its_status():
    """The router died with the planner's "done" and its ack of the last state: the sim sends
    that state again, and must hear "done" again, or it steps on, unawaited, for ever."""
    from flatnav.messages import MISSION_STATUS, PlannerState
    from services.planner.node import PlannerNode

    bus = InprocBus("t9")
    done = PlannerState(t=23.84, phase="done", detail="held the end of the plan for 1 s",
                        streak=0, window=[9.0, 24.0, 25.0], next_state_t=None,
                        acked={SIM_STATE.key: 23.84}, announced=True)
    PlannerNode(Config(), bus, restore=done)
    statuses, acks = _collect(bus, MISSION_STATUS), _collect(bus, LOCKSTEP_ACK)
    bus.publish(SIM_STATE, _hover_state(t=23.84))
    bus.spin()
    assert [(s.phase, s.t) for s in statuses] == [("done", 23.84)]
    assert [(a.input, a.input_t, a.next_t) for a in acks] == [(SIM_STATE.key, 23.84, None)]
    # a planner that has published a status repeats it as it was (the recorder keeps one)
    bus = InprocBus("t10")
    PlannerNode(Config(), bus)
    statuses, acks = _collect(bus, MISSION_STATUS), _collect(bus, LOCKSTEP_ACK)
    bus.publish(SIM_STATE, _hover_state(t=0.0))   # the first state: announced, acknowledged
    bus.spin()
    bus.publish(SIM_STATE, _hover_state(t=0.0))
    bus.spin()
    assert len(statuses) == 2 and encode(statuses[1]) == encode(statuses[0])
    assert len(acks) == 2 and encode(acks[1]) == encode(acks[0])


def test_a_restarted_vision_keeps_refusing_what_it_found_fixed_to_the_camera():
    # the shadow dropped in a climb (tests/test_vision_climb.py's frames): its place goes out
    # in vision/track, and a vision restarted from that checkpoint, fresh or stale, refuses it
    from test_vision_climb import CLIMB, SHADOW, _frame, _ground
    from flatnav.messages import SIM_ALTIMETER, VISION_TRACK, Altimeter

    cfg = Config()
    bus = InprocBus("t9")
    VisionNode(cfg, bus)
    tracks, targets = _collect(bus, VISION_TRACK), _collect(bus, VISION_TARGET)
    rng = np.random.default_rng(3)
    ground = _ground(rng)
    frames = [_frame(rng, ground, h, fixed=[SHADOW]) for h in CLIMB]
    for k, (h, img) in enumerate(zip(CLIMB[:20], frames)):
        bus.publish(SIM_ALTIMETER, Altimeter(t=k / 15, z=h))
        bus.publish(SIM_CAMERA, _frame_msg(k / 15, img))
        bus.spin()
    assert targets[0].detected and not targets[-1].detected
    fixed = tracks[-1].camera_fixed
    assert len(fixed) == 1 and math.hypot(fixed[0][0] - SHADOW[0], fixed[0][1] - SHADOW[1]) < 1.0
    for late in (0.0, 5.0):   # restarted at once, and with a stale checkpoint (a fresh track)
        again = InprocBus(f"t9{late:g}")
        VisionNode(cfg, again, restore=tracks[-1])
        out = _collect(again, VISION_TARGET)
        for k in range(20, len(CLIMB)):
            again.publish(SIM_ALTIMETER, Altimeter(t=late + k / 15, z=CLIMB[k]))
            again.publish(SIM_CAMERA, _frame_msg(late + k / 15, frames[k]))
            again.spin()
        assert out and not any(m.detected for m in out), late   # the hover: the shadow alone
