"""The bookkeeping of second tries at missed samples (services/second_try.py): which numbers
a reported gap wants, when it is asked for again, and when it is given up."""
from services.second_try import RETRY_DELAYS_S, Gaps


def test_a_gap_wants_the_numbers_after_the_last_delivered():
    gaps = Gaps()
    gaps.delivered("a", 7, "p/vision/track")
    gaps.delivered("b", 100, "p/x")
    gap = gaps.missed("a", 3, now=10.0)
    assert gap.wanted == {8, 9, 10} and gap.first == 8 and gap.key == "p/vision/track"
    assert gap.due == 10.0 + RETRY_DELAYS_S[0]
    assert gaps.missed("c", 2, now=10.0) is None   # nothing delivered from it


def test_each_wanted_number_is_taken_once():
    gaps = Gaps()
    gaps.delivered("a", 0, "k")
    gap = gaps.missed("a", 2, now=0.0)
    assert gaps.take(gap, 1) and not gaps.take(gap, 1)
    assert not gaps.take(gap, 5)            # a later one the cache also sent: not wanted
    assert gap.wanted == {2}


def test_tries_follow_the_delays_and_the_last_gives_up():
    delays = (0.1, 0.2, 0.4)
    gaps = Gaps(delays)
    gaps.delivered("a", 0, "k")
    gap = gaps.missed("a", 1, now=0.0)
    assert gaps.due(0.05) == [] and gaps.due(0.1) == [gap]
    now = 0.1
    for delay in delays[1:]:
        assert gaps.asked(gap, now)          # nothing came: asked again later
        assert gaps.next_due() == now + delay
        now += delay
    assert not gaps.asked(gap, now)          # the last try: given up, no longer open
    assert gaps.open == [] and gaps.next_due() is None


def test_a_gap_filled_is_closed_and_settle_returns_what_is_still_wanted():
    gaps = Gaps()
    gaps.delivered("a", 0, "k1")
    gaps.delivered("b", 0, "k2")
    done = gaps.missed("a", 1, now=0.0)
    left = gaps.missed("b", 2, now=0.0)
    gaps.take(done, 1)
    assert gaps.asked(done, 0.1) and done not in gaps.open
    gaps.take(left, 1)
    assert gaps.close_all() == [left] and left.wanted == {2}
    assert gaps.open == []
