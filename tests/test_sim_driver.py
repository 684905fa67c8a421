"""services/sim/driver.py on the in-process bus: a lockstep sim whose first state was lost
(published before a member's subscription had reached its router) sends it again once
nothing has moved for STALL_RESEND_S, and not before; a held sim does not."""
from types import SimpleNamespace

import pytest

from flatnav.config import Config
from flatnav.messages import LOCKSTEP_ACK, SIM_CAMERA, SIM_STATE, VISION_TARGET, LockstepAck
from services.bus import InprocBus
from services.sim.driver import STALL_RESEND_S, SimDriver
from services.sim.node import SimNode

pytestmark = pytest.mark.fast
MEMBERS = {"planner", "control"}


class _Alive:
    """What the driver needs of the bus: the liveliness set, and no remembered state."""
    def __init__(self):
        self.alive = set(MEMBERS)

    def watch_alive(self):
        return self.alive

    def fetch_latest(self, topic):
        return None


def _ack(bus, topic, t):
    bus.publish(LOCKSTEP_ACK, LockstepAck(t=t, service="planner", input=topic.key, input_t=t,
                                          next_t=0.0))


def _started():
    cfg = Config()
    bus = InprocBus("drv")
    node = SimNode(cfg, bus)
    ctx = SimpleNamespace(cfg=cfg, name="sim", manifest=SimpleNamespace(others=lambda n: MEMBERS))
    driver = SimDriver(ctx, _Alive(), node)
    driver.poll(100.0)          # every member alive: the first state goes out, to nobody
    bus.spin()
    assert node.started
    states, frames = [], []
    bus.subscribe(SIM_STATE, states.append)   # the subscriptions arrive late
    bus.subscribe(SIM_CAMERA, frames.append)
    return driver, node, bus, states, frames


def test_a_lost_first_state_is_sent_again_after_a_stall_and_not_before():
    driver, node, bus, states, frames = _started()
    driver.poll(100.0 + 0.5 * STALL_RESEND_S)
    bus.spin()
    assert states == [] and frames == []
    driver.poll(100.0 + 1.01 * STALL_RESEND_S)
    bus.spin()
    # t = 0 renders a frame, and its state waits for the frame's target: the frame again
    assert [f.time_s() for f in frames] == [0.0] and states == [] and driver.stall_resends == 1
    driver.poll(100.0 + 1.5 * STALL_RESEND_S)   # the clock restarts at each resend
    bus.spin()
    assert len(frames) == 1
    driver.poll(100.0 + 2.02 * STALL_RESEND_S)
    bus.spin()
    assert len(frames) == 2 and driver.stall_resends == 2


def test_a_lost_state_waiting_for_its_command_is_sent_again():
    driver, node, bus, states, frames = _started()
    _ack(bus, VISION_TARGET, 0.0)   # the frame's target: the state of t = 0 goes out ...
    bus.spin()
    assert [s.t for s in states] == [0.0] and node.barrier.waiting_on()
    states.clear()                  # ... and is lost on its way
    driver.poll(100.0)
    driver.poll(100.0 + 1.01 * STALL_RESEND_S)
    bus.spin()
    assert [s.t for s in states] == [0.0]


def test_a_held_sim_does_not_resend():
    driver, node, bus, states, frames = _started()
    driver.alive.discard("control")      # a member went away: the world waits for it
    driver.poll(100.0)
    assert node.held
    driver.poll(100.0 + 1.01 * STALL_RESEND_S)
    bus.spin()
    assert states == [] and driver.stall_resends == 0
