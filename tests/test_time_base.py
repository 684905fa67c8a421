"""flatnav/time_base.py: the camera's t = 0 on a local clock, from arrivals."""

import math

import pytest

from flatnav.time_base import MAX_LATENCY_S, TimeBase, choose_origin


def test_the_origin_is_the_least_latency_of_the_first_samples_and_then_stays():
    tb = TimeBase(3)
    tb.observe(0.0, 100.030)        # the first frame: slow
    tb.observe(0.1, 100.104)
    assert tb.origin is None        # not enough samples yet
    tb.observe(0.2, 100.203)
    assert tb.origin == pytest.approx(100.003)
    tb.observe(0.3, 100.3001)       # faster, but after the origin was set: it does not move
    assert tb.origin == pytest.approx(100.003)


def test_non_finite_samples_do_not_count():
    tb = TimeBase(1)
    tb.observe(math.nan, 5.0)
    tb.observe(0.0, math.inf)
    assert tb.origin is None and tb.seen == 0
    tb.observe(1.0, 6.5)
    assert tb.origin == pytest.approx(5.5)


def test_a_time_base_needs_a_sample():
    with pytest.raises(ValueError, match="at least one sample"):
        TimeBase(0)


BOOT = "6f1c2a9e-0000-4000-8000-000000000001"


def test_the_cameras_own_origin_is_taken_on_the_same_boot_once_the_arrivals_are_in():
    assert choose_origin(100.003, 100.0005, BOOT, BOOT) == 100.0005   # exact, not 2.5 ms late
    assert choose_origin(None, 100.0005, BOOT, BOOT) is None           # arrivals not in yet


@pytest.mark.parametrize("published, boot, local", [
    (None, "", BOOT),                              # never published: today's inference
    (100.0005, "another-boot", BOOT),              # another host or boot: another clock
    (100.0005, "", ""),                            # both unknown: never mixed
    (100.004, BOOT, BOOT),                         # after the arrivals' bound: not this clock
    (100.003 - MAX_LATENCY_S - 0.001, BOOT, BOOT),  # far before it: not this clock
])
def test_any_other_origin_falls_back_to_the_arrivals_bound(published, boot, local):
    assert choose_origin(100.003, published, boot, local) == 100.003
