"""flatnav/time_base.py: the camera's t = 0 on a local clock, from arrivals."""

import math

import pytest

from flatnav.time_base import TimeBase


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
