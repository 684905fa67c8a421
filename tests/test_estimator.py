"""The emulated sensors, the state estimator (flatnav/estimator.py) and control on it: unit
tests on the pure core and the nodes on the in-process bus."""
import math
import re

import msgspec
import numpy as np
import pytest

from flatnav.camera import project
from flatnav.config import Config
from flatnav.control import compute_command
from flatnav.dynamics import advance
from flatnav.estimator import Estimator
from flatnav.lockstep import Barrier
from flatnav.messages import (CONTROL_COMMAND, ESTIMATOR_STATE, LOCKSTEP_ACK, STATE_ESTIMATE,
                              EstimatorState, LockstepAck, StateEstimate, VisionTarget)
from flatnav.mission import start_state
from flatnav.sensors import body_rates
from flatnav.sim.sensors import SensorModel
from flatnav.sim.simulation import Simulation
from flatnav.state import ReferenceSample, VehicleState
from services.bus import InprocBus
from services.control.node import ControlNode
from services.estimator.node import EstimatorNode


def _flown_cfg() -> Config:
    """_cfg's, with control flying on the estimate (so the estimator node runs its filter)."""
    cfg = _cfg()
    return msgspec.structs.replace(cfg, control=msgspec.structs.replace(cfg.control,
                                                                        state="estimate"))


def _node(cfg):
    """(the in-process bus, an estimator node on it, the estimates it publishes)."""
    bus = InprocBus()
    node = EstimatorNode(cfg, bus)
    estimates = []
    bus.subscribe(STATE_ESTIMATE, estimates.append)
    return bus, node, estimates


def _cfg(imu=True, altimeter=True, **estimator) -> Config:
    """Sensors on; the target 1.1 m from the take-off point, in view from 1.4 m up."""
    cfg = Config()
    return msgspec.structs.replace(
        cfg, sensors=msgspec.structs.replace(cfg.sensors, imu=imu, altimeter=altimeter),
        target=msgspec.structs.replace(cfg.target, xy=(1.0, -0.5)),
        estimator=msgspec.structs.replace(cfg.estimator, **estimator))


HOVER_UP = 1.03   # thrust over the weight: a slow climb


def _climb(cfg: Config, seconds: float, vision_delay_ticks: int = 0, vision: bool = True,
           varying_thrust: bool = False):
    """Fly the sim open loop on a slow climb with a little roll, feeding the estimator the
    sensor samples and exact target projections (``vision_delay_ticks`` late); the truth and
    the estimate at each tick. Each command reaches the estimator at the next tick, after the
    snapshot at its own time, as in a lockstep flight; ``varying_thrust``: the thrusts
    change at every period."""
    sim, est = Simulation(cfg), Estimator(cfg, start_state(cfg))
    w = cfg.vehicle.m * cfg.vehicle.g / 4 * HOVER_UP
    late: list = []
    out = []
    target = np.array([*cfg.target.xy, 0.0])
    for k in range(round(seconds * cfg.control.rate_hz)):
        d = 1e-3 * math.sin(0.9 * k) if varying_thrust else 1e-5
        thrust = (w * (1 - d), w * (1 + d), w * (1 + d), w * (1 - d))   # a roll
        events = [est.command(sim.state.t, thrust)]
        s = sim.state
        p = project(cfg.camera, target, [s.x, s.y, s.z], s.roll, s.pitch, s.yaw)
        if vision and k % 7 == 0 and p.visible:
            late.append((k + vision_delay_ticks, est.event("vision", s.t, VisionTarget(
                t=s.t, detected=True, u=p.u, v=p.v, area=None, est_u=None, est_v=None,
                est_area=None))))
        sim.advance(thrust)
        for m in sim.take_samples():
            events.append(est.event("imu" if hasattr(m, "gyro") else "altimeter", m.t, m))
        events += [e for due, e in late if due <= k]
        late = [(due, e) for due, e in late if due > k]
        out.append((sim.state, est.tick(sim.state.t, events)))
    return out, est


def test_sensors_off_by_default_and_at_their_rates_when_on():
    sim = Simulation(Config())
    sim.advance((0.0,) * 4)
    assert sim.take_samples() == []
    sim = Simulation(_cfg())
    for _ in range(100):
        sim.advance((0.0,) * 4)
    samples = sim.take_samples()
    imu = [m for m in samples if hasattr(m, "gyro")]
    alt = [m for m in samples if not hasattr(m, "gyro")]
    assert len(imu) == 200 and len(alt) == 20
    assert all(b.t > a.t for a, b in zip(imu, imu[1:]))


def test_imu_at_rest_reads_gravity_and_its_biases():
    cfg = _cfg()
    sensors = SensorModel(cfg)
    rest = start_state(cfg).values()
    gyro, accel = [], []
    for k in range(400):
        m = sensors.samples(k / 200.0, rest, (0.0,) * 4, (0.0, 0.0, 0.0))[0]
        gyro.append(m.gyro)
        accel.append(m.accel)
    g, a = np.mean(gyro, axis=0), np.mean(accel, axis=0)
    assert np.allclose(g, sensors.gyro_bias, atol=3e-4)
    assert np.allclose(a, sensors.accel_bias + [0.0, 0.0, cfg.vehicle.g], atol=6e-3)
    assert np.std(np.array(accel)[:, 0]) == pytest.approx(cfg.sensors.accel_noise_std, rel=0.2)


def test_body_rates_of_a_pure_yaw_and_a_pure_roll():
    assert body_rates(0.0, 0.0, (0.0, 0.0, 0.5)) == pytest.approx((0.0, 0.0, 0.5))
    assert body_rates(0.3, 0.2, (0.4, 0.0, 0.0)) == pytest.approx((0.4, 0.0, 0.0))
    # pitched by 90 degrees, a yaw rate is a roll rate (about body x, negative)
    p, q, r = body_rates(0.0, math.pi / 2, (0.0, 0.0, 1.0))
    assert (p, q, r) == pytest.approx((-1.0, 0.0, 0.0), abs=1e-12)


def test_estimate_follows_a_climb_on_imu_altimeter_and_vision():
    cfg = _cfg()
    out, est = _climb(cfg, 6.0)
    s, e = out[-1]
    assert s.z > 3.0                                  # it really flew
    assert e.valid, e.reason
    assert abs(e.z - s.z) < 0.05
    assert math.hypot(e.x - s.x, e.y - s.y) < 0.05
    assert abs(e.roll - s.roll) < 2e-3 and abs(e.vz - s.vz) < 0.05
    # the deviations are honest: the errors are within 4 sigma
    assert abs(e.z - s.z) < 4 * e.std[2] and abs(e.x - s.x) < 4 * e.std[0]
    assert est.counts["applied"] > 1000 and est.counts["gated"] == 0


@pytest.mark.parametrize("varying_thrust", [False, True])
def test_a_late_frame_is_reapplied_from_the_history(varying_thrust):
    """The same frames on time or 5 ticks late: the same estimate once each frame is in (the
    filter rewinds to the snapshot before each and re-applies what followed, including the
    command for the snapshot's own time, which in lockstep arrives after the snapshot was
    taken)."""
    cfg = _cfg()
    on_time, _ = _climb(cfg, 6.0, vision_delay_ticks=0, varying_thrust=varying_thrust)
    late, est = _climb(cfg, 6.0, vision_delay_ticks=5, varying_thrust=varying_thrust)
    assert est.counts["late"] == 0
    # frames are taken at every 7th tick, so at k % 7 == 6 the late one is in too
    compared = 0
    for k in range(6, len(late), 7):
        a, b = on_time[k][1], late[k][1]
        assert [a.x, a.y, a.z, a.vx, a.roll, a.roll_rate] == pytest.approx(
            [b.x, b.y, b.z, b.vx, b.roll, b.roll_rate], abs=1e-9), f"tick {k}"
        assert a.std == pytest.approx(b.std, rel=1e-6)
        compared += 1
    assert compared == 85
    # and the frames mattered: without them the estimate is not the same
    blind, _ = _climb(cfg, 6.0, vision=False, varying_thrust=varying_thrust)
    assert abs(blind[-1][1].x - on_time[-1][1].x) > 1e-3


def test_measurements_too_old_or_not_finite_are_refused_not_fatal():
    cfg = _cfg()
    est = Estimator(cfg, start_state(cfg))
    for k in range(1, 101):
        e = est.tick(k / 100.0, [est.command((k - 1) / 100.0, (1.7,) * 4)])
    old = VisionTarget(t=0.1, detected=True, u=100.0, v=100.0, area=None, est_u=None,
                       est_v=None, est_area=None)
    nan = VisionTarget(t=1.0, detected=True, u=float("nan"), v=100.0, area=None, est_u=None,
                       est_v=None, est_area=None)
    e = est.tick(1.01, [est.event("vision", 0.1, old), est.event("vision", 1.0, nan)])
    assert est.counts["late"] == 1 and est.counts["not_finite"] == 1
    assert all(math.isfinite(v) for v in (e.x, e.y, e.z, *e.std))


def test_a_command_one_rounding_past_its_tick_is_applied_at_the_tick():
    """With command_delay_s one control period, a command for tick k acts at tick k + 1;
    k * 0.01 + 0.01 is one rounding past (k + 1) * 0.01 for a fifth of the ticks (the
    wall clock's driver ticks at k * period), and such a command was refused as from the
    future: lost."""
    cfg = _cfg(imu=False, altimeter=False, command_delay_s=0.01)
    est = Estimator(cfg, start_state(cfg))
    assert 5 * 0.01 + 0.01 > 6 * 0.01   # the rounding this is about
    for k in range(1, 6):
        est.tick(k * 0.01, [])
    est.tick(6 * 0.01, [est.command(5 * 0.01, (1.7,) * 4)])
    assert est.counts["late"] == 0 and est.thrust == (1.7,) * 4


def test_a_command_acts_after_its_delay_or_after_a_late_arrival():
    cfg = _cfg(command_delay_s=0.010, command_arrival_delay_s=0.006)
    est = Estimator(cfg, start_state(cfg))
    assert est.command(1.0, (1.7,) * 4).t == pytest.approx(1.010)           # sim clock
    assert est.command(1.0, (1.7,) * 4, arrived_t=1.002).t == pytest.approx(1.010)
    assert est.command(1.0, (1.7,) * 4, arrived_t=1.150).t == pytest.approx(1.156)


def test_an_update_that_comes_out_non_finite_is_rolled_back():
    """Whatever makes the Kalman update overflow, the filter keeps its state and covariance
    from before it, counts the measurement not_finite, and the estimate stays valid."""
    cfg = _cfg()
    est = Estimator(cfg, start_state(cfg))
    from flatnav.messages import Altimeter
    est.tick(0.01, [est.command(0.0, (1.7,) * 4)])
    x, P = est.kf.x.copy(), est.kf.P.copy()
    update = est.kf.update

    def overflowing(*args, **kwargs):
        update(*args, **kwargs)
        est.kf.x[2] = math.inf
        est.kf.P[0, 0] = math.nan

    est.kf.update = overflowing
    e = est.tick(0.01, [est.event("altimeter", 0.01, Altimeter(t=0.01, z=float(x[2])))])
    assert est.counts["not_finite"] == 1 and est.counts["applied"] == 0
    np.testing.assert_array_equal(est.kf.x, x)
    np.testing.assert_array_equal(est.kf.P, P)
    assert e.valid and e.reason == ""


@pytest.mark.parametrize("limits, reason", [
    ({"valid_xy_std_m": 1e-6}, "horizontal std 0.07 m > valid_xy_std_m"),
    ({"valid_z_std_m": 1e-6}, "altitude std 0.05 m > valid_z_std_m"),
    ({"valid_tilt_std_rad": 1e-6}, "tilt std 0.001 rad > valid_tilt_std_rad"),
])
def test_each_deviation_over_its_limit_invalidates_with_its_reason(limits, reason):
    cfg = _cfg(**limits)
    assert Estimator(_cfg(), start_state(cfg)).estimate().valid   # the limits alone decide
    e = Estimator(cfg, start_state(cfg)).estimate()
    assert not e.valid and e.reason == reason


def test_a_filter_gone_non_finite_is_invalid_and_publishes_finite_values():
    cfg = _cfg()
    est = Estimator(cfg, start_state(cfg))
    est.kf.x[0] = math.nan
    e = est.estimate()
    assert not e.valid and e.reason == "filter not finite"
    assert e.x == 0.0 and all(math.isfinite(v) for v in (e.y, e.z, e.vx, e.roll))


def test_a_target_lost_for_seconds_grows_the_deviations_and_invalidates():
    cfg = _cfg(imu=False, altimeter=False, valid_xy_std_m=0.3)
    out, _ = _climb(cfg, 8.0, vision=False)
    stds = [math.hypot(e.std[0], e.std[1]) for _, e in out]
    assert stds[-1] > 2 * stds[100] and all(b >= a - 1e-12 for a, b in zip(stds, stds[1:]))
    assert out[0][1].valid and not out[-1][1].valid
    assert "horizontal std" in out[-1][1].reason


def test_barrier_releases_the_targets_of_some_members_only():
    b = Barrier(["planner", "estimator"])
    b.expect("vision/target", 1.0)
    b.release("vision/target", ["planner"])
    assert b.waiting_on() == ["estimator"]
    b.on_ack(LockstepAck(t=1.0, service="estimator", input="vision/target", input_t=1.0,
                         next_t=None))
    assert b.open


def _estimate(t: float, valid: bool, z: float = 0.0) -> StateEstimate:
    s = VehicleState.at_rest(t, 0.0, 0.0, z)
    return StateEstimate(t, *s.values(), std=[0.01] * 12, force=[0.0] * 3,
                         force_std=[0.01] * 3, force_rate=[0.0] * 3, valid=valid,
                         reason="" if valid else "test")


def test_control_on_an_invalid_estimate_is_failsafe(caplog):
    caplog.set_level("INFO", logger="flatnav.control")
    cfg = _flown_cfg()
    bus = InprocBus()
    ControlNode(cfg, bus)
    commands = []
    bus.subscribe(CONTROL_COMMAND, commands.append)
    bus.publish(STATE_ESTIMATE, _estimate(0.0, True))
    bus.publish(STATE_ESTIMATE, _estimate(0.01, False))
    while bus.spin():
        pass
    assert [c.mode for c in commands] == ["hover", "failsafe"]
    assert [c.t for c in commands] == [0.0, 0.01]
    # each change of mode logged once, a failsafe with why
    assert [r.getMessage() for r in caplog.records if r.name == "flatnav.control"] == [
        "t = 0.000 s: None -> hover", "t = 0.010 s: hover -> failsafe (estimate not valid: test)"]


def test_the_estimator_node_waits_for_the_command_and_acknowledges_targets():
    cfg = _flown_cfg()
    bus = InprocBus()
    node = EstimatorNode(cfg, bus)
    estimates, acks = [], []
    bus.subscribe(STATE_ESTIMATE, estimates.append)
    bus.subscribe(LOCKSTEP_ACK, acks.append)
    from flatnav.messages import SIM_STATE, VISION_TARGET
    bus.publish(SIM_STATE, start_state(cfg))
    bus.publish(SIM_STATE, VehicleState.at_rest(0.01, 0.0, 0.0, 0.0))
    bus.publish(VISION_TARGET, VisionTarget(t=0.005, detected=False, u=None, v=None,
                                            area=None, est_u=None, est_v=None, est_area=None))
    while bus.spin():
        pass
    assert [e.t for e in estimates] == [0.0]          # t = 0.01 waits for the command of 0
    assert [(a.input, a.input_t) for a in acks] == [("sim/state", 0.0),
                                                    ("vision/target", 0.005)]
    bus.publish(CONTROL_COMMAND, _command(0.0))
    while bus.spin():
        pass
    assert [e.t for e in estimates] == [0.0, 0.01] and node.loop.refused_inputs == 0


def _command(t: float):
    from flatnav.messages import ControlCommand, RefPoint
    return ControlCommand(t=t, u=[0.0] * 4, thrust=[0.0] * 4,
                          ref=RefPoint(x=0.0, y=0.0, z=0.0, yaw=0.0), mode="hover",
                          saturated=False)


@pytest.mark.parametrize("variant", ["exact", "paper"])
def test_wind_compensation_holds_position_in_a_steady_wind(variant):
    """A steady 0.36 N wind from t = 0 on a hovering vehicle: with the force compensated the
    transient dies out with Table 1's (s + 1)^4 poles; with the paper's law alone the vehicle
    settles k22 f / k24 = 6 f away."""
    cfg = Config()
    cfg = msgspec.structs.replace(cfg, control=msgspec.structs.replace(cfg.control,
                                                                       variant=variant))
    force_n = (0.3, -0.2, 0.0)
    f = tuple(v / cfg.vehicle.m for v in force_n)
    ref = lambda t: ReferenceSample(t, (0.0,) * 5, (0.0,) * 5, (10.0,) * 1 + (0.0,) * 4,
                                    (0.0,) * 3)

    def fly(force):
        s = VehicleState.at_rest(0.0, 0.0, 0.0, 10.0)
        for _ in range(2000):   # 20 s
            out = compute_command(cfg.control, cfg.vehicle, s, ref(s.t), force)
            s = advance(cfg.vehicle, s, out.thrust, 0.01, cfg.sim.dt_s, lambda t: force_n)
        return math.hypot(s.x, s.y)

    assert fly(f) < 0.005
    assert fly((0.0, 0.0, 0.0)) == pytest.approx(6 * math.hypot(f[0], f[1]), rel=0.05)


def test_an_estimator_restarted_mid_flight_is_never_valid():
    cfg = _flown_cfg()
    bus, node, estimates = _node(cfg)
    from flatnav.messages import SIM_STATE
    bus.publish(SIM_STATE, VehicleState.at_rest(7.5, 3.0, -2.0, 15.0))
    while bus.spin():
        pass
    assert node.loop.restarted_at is not None and len(estimates) == 1
    assert not estimates[0].valid and "restarted" in estimates[0].reason


def _tick(cfg: Config, sim: Simulation, filters: list, k: int, command: bool = True) -> list:
    """One lockstep tick of ``_climb``'s flight (on-time frames), the same inputs to each
    filter (``command``: with the tick's command); their estimates."""
    w = cfg.vehicle.m * cfg.vehicle.g / 4 * HOVER_UP
    d = 1e-3 * math.sin(0.9 * k)
    thrust = (w * (1 - d), w * (1 + d), w * (1 + d), w * (1 - d))
    s = sim.state
    target = np.array([*cfg.target.xy, 0.0])
    p = project(cfg.camera, target, [s.x, s.y, s.z], s.roll, s.pitch, s.yaw)
    sim.advance(thrust)
    samples = sim.take_samples()
    out = []
    for est in filters:
        events = [est.command(s.t, thrust)] if command else []
        if k % 7 == 0 and p.visible:
            events.append(est.event("vision", s.t, VisionTarget(
                t=s.t, detected=True, u=p.u, v=p.v, area=None, est_u=None, est_v=None,
                est_area=None)))
        events += [est.event("imu" if hasattr(m, "gyro") else "altimeter", m.t, m)
                   for m in samples]
        out.append(est.tick(sim.state.t, events))
    return out


def test_a_filter_restored_from_its_checkpoint_goes_on_as_the_original():
    """The checkpoint, through its JSON, holds the whole filter: fed the same inputs from
    then on, the restored filter gives the original's estimates; a first tick without its
    command (the restarted one missed it) holds the checkpoint's thrusts, as the original
    holds its own."""
    cfg = _cfg()
    sim, est = Simulation(cfg), Estimator(cfg, start_state(cfg))
    for k in range(300):
        _tick(cfg, sim, [est], k)
    blob = msgspec.json.encode(est.checkpoint())
    restored = Estimator.restored(cfg, msgspec.json.decode(blob, type=EstimatorState))
    fresh = Estimator(cfg, sim.state)   # the truth, at rest's covariance: not the same
    for k in range(300, 400):
        a, b, c = _tick(cfg, sim, [est, restored, fresh], k, command=k > 300)
        assert b.values() == a.values() and b.std == a.std, f"tick {k}"
    assert c.std != a.std
    assert restored.counts["applied"] > 0 and restored.counts["late"] == 0


@pytest.mark.parametrize("change, error", [
    (dict(x=[0.0] * 12), "x (12,)"),
    (dict(p=[[0.0] * 24] * 23), "P (23, 24)"),
    (dict(thrust=[1.0]), "1 thrusts"),
    (dict(x=[float("inf")] * 24), "not finite"),
])
def test_a_checkpoint_that_is_not_the_filters_is_refused(change, error):
    cfg = _cfg()
    cp = msgspec.structs.replace(Estimator(cfg, start_state(cfg)).checkpoint(), **change)
    with pytest.raises(ValueError, match=re.escape(error)):
        Estimator.restored(cfg, cp)


def _restarted_node(cfg: Config, restore) -> tuple:
    bus = InprocBus()
    node = EstimatorNode(cfg, bus, restore=restore)
    estimates, checkpoints = [], []
    bus.subscribe(STATE_ESTIMATE, estimates.append)
    bus.subscribe(ESTIMATOR_STATE, checkpoints.append)
    from flatnav.messages import SIM_STATE
    bus.publish(SIM_STATE, VehicleState.at_rest(7.5, 0.0, 0.0, 0.0))
    while bus.spin():
        pass
    for k in range(1, 25):   # a command for each tick, then the next state
        bus.publish(CONTROL_COMMAND, _command(7.5 + (k - 1) * 0.01))
        bus.publish(SIM_STATE, VehicleState.at_rest(7.5 + k * 0.01, 0.0, 0.0, 0.0))
        while bus.spin():
            pass
    return node, estimates, checkpoints


def test_an_estimator_restarted_from_a_checkpoint_goes_on_valid_and_checkpoints():
    """Restarted with the dead one's checkpoint: valid estimates from the first tick (control
    leaves its failsafe), and its own checkpoint every ``checkpoint_period_s`` of ticks."""
    cfg = _flown_cfg()
    cp = msgspec.structs.replace(Estimator(cfg, start_state(cfg)).checkpoint(), t=7.45)
    node, estimates, checkpoints = _restarted_node(cfg, cp)
    assert node.loop.restarted_at is None and node.loop.restored_from == 7.45
    assert len(estimates) == 25 and all(e.valid for e in estimates)
    # checkpoints at 0.1 s of ticks from the restored one's time
    assert [c.t for c in checkpoints] == pytest.approx([7.55, 7.65])
    # a checkpoint that is not the filter's: as without one
    node, estimates, _ = _restarted_node(cfg, msgspec.structs.replace(cp, x=[0.0]))
    assert node.loop.restarted_at is not None and not any(e.valid for e in estimates)


def test_measurements_refused_in_a_row_invalidate_the_estimate():
    """An altimeter that disagrees (a 20 m jump): refused each time, and after a run of them
    the estimate says it is not valid rather than fly on."""
    cfg = _cfg()
    est = Estimator(cfg, start_state(cfg))
    from flatnav.messages import Altimeter
    e = None
    for k in range(1, 41):
        t = k / 100.0
        events = [est.command(t - 0.01, (0.0,) * 4)]
        if k % 2 == 0:
            events.append(est.event("altimeter", t, Altimeter(t=t, z=20.0)))
        e = est.tick(t, events)
        if k == 10:
            assert e.valid
    assert est.counts["gated"] == 20 and not e.valid and "altimeter refused" in e.reason


def test_refused_inputs_make_the_estimate_invalid_and_never_crash():
    """NaN sensor samples (refused by the decoder) degrade ``valid``; the node goes on."""
    cfg = _flown_cfg()
    bus, node, estimates = _node(cfg)
    from flatnav.messages import SENSORS_IMU, SIM_STATE
    bus.publish(SIM_STATE, start_state(cfg))
    for k in range(6):
        bus.publish_raw(SENSORS_IMU.full_key(bus.prefix),
                        b'{"t":0.001,"gyro":[NaN,0,0],"accel":[0,0,9.8]}', 0.001)
    while bus.spin():
        pass
    bus.publish(CONTROL_COMMAND, _command(0.0))
    bus.publish(SIM_STATE, VehicleState.at_rest(0.01, 0.0, 0.0, 0.0))
    while bus.spin():
        pass
    assert node.loop.refused_inputs == 6
    assert [e.valid for e in estimates] == [True, False]
    assert "6 inputs refused" in estimates[-1].reason


@pytest.mark.parametrize("offset_px, taken", [(233.0, False), (20.0, True)])
def test_a_target_seen_far_from_the_landmark_is_refused_however_wide_the_gate(offset_px, taken):
    """In a search on photographed ground vision locked onto the drone's own shadow, 93 px
    from the image centre and fixed in the image. The filter, 2.3 m unsure after seconds
    without a fix, took it: the estimate jumped 18 m and the vehicle, flown on it, left for
    1.9 km. A target farther than vision_max_jump_m (3 m) on the ground from where the
    estimate puts it is refused, counted as gated, and moves nothing; a nearer one corrects."""
    cfg = _cfg()
    s = VehicleState.at_rest(0.0, 0.0, 0.0, 15.0)
    est = Estimator(cfg, s)
    est.kf.P[0, 0] = est.kf.P[1, 1] = 10.0 ** 2     # 10 m unsure: the 6-sigma gate is wide
    p = project(cfg.camera, np.array([*cfg.target.xy, 0.0]), [s.x, s.y, s.z], 0.0, 0.0, 0.0)
    seen = VisionTarget(t=0.01, detected=True, u=p.u - offset_px, v=p.v, area=None,
                        est_u=None, est_v=None, est_area=None)
    e = est.tick(0.01, [est.event("vision", 0.01, seen)])
    moved = math.hypot(e.x, e.y)
    assert (est.counts["applied"], est.counts["gated"]) == ((1, 0) if taken else (0, 1))
    assert (moved > 0.5) == taken, moved   # 20 px at 15 m is 1.5 m
