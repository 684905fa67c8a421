"""The sim's thrust sources (control or the card) and its vehicle-side rule of a lost link."""
import msgspec
import pytest

from flatnav.config import Config
from flatnav.messages import (CARD_OUTPUT, CONTROL_COMMAND, SIM_STATE, CardOutput,
                              ControlCommand, RefPoint)
from flatnav.state import VehicleState
from services.bus import InprocBus
from services.sim.node import SimNode

CFG = Config()
HOVER = [CFG.vehicle.m * CFG.vehicle.g / 4] * 4
TICKS_PER_S = round(CFG.control.rate_hz)


def _command(t, thrust):
    return ControlCommand(t=t, u=[CFG.vehicle.g, 0.0, 0.0, 0.0], thrust=thrust,
                          ref=RefPoint(x=0.0, y=0.0, z=15.0, yaw=0.0), mode="track",
                          saturated=False)


def _tilted_sim(bus, **kw):
    node = SimNode(CFG, bus, mode="realtime", **kw)
    node.sim.state = msgspec.structs.replace(VehicleState.at_rest(0.0, 0.0, 0.0, 15.0), roll=0.3)
    node.start()
    return node


def test_a_dead_link_levels_and_descends_instead_of_freezing_the_stick():
    bus = InprocBus("loss")
    node = _tilted_sim(bus)
    bus.publish(CONTROL_COMMAND, _command(0.0, HOVER))
    bus.spin()
    for _ in range(3 * TICKS_PER_S):   # 3 s without another command
        node.tick()
    held = round(CFG.sim.link_loss_s * TICKS_PER_S) + 1   # ticks at t = 0 .. 0.25 s inclusive
    assert node.link_lost_steps == 3 * TICKS_PER_S - held
    s = node.state
    assert abs(s.roll) < 0.02 and abs(s.pitch) < 0.02           # levelled
    assert s.vz == pytest.approx(-CFG.control.failsafe_descent_mps, abs=0.05)   # descending


def test_a_frozen_stick_is_what_happens_without_the_rule():
    # the same flight with a fresh command every tick: the tilt stays (the test above can fail)
    bus = InprocBus("fresh")
    node = _tilted_sim(bus)
    for k in range(TICKS_PER_S):
        bus.publish(CONTROL_COMMAND, _command(node.state.t, HOVER))
        bus.spin()
        node.tick()
    assert node.link_lost_steps == 0 and node.state.roll == pytest.approx(0.3, abs=0.01)


def test_hardware_in_the_loop_takes_the_thrusts_the_card_drives():
    bus = InprocBus("hil")
    node = SimNode(CFG, bus, mode="realtime", thrust_from=CARD_OUTPUT.key)
    states = []
    bus.subscribe(SIM_STATE, states.append)
    node.start()
    bus.publish(CONTROL_COMMAND, _command(0.0, [3.0] * 4))   # ignored: not the source
    bus.publish(CARD_OUTPUT, CardOutput(t=0.0, seq=1, codes=[0] * 4, words=[0] * 4,
                                        thrust=[2.5] * 4, armed=True, failsafe=False))
    bus.spin()
    for _ in range(10):
        node.tick()
        bus.spin()
    az = 4 * 2.5 / CFG.vehicle.m - CFG.vehicle.g
    assert node.state.vz == pytest.approx(az * node.state.t, rel=1e-6)


def test_thrusts_from_the_card_need_real_time():
    """The sim's args (services/sim/args.py), as every build of the node checks them; the
    estimator's are the sim's and more (services/estimator/args.py)."""
    from services.manifest import ManifestError, load_manifest

    manifest = load_manifest()
    for name in ("sim", "estimator"):
        with pytest.raises(ManifestError, match=f"{name}.args: thrusts from card/output .* "
                                                f"need mode realtime"):
            manifest.build_node(name, CFG, InprocBus(name),
                                {"mode": "lockstep", "thrust_from": CARD_OUTPUT.key})
        with pytest.raises(ManifestError, match=f"{name}.args: Invalid enum value 'sim/state' "
                                                f"- at .\\$.thrust_from."):
            manifest.typed_args(name, {"mode": "realtime", "thrust_from": "sim/state"})
