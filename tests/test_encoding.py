"""Every message type encodes from the core's outputs with the strict encoder (no enc_hook:
a numpy scalar in a message is a bug at its source, flatnav/messages.py), saturation
included: the numpy bool of ``clipped != u1`` on a numpy reference crashed control
in flight when u1 saturated in the hover after the plan."""
import msgspec
import numpy as np
import pytest

from conftest import FIXTURES
from flatnav.messages import (BY_KEY, CONTROL_COMMAND, PLANNER_PLAN, ControlCommand, RefPoint,
                              encode)
from flatnav.reference import ReferenceTrajectory
from flatnav.state import VehicleState
from services.bus import InprocBus
from services.control.node import ControlNode
from services.manifest import load_manifest
from services.mcap_log import load_messages
from services.scenarios import load_scenario

CFG = load_scenario(str(FIXTURES / "short.toml"))[1]
# on the estimate, with the emulated sensors: every topic a simulated flight can publish
ESTIMATE_CFG = msgspec.structs.replace(
    CFG, control=msgspec.structs.replace(CFG.control, state="estimate"),
    sensors=msgspec.structs.replace(CFG.sensors, imu=True, altimeter=True))


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    from services.inproc import run_inproc

    out = tmp_path_factory.mktemp("encoding")
    metrics = run_inproc(ESTIMATE_CFG, out, progress=False)   # every publish: encode()
    return metrics, load_messages(out / "flight.mcap")


def test_the_encoder_refuses_numpy_scalars():
    cmd = ControlCommand(t=0.0, u=[0.0] * 4, thrust=[0.0] * 4,
                         ref=RefPoint(x=0.0, y=0.0, z=0.0, yaw=0.0),
                         mode="hover", saturated=np.bool_(True))
    with pytest.raises(TypeError):
        encode(cmd)
    with pytest.raises(TypeError):
        encode(msgspec.structs.replace(cmd, saturated=False, t=np.float64(1.0)))


@pytest.mark.flight
def test_every_output_of_a_flight_encodes_and_is_recorded(flight):
    metrics, msgs = flight
    assert metrics["phase"] == "done"
    manifest = load_manifest()
    published = {k for n in manifest.in_process() for k in manifest.nodes[n].outputs}
    assert published and published <= set(msgs), published - set(msgs)
    for key in published:
        for msg in msgs[key][:50] + msgs[key][-50:]:
            assert msgspec.json.decode(encode(msg), type=BY_KEY[key].type) == msg


@pytest.mark.flight
def test_the_reference_is_python_floats_before_during_and_after_the_plan(flight):
    plan = flight[1][PLANNER_PLAN.key][0]
    tr = ReferenceTrajectory.from_plan_message(plan)
    for t in (tr.start - 1.0, 0.5 * (tr.start + tr.end), tr.end + 1.0):
        s = tr.sample(t)
        for v in (*s.x, *s.y, *s.z, *s.yaw):
            assert type(v) is float, (t, type(v))


@pytest.mark.flight
@pytest.mark.parametrize("when", ["climb", "track", "after the plan"])
@pytest.mark.parametrize("dz", [-0.6, 0.6])   # far below (u1 at its max) or above (u1 at 0,
                                             # or the failsafe where eq. 30 has no thrust)
def test_a_saturated_command_encodes(flight, when, dz):
    plan = flight[1][PLANNER_PLAN.key][0]
    bus = InprocBus("enc")
    # the paper's law alone: a transition (control.rejoin) would start at the vehicle
    node = ControlNode(msgspec.structs.replace(
        CFG, control=msgspec.structs.replace(CFG.control, rejoin=False)), bus)
    sent = []
    bus.subscribe(CONTROL_COMMAND, sent.append)
    if when != "climb":
        bus.publish(PLANNER_PLAN, plan)
        bus.spin()
    tr = ReferenceTrajectory.from_plan_message(plan)
    t = {"climb": 1.0, "track": 0.5 * (tr.start + tr.end), "after the plan": tr.end + 0.5}[when]
    ref, _ = node.commander.planned(t)
    bus.publish(BY_KEY["sim/state"], VehicleState.at_rest(t, ref.x[0], ref.y[0],
                                                          ref.z[0] + dz))
    bus.spin()   # the control node publishes through encode(): a numpy bool would raise here
    assert len(sent) == 1 and type(sent[0].saturated) is bool
    assert sent[0].saturated or (dz > 0 and sent[0].mode == "failsafe")
    assert sent[0].saturated or dz > 0


@pytest.mark.flight
def test_the_hardware_path_encodes_from_the_core_too(flight):
    """The topics a simulator flight does not publish are the hardware path's: the card's
    output from frames of the flight's own commands (saturated ones included), and the
    radio's status (flown end to end in tests/test_hil.py); the camera's frames and its t = 0
    (tests/test_camera_service.py)."""
    from flatnav.card import Card
    from flatnav.radio import RadioLink
    from flatnav.radio_link import encode_frame

    msgs = flight[1]
    assert set(BY_KEY) - set(msgs) <= {"card/output", "radio/status", "camera/image",
                                       "camera/time_base"}
    cmds = msgs[CONTROL_COMMAND.key]
    picked = [c for c in cmds if c.saturated][:5] + cmds[::200]
    link, card = RadioLink(CFG.radio), Card(CFG.radio)
    outputs = [card.tick(0.0)]
    for k, cmd in enumerate(picked):
        now = 0.01 * (k + 1)
        link.on_command(cmd, now)
        outputs += card.feed(encode_frame(link.next_frame(now)), now)
    assert len(outputs) > len(picked) / 2
    for out in outputs:
        assert msgspec.json.decode(encode(out), type=BY_KEY["card/output"].type) == out
