"""Flatness controller (flatnav.control, flatnav.flatness) against eqs. 15-34 and 41.

Closed loops use flatnav.dynamics (eq. 1, RK4 at 1 kHz) with the command held for
1/rate_hz (zero-order hold), as the services run it.
"""

from __future__ import annotations

import math
from functools import lru_cache

import msgspec
import numpy as np
import pytest

from flatnav.config import ControlConfig, VehicleConfig
from flatnav.control import compute_command, failsafe_command, reference_time, wrap_angle
from flatnav.dynamics import step
from flatnav.flatness import tilt_from_acceleration
from flatnav.mixer import mixer_matrix
from flatnav.smoothstep import smoothstep_jet
from flatnav.state import ReferenceSample, VehicleState

VEHICLE = VehicleConfig()
CFG = ControlConfig()
SIM_DT = 0.001
EQ41 = np.array([[0.1675, -0.0196, -0.0196, 0.0144],
                 [0.1675, -0.0196, 0.0196, -0.0144],
                 [0.1675, 0.0196, 0.0196, 0.0144],
                 [0.1675, 0.0196, -0.0196, -0.0144]])


def _state(t=0.0, x=0.0, y=0.0, z=15.0, **kw) -> VehicleState:
    base = dict(vx=0.0, vy=0.0, vz=0.0, roll=0.0, pitch=0.0, yaw=0.0,
                roll_rate=0.0, pitch_rate=0.0, yaw_rate=0.0)
    base.update(kw)
    return VehicleState(t, x, y, z, **base)


# ---- references -------------------------------------------------------------------

PATH_S = 15.0
PATH_DXY = (4.0, -3.0)  # 5 m
PATH_Z = 15.0


def path_ref(t: float, yaw_turn: float) -> ReferenceSample:
    """Eq. 39 smoothstep (degree 11) over 15 s: 5 m in x, y while the yaw turns."""
    s = [float(v) for v in smoothstep_jet(t, 0.0, PATH_S, 4).derivatives()]
    return ReferenceSample(t, tuple(PATH_DXY[0] * v for v in s), tuple(PATH_DXY[1] * v for v in s),
                           (PATH_Z, 0.0, 0.0, 0.0, 0.0), tuple(yaw_turn * v for v in s[:3]))


def climb_ref(t: float) -> ReferenceSample:
    """Quintic climb from the ground to 15 m over 4.2 s."""
    s = [float(v) for v in smoothstep_jet(t, 0.0, 4.2, 4, n=2).derivatives()]
    return ReferenceSample(t, (0.0,) * 5, (0.0,) * 5, tuple(15.0 * v for v in s), (0.0,) * 3)


def fly(cfg, state, ref_fn, duration, command=None):
    """Closed loop: command at cfg.rate_hz held over 1 kHz RK4 steps of eq. 1.

    Yields (state, output, ref at the state's time) every simulation step.
    """
    hold = round(1.0 / (cfg.rate_hz * SIM_DT))
    s = tuple(state.vector().tolist())
    k0 = round(state.t / SIM_DT)
    for k in range(round(duration / SIM_DT)):
        t = (k0 + k) * SIM_DT
        if k % hold == 0:
            st = VehicleState.from_vector(t, s)
            out = (command(cfg, VEHICLE, st) if command
                   else compute_command(cfg, VEHICLE, st, ref_fn(reference_time(cfg, t))))
        s = step(VEHICLE, s, out.thrust, SIM_DT)
        yield VehicleState.from_vector(t + SIM_DT, s), out


@lru_cache(maxsize=None)
def path_errors(variant: str, yaw_turn_deg: float, lead_s: float | None) -> tuple[float, float]:
    """(RMS, max) horizontal error over the path and 2 s after it, sampled at 1 kHz."""
    cfg = msgspec.structs.replace(CFG, variant=variant, lead_s=lead_s)
    yaw_turn = math.radians(yaw_turn_deg)
    errors = []
    for st, out in fly(cfg, _state(z=PATH_Z), lambda t: path_ref(t, yaw_turn), PATH_S + 2.0):
        assert out.valid, out.reason
        r = path_ref(st.t, yaw_turn)
        errors.append(math.hypot(st.x - r.x[0], st.y - r.y[0]))
    e = np.asarray(errors)
    return float(np.sqrt(np.mean(e ** 2))), float(e.max())


# ---- mixer and hover --------------------------------------------------------------

def test_mixer_reproduces_eq41():
    np.testing.assert_allclose(mixer_matrix(VEHICLE), EQ41, atol=5e-5)


def test_command_thrusts_are_eq41_of_u():
    out = compute_command(CFG, VEHICLE, _state(vx=0.3, pitch=0.05, roll_rate=-0.1),
                          ReferenceSample.hover(0.0, 1.0, -0.5, 15.1, 0.2))
    assert out.valid and not out.saturated
    np.testing.assert_allclose(out.thrust, EQ41 @ np.array(out.u), atol=2e-3 * max(out.thrust))


@pytest.mark.parametrize("variant", ["exact", "paper"])
def test_hover_gives_g_and_no_moments(variant):
    cfg = msgspec.structs.replace(CFG, variant=variant)
    out = compute_command(cfg, VEHICLE, _state(x=2.0, y=-1.0, yaw=0.7),
                          ReferenceSample.hover(0.0, 2.0, -1.0, 15.0, 0.7))
    assert out.valid and not out.saturated and out.reason == ""
    assert out.u[0] == pytest.approx(VEHICLE.g)
    assert out.u[1:] == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert out.thrust == pytest.approx((VEHICLE.m * VEHICLE.g / 4,) * 4)


# ---- eq. 27 / 28 ------------------------------------------------------------------

@pytest.mark.parametrize("acc, yaw", [((1.5, -0.8), 0.0), ((1.5, -0.8), 1.1), ((-2.0, 2.5), -2.6)])
def test_eq28_tilt_produces_the_acceleration_of_eq27(acc, yaw):
    theta, phi = tilt_from_acceleration(acc[0], acc[1], 0.0, yaw, VEHICLE.g)
    s0 = _state(pitch=theta, roll=phi, yaw=yaw)
    # u1 of eq. 15 with nu_z = 0, no moments: the attitude stays, the vehicle accelerates.
    u1 = VEHICLE.g / (math.cos(theta) * math.cos(phi))
    s = tuple(s0.vector().tolist())
    for _ in range(500):
        s = step(VEHICLE, s, mixer_matrix(VEHICLE) @ np.array([u1, 0.0, 0.0, 0.0]), SIM_DT)
    end = VehicleState.from_vector(0.5, s)
    assert (end.vx / 0.5, end.vy / 0.5, end.vz / 0.5) == pytest.approx((*acc, 0.0), abs=1e-9)


def test_exact_law_holds_the_eq28_tilt_of_a_constant_acceleration():
    acc, yaw = (1.2, 0.9), 0.8
    theta, phi = tilt_from_acceleration(*acc, 0.0, yaw, VEHICLE.g)
    ref = ReferenceSample(3.0, (0.0, 0.5, acc[0], 0.0, 0.0), (0.0, -0.2, acc[1], 0.0, 0.0),
                          (15.0, 0.0, 0.0, 0.0, 0.0), (yaw, 0.0, 0.0))
    st = _state(t=3.0, vx=0.5, vy=-0.2, pitch=theta, roll=phi, yaw=yaw)
    out = compute_command(CFG, VEHICLE, st, ref)
    assert out.valid
    assert out.u[0] == pytest.approx(VEHICLE.g / (math.cos(theta) * math.cos(phi)))
    assert out.u[1:] == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)


# ---- closed loop on the path ------------------------------------------------------

@pytest.mark.flight
def test_exact_tracks_the_turning_path_within_the_issue_bounds():
    rms, peak = path_errors("exact", 60.0, None)
    assert rms <= 0.005 and peak <= 0.015


@pytest.mark.flight
def test_exact_without_lead_is_within_bounds_and_the_lead_helps():
    rms_lag, peak_lag = path_errors("exact", 60.0, 0.0)
    rms_lead, _ = path_errors("exact", 60.0, None)
    assert rms_lag <= 0.005 and peak_lag <= 0.015
    assert rms_lead < 0.5 * rms_lag


@pytest.mark.flight
def test_paper_variant_degrades_when_yaw_turns():
    # Table 1's (s+1)^4 loop, rotated by psi and not compensated, loses stability past
    # about 43 degrees of constant yaw: the published law cannot fly this path.
    rms_paper, _ = path_errors("paper", 60.0, None)
    rms_exact, _ = path_errors("exact", 60.0, None)
    assert rms_paper > 0.1 > 20 * rms_exact


@pytest.mark.flight
def test_paper_variant_matches_exact_without_yaw():
    # Both stay far below the 5 mm budget; their difference is the small-angle model's
    # (below a tenth of a millimetre here), i.e. noise at the budget's scale.
    rms_paper, peak_paper = path_errors("paper", 0.0, None)
    rms_exact, peak_exact = path_errors("exact", 0.0, None)
    assert abs(rms_paper - rms_exact) < 5e-4 and abs(peak_paper - peak_exact) < 1e-3


# ---- altitude loop ----------------------------------------------------------------

def test_climb_from_the_ground_reaches_15m_in_4s_within_u1_bounds():
    u1s, heights = [], []
    for st, out in fly(CFG, _state(z=0.0), climb_ref, 6.0):
        assert out.valid, out.reason
        # u1 is clipped to [0, u1_max]: within the bounds means never clipped
        assert not out.saturated, (st.t, out.u)
        u1s.append(out.u[0])
        heights.append((st.t, st.z))
    assert 0.0 < min(u1s) and max(u1s) < CFG.u1_max
    late = [z for t, z in heights if t >= 4.0 - 1e-9]
    assert all(abs(z - 15.0) <= 0.1 for z in late)


def test_u1_clipped_and_flagged_when_the_reference_asks_too_much():
    ref = ReferenceSample(0.0, (0.0,) * 5, (0.0,) * 5, (15.0, 0.0, 10.0, 0.0, 0.0), (0.0,) * 3)
    out = compute_command(CFG, VEHICLE, _state(), ref)
    assert out.saturated and out.valid
    assert out.u[0] == CFG.u1_max


def test_rotor_clipping_flagged():
    # A 2000 m/s^4 snap needs u2 ~ 200 rad/s^2: +-4 N per rotor around the 1.64 N hover.
    ref = ReferenceSample(0.0, (0.0, 0.0, 0.0, 0.0, 2000.0), (0.0,) * 5,
                          (15.0, 0.0, 0.0, 0.0, 0.0), (0.0,) * 3)
    out = compute_command(CFG, VEHICLE, _state(), ref)
    assert out.saturated
    assert min(out.thrust) == 0.0 or max(out.thrust) == VEHICLE.thrust_max_n


def test_no_saturation_flag_in_hover():
    out = compute_command(CFG, VEHICLE, _state(), ReferenceSample.hover(0.0, 0.0, 0.0, 15.0, 0.0))
    assert not out.saturated


# ---- validity ---------------------------------------------------------------------

@pytest.mark.parametrize("variant", ["exact", "paper"])
def test_nan_state_is_invalid_with_a_finite_levelling_command(variant):
    cfg = msgspec.structs.replace(CFG, variant=variant)
    out = compute_command(cfg, VEHICLE, _state(x=math.nan, roll=0.2),
                          ReferenceSample.hover(0.0, 0.0, 0.0, 15.0, 0.0))
    assert not out.valid and out.reason == "state not finite: x"
    assert all(math.isfinite(v) for v in (*out.u, *out.thrust))
    assert out.u[2] < 0.0  # levels the roll


def test_nan_or_inf_reference_is_invalid():
    ref = ReferenceSample(0.0, (0.0, 0.0, math.inf, 0.0, 0.0), (0.0,) * 5,
                          (15.0, 0.0, 0.0, 0.0, 0.0), (0.0,) * 3)
    out = compute_command(CFG, VEHICLE, _state(), ref)
    assert not out.valid and out.reason == "reference not finite"
    assert all(math.isfinite(v) for v in out.thrust)


def test_tilt_near_90_degrees_is_invalid():
    out = compute_command(CFG, VEHICLE, _state(roll=1.45),
                          ReferenceSample.hover(0.0, 0.0, 0.0, 15.0, 0.0))
    assert not out.valid and out.reason.startswith("tilt too large: cos(theta) cos(phi)")


def test_free_fall_reference_makes_the_exact_map_singular():
    ref = ReferenceSample(0.0, (0.0,) * 5, (0.0,) * 5, (15.0, 0.0, -VEHICLE.g, 0.0, 0.0),
                          (0.0,) * 3)
    out = compute_command(CFG, VEHICLE, _state(), ref)
    assert not out.valid and out.reason.startswith("thrust acceleration ")
    assert out.reason.endswith("below thrust_accel_min: eq. 27 not invertible")
    paper = msgspec.structs.replace(CFG, variant="paper")
    assert compute_command(paper, VEHICLE, _state(), ref).valid


def test_reference_far_from_the_state_time_is_invalid():
    out = compute_command(CFG, VEHICLE, _state(t=10.0),
                          ReferenceSample.hover(10.0 + 2 * CFG.state_timeout_s, 0, 0, 15, 0))
    assert not out.valid
    assert out.reason == "reference is +0.200 s from the state (> state_timeout_s)"


def test_reference_time_is_half_the_hold_by_default():
    assert reference_time(CFG, 2.0) == pytest.approx(2.0 + 0.5 / CFG.rate_hz)
    assert reference_time(msgspec.structs.replace(CFG, lead_s=0.0), 2.0) == 2.0


# ---- yaw --------------------------------------------------------------------------

def test_yaw_error_wraps_at_pi():
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    # psi_d just left of +pi, psi just right of -pi: 0.2 rad apart the short way round.
    ref = ReferenceSample.hover(0.0, 0.0, 0.0, 15.0, math.pi - 0.1)
    out = compute_command(CFG, VEHICLE, _state(yaw=-math.pi + 0.1), ref)
    assert out.u[3] == pytest.approx(-CFG.k4[1] * 0.2, rel=1e-9)


# ---- failsafe ---------------------------------------------------------------------

def test_failsafe_levels_a_tilted_vehicle_and_descends_slowly():
    start = _state(x=math.nan, y=math.nan, roll=0.3, pitch=-0.25, yaw_rate=1.0, vz=0.8)
    assert failsafe_command(CFG, VEHICLE, start).valid
    # Positions are NaN in the state given to the law; the sim needs finite ones.
    trace = []
    s = msgspec.structs.replace(start, x=0.0, y=0.0)
    for st, out in fly(CFG, s, None, 4.0,
                       command=lambda c, v, st: failsafe_command(
                           c, v, msgspec.structs.replace(st, x=math.nan))):
        assert out.valid
        trace.append(st)
    end = trace[-1]
    assert abs(end.roll) < 0.01 and abs(end.pitch) < 0.01 and abs(end.yaw_rate) < 0.01
    assert end.vz == pytest.approx(-CFG.failsafe_descent_mps, abs=0.02)
    assert min(st.vz for st in trace) > -CFG.failsafe_descent_mps - 0.1


def test_failsafe_without_attitude_is_plain_hover_thrust():
    out = failsafe_command(CFG, VEHICLE, _state(roll=math.nan, vz=math.nan))
    assert not out.valid
    assert out.reason == "attitude or vertical speed not finite: open-loop hover thrust"
    assert out.u == (VEHICLE.g, 0.0, 0.0, 0.0)
    assert out.thrust == pytest.approx((VEHICLE.m * VEHICLE.g / 4,) * 4)
