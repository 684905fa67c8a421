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


def _acks_in_order(draw_next, n):
    """A member's acks of ``n`` inputs alternating between the state and the target keys, in
    time order, each with the ``next_t`` the member said then."""
    member = Member("planner")
    keys = (SIM_STATE.key, VISION_TARGET.key)
    return [member.ack(keys[i % 2], 0.1 * i, now=0.1 * i, next_t=draw_next(i)) for i in range(n)]


def test_acks_sent_again_or_late_change_nothing_property():
    """Random interleavings: the member's acks in order, with older acks of a key (resent, or
    the bus's memory delivered late) and repeats of the last one slipped in. The barrier
    says, after each in-order ack, what it says without them: it never opens early, and never
    waits for a state the member does not need (hypothesis)."""
    from hypothesis import given, settings, strategies as st

    @settings(max_examples=200, deadline=None)
    @given(st.data())
    def check(data):
        n = data.draw(st.integers(2, 12))
        nexts = data.draw(st.lists(st.one_of(st.none(), st.floats(0.0, 2.0)), min_size=n,
                                   max_size=n))
        acks = _acks_in_order(lambda i: nexts[i], n)
        clean, noisy = Barrier(["planner"]), Barrier(["planner"])
        for b in (clean, noisy):
            b.expect(VISION_TARGET.key, 1.0)
            b.state_published(0.0)
        latest: dict[str, float] = {}
        for ack in acks:
            clean.on_ack(ack)
            noisy.on_ack(ack)
            latest[ack.input] = ack.input_t
            older = [a for a in acks if a.input_t < latest.get(a.input, -1.0)]
            for extra in data.draw(st.lists(st.sampled_from(older), max_size=3)) if older else []:
                noisy.on_ack(extra)
            if data.draw(st.booleans()):
                noisy.on_ack(ack)   # the same ack again
            assert noisy.next_state_t == clean.next_state_t == {"planner": ack.next_t}
            assert noisy.awaiting == clean.awaiting and noisy.acked == clean.acked
        t = 10.0   # a later state: awaited exactly when the member's last next_t asks for it
        noisy.state_published(t)
        needed = acks[-1].next_t is not None and t >= acks[-1].next_t
        assert noisy.awaits(SIM_STATE.key, t) == needed

    check()
