"""``python -m services.router``: clients meet through it, it stops cleanly on SIGTERM."""
import os
import signal
import subprocess
import time

import pytest

from conftest import hover_state, service_argv, spin_until, unique_prefix
from flatnav.messages import SIM_STATE
from services.processes import free_port
from services.zenoh_bus import ZenohBus, ZenohConfigError, ZenohSettings, open_session

pytestmark = pytest.mark.timeout(120)


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if not k.startswith("ZENOH_")}
    env.update(extra)
    return env


def _client(endpoint, prefix, name):
    """A bus on the router at ``endpoint``, retried while the router comes up."""
    settings = ZenohSettings(connect=(endpoint,))
    deadline = time.monotonic() + 30.0
    while True:
        try:
            return ZenohBus(open_session(settings), prefix, name)
        except ZenohConfigError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def test_clients_meet_through_the_router_and_it_stops_on_sigterm(spawn):
    endpoint, prefix = f"tcp/127.0.0.1:{free_port()}", unique_prefix()
    proc = spawn(service_argv("router"), _env(ZENOH_LISTEN=endpoint), stderr=subprocess.PIPE)
    buses = []
    try:
        buses.append(_client(endpoint, prefix, "a"))
        buses.append(_client(endpoint, prefix, "b"))
        a, b = buses
        got = []
        b.subscribe(SIM_STATE, got.append)
        # resend until the subscription has reached the router (no fixed sleep)
        for t in range(1, 101):
            a.publish(SIM_STATE, hover_state(float(t)))
            if spin_until(b, lambda: got, 0.1):
                break
        assert got, "no sim/state went through the router"
        assert got[0].z == 15.0 and got[0].t >= 1.0
    finally:
        for bus in buses:
            bus.close()
    assert proc.poll() is None, "the router exited while clients were using it"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=10) == 0
    log = proc.stderr.read().decode()
    assert f"router up on {endpoint}" in log


def test_no_listen_endpoint_is_a_config_error(spawn):
    proc = spawn(service_argv("router"), _env(), stderr=subprocess.PIPE)
    assert proc.wait(timeout=60) == 2
    assert "ZENOH_LISTEN" in proc.stderr.read().decode()


def test_an_unusable_endpoint_is_a_bus_error(spawn):
    proc = spawn(service_argv("router"), _env(ZENOH_LISTEN="nosuchproto/127.0.0.1:1"),
                 stderr=subprocess.DEVNULL)
    assert proc.wait(timeout=60) == 4


@pytest.mark.integration
def test_the_round_trip_benchmark_runs_both_sides():
    from services.bench.round_trip import round_trips

    r = round_trips(n=20, rounds=2)
    assert r["n"] == 40 and r["bare_us"] > 0 and r["control_us"] > 0
    assert r["ratio"] == r["control_us"] / r["bare_us"]
    assert len(r["round_ratios"]) == 2 and all(x > 0 for x in r["round_ratios"])
    assert set(r["median_us"]) == {"bare", "codec", "bus", "control"}
    assert all(us > 0 for us in r["median_us"].values())
