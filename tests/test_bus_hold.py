"""A starting service's bus holds direct deliveries until it has its latched inputs
(services/runtime.py): then it delivers them in arrival order."""
import pytest

from conftest import hover_state, spin_until, wait_until

pytestmark = pytest.mark.timeout(60)


def test_a_held_direct_bus_delivers_in_order_on_release(bus_factory):
    from flatnav.messages import SIM_STATE

    pub, sub = bus_factory("pub"), bus_factory("sub", direct=True)
    got, seen = [], []
    probe = bus_factory("probe")
    probe.subscribe(SIM_STATE, seen.append)
    sub.hold()
    sub.subscribe(SIM_STATE, got.append)
    assert spin_until(pub, lambda: False, 0.5) is False   # declarations reach the router
    for k in range(5):
        pub.publish(SIM_STATE, hover_state(0.01 * k))
    assert spin_until(probe, lambda: len(seen) == 5, 5.0)
    # they reached the held bus too (each session gets them on its own zenoh thread: the
    # probe's having them says nothing of the held one's, which CI once released first)
    assert wait_until(lambda: len(sub._held or []) == 5, 5.0)
    assert got == []
    sub.release()
    assert [m.t for m in got] == [0.0, 0.01, 0.02, 0.03, 0.04]
    pub.publish(SIM_STATE, hover_state(0.05))
    assert spin_until(probe, lambda: len(got) == 6, 5.0)
