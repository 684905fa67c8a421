"""The lockstep barrier (flatnav/lockstep.py): who is awaited, and when the sim may step."""
from flatnav.lockstep import Barrier, Member
from flatnav.messages import SIM_STATE, VISION_TARGET


def test_the_first_state_is_awaited_then_only_from_next_t():
    barrier, planner = Barrier(["planner"]), Member("planner")
    barrier.state_published(0.0)
    assert not barrier.open and barrier.waiting_on() == ["planner"]
    assert planner.state_awaited(0.0)
    barrier.on_ack(planner.ack(SIM_STATE.key, 0.0, now=0.0, next_t=5.0))
    assert barrier.open
    for t in (0.01, 2.0, 4.99):       # before next_t: the sim runs free
        barrier.state_published(t)
        assert barrier.open and not planner.state_awaited(t)
    barrier.state_published(5.0)
    assert not barrier.open and planner.state_awaited(5.0)
    barrier.on_ack(planner.ack(SIM_STATE.key, 5.0, now=5.0, next_t=None))
    barrier.state_published(100.0)    # next_t None: never awaited again
    assert barrier.open and not planner.state_awaited(100.0)


def test_an_ack_of_another_input_or_time_does_not_open_the_barrier():
    barrier = Barrier(["planner"])
    barrier.expect(VISION_TARGET.key, 1.0)
    barrier.on_ack(Member("planner").ack(VISION_TARGET.key, 0.9, now=1.0, next_t=3.0))
    assert not barrier.open and barrier.waits_for(VISION_TARGET.key)
    barrier.on_ack(Member("planner").ack(SIM_STATE.key, 1.0, now=1.0, next_t=3.0))
    assert not barrier.open
    barrier.on_ack(Member("planner").ack(VISION_TARGET.key, 1.0, now=1.0, next_t=3.0))
    assert barrier.open and barrier.next_state_t["planner"] == 3.0


def test_every_member_is_awaited_and_strangers_are_ignored():
    barrier = Barrier(["planner", "estimator"])
    barrier.state_published(0.0)
    assert barrier.waiting_on() == ["estimator", "planner"]
    barrier.on_ack(Member("camera").ack(SIM_STATE.key, 0.0, now=0.0, next_t=None))
    assert barrier.waiting_on() == ["estimator", "planner"] and "camera" not in barrier.next_state_t
    barrier.on_ack(Member("planner").ack(SIM_STATE.key, 0.0, now=0.0, next_t=None))
    assert barrier.waiting_on() == ["estimator"]
    barrier.on_ack(Member("estimator").ack(SIM_STATE.key, 0.0, now=0.0, next_t=0.5))
    assert barrier.open
    barrier.state_published(0.5)
    assert barrier.waiting_on() == ["estimator"]


def test_release_drops_the_awaits_of_one_key_only():
    barrier = Barrier(["planner"])
    barrier.expect(VISION_TARGET.key, 1.0)
    barrier.expect(VISION_TARGET.key, 1.1)
    barrier.state_published(1.1)
    barrier.release(VISION_TARGET.key)
    assert not barrier.waits_for(VISION_TARGET.key)
    assert barrier.awaiting == {("planner", SIM_STATE.key, 1.1)}


def test_an_ack_carries_the_member_and_its_next_time():
    ack = Member("planner").ack(VISION_TARGET.key, 2.5, now=2.6, next_t=None)
    assert (ack.service, ack.input, ack.input_t, ack.t, ack.next_t) == \
        ("planner", "vision/target", 2.5, 2.6, None)


def test_a_stale_ack_changes_nothing():
    barrier = Barrier(["planner"])
    barrier.state_published(5.0)
    barrier.on_ack(Member("planner").ack(SIM_STATE.key, 5.0, now=5.0, next_t=None))
    # an older ack of the same key arriving late (a resend, the bus's memory)
    barrier.on_ack(Member("planner").ack(SIM_STATE.key, 1.0, now=1.0, next_t=2.0))
    assert barrier.next_state_t["planner"] is None and barrier.acked[("planner", SIM_STATE.key)] == 5.0
    barrier.state_published(6.0)
    assert barrier.open and not barrier.awaits(SIM_STATE.key, 6.0)
    # the same ack again is not stale: a member acknowledges a resent input again
    barrier.on_ack(Member("planner").ack(SIM_STATE.key, 5.0, now=5.0, next_t=7.0))
    barrier.state_published(7.0)
    assert barrier.waiting_on() == ["planner"]
