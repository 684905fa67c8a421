"""The transition back onto the plan (flatnav/rejoin.py): its boundary conditions, the
error it starts from, the free response that triggers it, and a closed loop that rejoins."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatnav.config import ControlConfig, LimitsConfig, VehicleConfig
from flatnav.control import compute_command, reference_time
from flatnav.dynamics import step
from flatnav.rejoin import (REJOIN_DURATIONS_S, GrowthPredictor, Rejoin, flat_errors,
                            plan_rejoin, rejoin_errors)
from flatnav.smoothstep import smoothstep_jet
from flatnav.state import ReferenceSample, VehicleState

CONTROL, VEHICLE, LIMITS = ControlConfig(), VehicleConfig(), LimitsConfig()
SIM_DT = 0.001
PATH_S, PATH_DXY, PATH_Z = 15.0, (4.0, -3.0), 15.0


def path_ref(t: float) -> ReferenceSample:
    """Eq. 39's smoothstep over 15 s: 5 m in x, y at a constant altitude and yaw 0.3 rad."""
    s = [float(v) for v in smoothstep_jet(t, 0.0, PATH_S, 4).derivatives()]
    return ReferenceSample(t, tuple(PATH_DXY[0] * v for v in s),
                           tuple(PATH_DXY[1] * v for v in s), (PATH_Z, 0.0, 0.0, 0.0, 0.0),
                           (0.3, 0.0, 0.0))


def _state(t, **kw) -> VehicleState:
    r = path_ref(t)
    base = dict(x=r.x[0], y=r.y[0], z=PATH_Z, vx=0.0, vy=0.0, vz=0.0, roll=0.0, pitch=0.0,
                yaw=0.3, roll_rate=0.0, pitch_rate=0.0, yaw_rate=0.0)
    base.update(kw)
    return VehicleState(t, **base)


def test_transition_starts_at_the_errors_and_ends_on_the_plan():
    errors = np.random.default_rng(3).normal(size=(3, 4))
    rj = Rejoin.from_errors(2.0, 1.5, errors)
    np.testing.assert_allclose(rj.offset(2.0)[:, :4], errors, atol=1e-9)
    np.testing.assert_allclose(rj.offset(rj.end - 1e-10), np.zeros((3, 5)), atol=1e-6)
    assert not rj.offset(rj.end).any() and not rj.offset(1.99).any()
    ref = path_ref(4.0)
    assert rj.apply(ref) == ref                     # outside the transition: the plan


def test_the_law_sees_no_error_at_the_start_of_a_transition():
    """A tilted, turning, sinking vehicle off the plan: against the commanded reference,
    position to jerk (and z, z') are the vehicle's own."""
    s = _state(7.0, x=1.0, vx=-0.4, vy=0.7, vz=-0.5, z=14.6, roll=0.08, pitch=-0.12,
               roll_rate=0.3, pitch_rate=-0.2, yaw_rate=0.1)
    planned = path_ref(7.0)
    before = flat_errors(CONTROL, VEHICLE, s, planned)
    assert np.abs(before[:2]).max() > 0.3
    rj = Rejoin.from_errors(s.t, 2.0, rejoin_errors(CONTROL, VEHICLE, s, planned))
    np.testing.assert_allclose(flat_errors(CONTROL, VEHICLE, s, rj.apply(planned)),
                               np.zeros((3, 4)), atol=1e-9)


def _free_response_peak(coeffs) -> float:
    """max over t of (sum c_i t^i) e^-t, Table 1's (s + 1)^4 in closed form."""
    t = np.linspace(0.0, 12.0, 120001)
    return float(np.max(np.abs(np.polyval(coeffs[::-1], t) * np.exp(-t))))


@pytest.mark.parametrize("k, value, coeffs", [
    (2, 1.0, (0.0, 0.0, 0.5, 0.5)),        # e'' = 1: (t^2 + t^3) / 2 e^-t, about 0.9 m
    (1, 0.5, (0.0, 0.5, 0.5, 0.25)),       # e' = 0.5: about 0.7 m
])
def test_growth_is_the_free_response_of_table1(k, value, coeffs):
    e = np.zeros((3, 4))
    e[0, k] = value
    predictor = GrowthPredictor(CONTROL)
    assert predictor.growth(e) == pytest.approx(_free_response_peak(coeffs), abs=2e-3)
    e[[0, 1]] = e[[1, 0]]                          # the same on y
    assert predictor.growth(e) == pytest.approx(_free_response_peak(coeffs), abs=2e-3)
    assert predictor.growth(np.zeros((3, 4))) == 0.0


def test_a_large_error_takes_a_longer_transition_within_the_tilt_limit():
    r = path_ref(7.0)
    small = plan_rejoin(CONTROL, LIMITS, VEHICLE, _state(7.0, vx=r.x[1] + 0.05, vy=r.y[1]),
                        path_ref)
    large = plan_rejoin(CONTROL, LIMITS, VEHICLE, _state(7.0, x=4.0, vx=-3.0), path_ref)
    assert small.duration_s == REJOIN_DURATIONS_S[0]
    assert large.duration_s > small.duration_s
    tilt_max = math.radians(LIMITS.tilt_max_deg)
    for t in np.linspace(large.t0, large.end - 1e-6, 60):
        r = large.apply(path_ref(t))
        assert math.atan2(math.hypot(r.x[2], r.y[2]), r.z[2] + VEHICLE.g) <= tilt_max + 1e-9


def _fly(s: VehicleState, commanded, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed loop (eq. 1, RK4 at 1 kHz, the command held 1/rate_hz): the horizontal error
    against the *planned* path and against the commanded reference, at every step."""
    hold = round(1.0 / (CONTROL.rate_hz * SIM_DT))
    x, k0, errs = tuple(s.vector().tolist()), round(s.t / SIM_DT), []
    for k in range(round(duration / SIM_DT)):
        t = (k0 + k) * SIM_DT
        if k % hold == 0:
            st = VehicleState.from_vector(t, x)
            out = compute_command(CONTROL, VEHICLE, st, commanded(reference_time(CONTROL, t)))
        x = step(VEHICLE, x, out.thrust, SIM_DT)
        p, c = path_ref(t + SIM_DT), commanded(t + SIM_DT)
        errs.append((math.hypot(x[0] - p.x[0], x[1] - p.y[0]),
                     math.hypot(x[0] - c.x[0], x[1] - c.y[0])))
    return tuple(np.array(errs).T)


def test_a_levelled_vehicle_rejoins_without_the_free_response_swing():
    """Mid-path, levelled and still (as after a link-loss failsafe): the paper's law alone
    swings out by a metre; on the transition the vehicle follows the commanded reference
    to millimetres and is on the plan once it ends."""
    s = _state(6.0)
    rj = plan_rejoin(CONTROL, LIMITS, VEHICLE, s, path_ref)
    alone, _ = _fly(s, path_ref, 6.0)
    planned, commanded = _fly(s, lambda t: rj.apply(path_ref(t)), 6.0)
    assert alone.max() > 1.0
    assert planned.max() < 0.25 * alone.max()
    assert commanded.max() < 0.01
    assert planned[-1] < 0.002


def test_a_vehicle_held_against_a_compensated_wind_is_on_its_reference():
    """Wind compensation: the law tilts the vehicle so that thrust plus the estimated force
    deliver the reference's acceleration. That vehicle has no error (nothing to rejoin);
    taken without the force, its tilt would read as an acceleration error of |f|."""
    from flatnav.rejoin import states_on_reference

    f, df = (0.5, -0.3, 0.2), (0.1, 0.05, 0.0)
    ref = path_ref(0.0)                       # at rest before the path
    held = ReferenceSample(ref.t, *(tuple(a - b for a, b in zip(axis, (0.0, 0.0, fa, dfa, 0.0)))
                                    for axis, fa, dfa in zip((ref.x, ref.y, ref.z), f, df)),
                           ref.yaw)
    s = states_on_reference([held], VEHICLE.g)[0]
    e = flat_errors(CONTROL, VEHICLE, s, ref, f, df)
    np.testing.assert_allclose(e[:2], np.zeros((2, 4)), atol=1e-6)
    assert GrowthPredictor(CONTROL).growth(e) < 1e-6
    unaware = flat_errors(CONTROL, VEHICLE, s, ref)
    np.testing.assert_allclose(unaware[:2, 2], f[:2], rtol=0.05)
    assert GrowthPredictor(CONTROL).growth(unaware) > CONTROL.rejoin_growth_m
