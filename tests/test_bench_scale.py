"""K vehicles on one router (services/bench/scale.py): the round trip from
the subscriber's arrivals, an access control over several prefixes, and K = 1, 2 flights of
``short`` in real time on one router process (figures present and sane, never timed)."""
import os

import pytest

from conftest import processes_with
from flatnav.messages import CONTROL_COMMAND, SIM_STATE, ControlCommand, RefPoint, encode
from flatnav.state import VehicleState
from services.access import access_control, roles
from services.bench.scale import linear_fit, round_trips
from services.manifest import load_manifest


def _command(t: float) -> bytes:
    return encode(ControlCommand(t=t, u=[9.81, 0.0, 0.0, 0.0], thrust=[1.6] * 4,
                                 ref=RefPoint(x=0.0, y=0.0, z=15.0, yaw=0.0), mode="track",
                                 saturated=False))


def test_round_trips_pair_each_state_with_the_first_command_of_its_time():
    states = [(10.0, encode(VehicleState.at_rest(0.01, 0.0, 0.0, 15.0))),
              (10.5, encode(VehicleState.at_rest(0.02, 0.0, 0.0, 15.0)))]
    commands = [(10.002, _command(0.01)),
                (10.004, _command(0.01)),    # a second command of 0.01 (failsafe): not counted
                (10.503, _command(0.02)),
                (11.0, _command(0.03))]      # no state of 0.03 seen: not a round trip
    assert sorted(round_trips(states, commands)) == pytest.approx([0.002, 0.003])


def test_linear_fit_of_a_line():
    slope, intercept = linear_fit([1, 2, 4], [3.0, 5.0, 9.0])
    assert slope == pytest.approx(2.0) and intercept == pytest.approx(1.0)


def _users(acl, message, flow, key):
    ids = {r["id"] for r in acl["rules"] if message in r["messages"] and flow in r["flows"]
           and key in r["key_exprs"]}
    return {p["subjects"][0] for p in acl["policies"] if ids & set(p["rules"])}


def test_access_control_over_several_prefixes_gives_each_the_same_rights():
    acl = access_control(roles(load_manifest(everything=True)), ["a", "b"])
    assert {r["id"] for r in acl["rules"]} == {
        r["id"] for r in access_control(roles(load_manifest(everything=True)), "a")["rules"]}
    for p in ("a", "b"):
        assert _users(acl, "put", "ingress", f"{p}/control/command") == {"control"}
        assert _users(acl, "put", "ingress", f"{p}/sim/state") == {"sim"}
        assert _users(acl, "liveliness_token", "ingress", f"{p}/live/sim") == {"sim"}
    assert _users(acl, "put", "ingress", "c/control/command") == set()


@pytest.mark.integration
@pytest.mark.timeout(900)
def test_k_vehicles_share_one_router(tmp_path, monkeypatch):
    """``flatnav bench --quick``'s scaling rows: K = 1 and 2 flights of ``short`` in real
    time on one router process, each under its own prefix."""
    import services.bench.scale as bench_scale
    from flatnav_app.bench import bench_scale as bench
    from services.mcap_log import read_log

    runs = []
    real = bench_scale.scale_sweep
    monkeypatch.setattr(bench_scale, "scale_sweep",
                        lambda *a, **kw: runs.extend(real(*a, **kw)) or runs)
    try:
        rows = {r["name"]: r for r in bench(3, {"tmp": tmp_path, "quick": True})}
    finally:   # every process of the flights and the router stopped, even on failure
        assert processes_with(f"scale{os.getpid()}k") == []
    assert [r["k"] for r in runs] == [1, 2]
    prefixes = [v["prefix"] for r in runs for v in r["vehicles"]]
    assert len(set(prefixes)) == 3
    for r in runs:
        assert r["errors"] == [] and r["completed"] == r["k"]
        # the totals are the vehicles' own figures summed (each from its sim's log)
        per = r["vehicles"]
        assert r["steps"] == sum(v["steps"] for v in per) > 0
        assert r["late_steps"] == sum(v["late_steps"] for v in per)
        assert r["late_share"] == r["late_steps"] / r["steps"]
        assert r["slips"] == sum(v["slips"] for v in per)
        assert r["router_cpu_s"] > 0.0 and r["wall_s"] > 0.0
        assert r["router_cpu_share"] == r["router_cpu_s"] / r["wall_s"]
        assert r["services_cpu_share"] > 0.0
        rt = r["round_trip_ms"]
        assert rt["n"] > 0 and 0.0 < rt["p50"] <= rt["p99"]
        for i, v in enumerate(r["vehicles"]):
            assert v["phase"] == "done" and v["late_steps"] is not None
            assert v["round_trips"] > 0.9 * v["steps"]
            keys = {key for key, *_ in read_log(tmp_path / "scale" / f"k{r['k']}" / f"v{i}"
                                                / "flight.mcap").records}
            assert SIM_STATE.full_key(v["prefix"]) in keys
            assert CONTROL_COMMAND.full_key(v["prefix"]) in keys
            assert all(key.startswith(v["prefix"] + "/") for key in keys)   # its own only
    for r in runs:   # each row is its run's figure, in the row's unit
        k = r["k"]
        assert rows[f"scale_k{k}_late_steps"]["value"] == round(100 * r["late_share"], 2)
        assert rows[f"scale_k{k}_round_trip"]["value"] == round(1e3 * r["round_trip_ms"]["p50"])
        assert rows[f"scale_k{k}_router_cpu"]["value"] == round(100 * r["router_cpu_share"], 1)
        assert rows[f"scale_k{k}_vehicle_cpu"]["value"] == \
            round(100 * r["services_cpu_share"], 1) > 0.0
    assert rows["scale_max_k_within_1pct"]["value"] == \
        max((r["k"] for r in runs if r["late_share"] <= 0.01), default=0)
    assert "scale_router_cpu_per_vehicle" in rows and "scale_round_trip_per_vehicle" in rows
