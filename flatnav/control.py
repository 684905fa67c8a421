"""Flatness tracking controller (paper section 3.2): one pure function per command.

Loop 1, altitude (eqs. 15-17):

    nu_z = z_d'' + k11 (z_d' - z') + k12 (z_d - z),   u1 = (nu_z + g) / (cos theta cos phi)

clipped to 0 <= u1 <= u1_max (|u1| < 15 of section 4.2; rotors cannot pull).

Loop 2, lateral tracking, ``cfg.variant``:

* ``paper`` -- eqs. 30, 33, 34 as published: small angles, psi ~ 0, no yaw rotation,

      u2 =  (x_d^(4) + k21 e_x^(3) + k22 e_x'' + k23 e_x' + k24 e_x) / g
      u3 = -(y_d^(4) + k31 e_y^(3) + k32 e_y'' + k33 e_y' + k34 e_y) / g

  with the state's x'' ~ g theta, x''' ~ g theta', y'' ~ -g phi, y''' ~ -g phi'.
  Deviations from the print: the roll sign follows eq. 28 (errata 3 (docs/errata.md): phi ~ -y''/g,
  eq. 33 writes +), the error terms are k21 e^(3) + k22 e'' + k23 e' + k24 e (errata 5),
  and the gains multiply *before* the 1/g, so the error dynamics are Table 1's
  (s + 1)^4 (e^(4) + k21 e^(3) + ... + k24 e = 0).

* ``exact`` (default) -- exact feedback linearization of eq. 27 with yaw coupling
  (errata 4). The vehicle's x'', y'' and x''', y''' come from its attitude, rates and
  w = u1 cos theta cos phi (= nu_z + g, eq. 16) with w' = nu_z', w'' = nu_z''
  (closed loop: z'' = nu_z). The snap is affine in (u2, u3) (``flatness``), so
  (u2, u3) solves  drift + B (u2, u3) = v  with, as eq. 26,

      v = F_d^(4) + k_1 e^(3) + k_2 e'' + k_3 e' + k_4 e      (F = x with k2, y with k3)

  which gives the same (s + 1)^4 error dynamics without the small-angle assumption.

Gains on the estimate (deviation, not in the paper: docs/errata.md #7): flying on
``state/estimate`` with ``estimate_pole_rad_s`` = a set, ``for_state`` gives k2 = k3 =
(4a, 6a^2, 4a^3, a^4), the error dynamics (s + a)^4 (a = 1: Table 1). The estimate's errors
in velocity, acceleration and jerk then hold the vehicle k3/k4 = 4/a, k2/k4 = 6/a^2 and
k1/k4 = 4/a^3 times as far off as a position error. On the truth the gains are ``k2``,
``k3`` (Table 1's by default).

Yaw (eq. 34, third line, errata 5): u4 = psi_d'' + k41 e_psi' + k42 e_psi, e_psi
wrapped to (-pi, pi].

Thrusts: eq. 41 (``mixer``); ``saturated`` when u1 or a rotor thrust was clipped.

Zero-order hold (deviation, not in the paper): the command is held for 1/rate_hz,
so it acts on average half a period after the state was measured. The caller samples
the reference at ``reference_time(cfg, state.t)`` (state time + ``lead_s``, by default
half the hold); the controller predicts the state to ``ref.t`` with eq. 1 under the
command being computed (a fixed point, two passes) and evaluates the law there.
Shifting the reference alone, without the state, is worse than no lead: the errors
then carry lead * F_d^(k+1) biases through the gains.

The core reports, the adapter decides: ``valid`` is False with a ``reason`` for a
non-finite input, a tilt near 90 degrees (eq. 15 singular), vanishing thrust (eq. 27
not invertible) or a reference too far from the state's time; the command is then
the levelling one of ``failsafe_command``. ``failsafe_command`` levels the vehicle
and descends slowly; choosing it is the service's decision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import msgspec

from flatnav.config import ControlConfig, VehicleConfig
from flatnav.flatness import input_rows, lateral_derivatives
from flatnav.mixer import thrusts_from_inputs
from flatnav.state import ReferenceSample, VehicleState

# Passes of the fixed point "command -> predicted state -> command". Each pass shrinks
# the error of the guessed command by about lead * k21 ~ 0.02; on the test path one pass
# leaves 45 um RMS, two 3 um (integration noise), a third changes nothing measurable.
_LEAD_PASSES = 2

Force = tuple[float, float, float]
NO_FORCE: Force = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ControlOutput:
    """A command; ``valid`` False means the law could not be applied (see ``reason``)."""
    u: tuple[float, float, float, float]        # u1 m/s^2, u2..u4 rad/s^2 (eq. 2)
    thrust: tuple[float, float, float, float]   # T1..T4 N (eq. 41)
    saturated: bool
    valid: bool
    reason: str


def wrap_angle(a: float) -> float:
    """a wrapped to (-pi, pi]."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


def pole_gains(a: float) -> tuple[float, float, float, float]:
    """k1..k4 of e^(4) + k1 e^(3) + k2 e'' + k3 e' + k4 e = 0 with its four poles at -a."""
    return (4.0 * a, 6.0 * a ** 2, 4.0 * a ** 3, a ** 4)


def for_state(cfg: ControlConfig, state: str) -> ControlConfig:
    """The controller's config for flying on ``state`` (truth or estimate): on the estimate,
    with ``estimate_pole_rad_s`` set, the lateral gains of its poles; else ``cfg``."""
    if state != "estimate" or cfg.estimate_pole_rad_s is None:
        return cfg
    k = pole_gains(cfg.estimate_pole_rad_s)
    return msgspec.structs.replace(cfg, k2=k, k3=k)


def hold_lead_s(cfg: ControlConfig) -> float:
    """Half the zero-order hold: on average a command acts this long after its state."""
    return 0.5 / cfg.rate_hz


def reference_time(cfg: ControlConfig, state_t: float) -> float:
    """Time at which to sample the reference for a state measured at ``state_t``."""
    return state_t + (hold_lead_s(cfg) if cfg.lead_s is None else cfg.lead_s)


def compute_command(cfg: ControlConfig, vehicle: VehicleConfig, state: VehicleState,
                    ref: ReferenceSample, force: Force = NO_FORCE,
                    force_rate: Force = NO_FORCE) -> ControlOutput:
    """Command of section 3.2 for ``state`` tracking ``ref`` (see the module docstring).

    The law is evaluated at ``ref.t``: the state is predicted over ref.t - state.t
    (sample ``ref`` at ``reference_time``; ref.t == state.t: no prediction). ``force``: the
    estimated external force per unit mass (world, m/s^2) and ``force_rate`` its derivative
    (m/s^3) to compensate (wind compensation).
    """
    reason = _invalid_reason(cfg, state, ref)
    if not all(math.isfinite(f) for f in (*force, *force_rate)):
        reason = reason or "external force not finite"
    lead = ref.t - state.t
    if not reason:
        u, u1_clipped, reason = _law(cfg, vehicle, state, ref, force, force_rate)
        for _ in range(_LEAD_PASSES if lead and not reason else 0):
            u, u1_clipped, reason = _law(cfg, vehicle, _predict(vehicle, state, u, lead, force),
                                         ref, force, force_rate)
    if reason:
        return replace(failsafe_command(cfg, vehicle, state), valid=False, reason=reason)
    thrust, clipped = thrusts_from_inputs(vehicle, u)
    return ControlOutput(u, thrust, u1_clipped or clipped, True, "")


def failsafe_command(cfg: ControlConfig, vehicle: VehicleConfig,
                     state: VehicleState) -> ControlOutput:
    """Level the vehicle, damp the yaw rate and descend at ``failsafe_descent_mps``.

    Needs only the attitude, its rates and the vertical speed (positions may be NaN).
    Without those: open-loop hover thrust m g / 4 per rotor, zero moments, valid False.
    """
    needed = (state.roll, state.pitch, state.roll_rate, state.pitch_rate, state.yaw_rate,
              state.vz)
    if not all(math.isfinite(v) for v in needed):
        u = (vehicle.g, 0.0, 0.0, 0.0)
        thrust, clipped = thrusts_from_inputs(vehicle, u)
        return ControlOutput(u, thrust, clipped, False,
                             "attitude or vertical speed not finite: open-loop hover thrust")
    k_rate, k_angle = cfg.failsafe_k
    nu_z = cfg.k11 * (-cfg.failsafe_descent_mps - state.vz)
    # A tilted vehicle gets the eq. 15 correction, bounded where eq. 15 blows up.
    tilt_cos = max(math.cos(state.pitch) * math.cos(state.roll), cfg.tilt_cos_min)
    u1, u1_clipped = _clip_u1(cfg, (nu_z + vehicle.g) / tilt_cos)
    u = (u1,
         -k_rate * state.pitch_rate - k_angle * state.pitch,
         -k_rate * state.roll_rate - k_angle * state.roll,
         -k_rate * state.yaw_rate)
    thrust, clipped = thrusts_from_inputs(vehicle, u)
    return ControlOutput(u, thrust, u1_clipped or clipped, True, "")


def _invalid_reason(cfg: ControlConfig, state: VehicleState, ref: ReferenceSample) -> str:
    if not state.is_finite():
        bad = [n for n, v in zip(VehicleState.field_names(), (state.t, *state.values()))
               if not math.isfinite(v)]
        return f"state not finite: {', '.join(bad)}"
    if not all(map(math.isfinite, (ref.t, *ref.x, *ref.y, *ref.z, *ref.yaw))):
        return "reference not finite"
    if abs(ref.t - state.t) > cfg.state_timeout_s:
        return f"reference is {ref.t - state.t:+.3f} s from the state (> state_timeout_s)"
    if math.cos(state.pitch) * math.cos(state.roll) < cfg.tilt_cos_min:
        return "tilt too large: cos(theta) cos(phi) below tilt_cos_min (eq. 15 singular)"
    return ""


def _clip_u1(cfg: ControlConfig, u1: float) -> tuple[float, bool]:
    clipped = min(max(float(u1), 0.0), cfg.u1_max)
    return clipped, clipped != float(u1)   # Python bool even for a numpy u1


def _law(cfg: ControlConfig, vehicle: VehicleConfig, s: VehicleState, ref: ReferenceSample,
         force: Force = NO_FORCE, force_rate: Force = NO_FORCE
         ) -> tuple[tuple[float, float, float, float], bool, str]:
    """(u, u1 clipped, reason) of eqs. 15-17 and 34, state and reference at one time.

    Wind compensation (beyond the paper, docs/errata.md #7): with an external force f per
    unit mass and its rate
    f', the vehicle's accelerations are the thrust's plus f and its jerks the thrust's plus
    f', so the thrust must deliver nu_z - f_z vertically (and w' = nu_z' - f_z'), and the
    lateral errors use the thrust's acceleration plus f and its jerk plus f'; the error
    dynamics keep the paper's gains (only f'' is left uncompensated)."""
    g = vehicle.g
    fx, fy, fz = force
    dfx, dfy, dfz = force_rate
    zd = ref.z
    nu_z = zd[2] + cfg.k11 * (zd[1] - s.vz) + cfg.k12 * (zd[0] - s.z)
    tilt_cos = math.cos(s.pitch) * math.cos(s.roll)
    u1, u1_clipped = _clip_u1(cfg, (nu_z - fz + g) / tilt_cos)
    k41, k42 = cfg.k4
    u4 = ref.yaw[2] + k41 * (ref.yaw[1] - s.yaw_rate) + k42 * wrap_angle(ref.yaw[0] - s.yaw)

    if cfg.variant == "paper":
        ex = _errors(ref.x, (s.x, s.vx, g * s.pitch + fx, g * s.pitch_rate + dfx))
        ey = _errors(ref.y, (s.y, s.vy, -g * s.roll + fy, -g * s.roll_rate + dfy))
        u2 = (ref.x[4] + _feedback(cfg.k2, ex)) / g
        u3 = -(ref.y[4] + _feedback(cfg.k3, ey)) / g
        return (u1, u2, u3, u4), u1_clipped, ""

    # w is what the applied (possibly clipped) u1 delivers; its derivatives are those
    # of the unsaturated closed loop z'' = nu_z.
    w = u1 * tilt_cos
    if w < cfg.thrust_accel_min:
        return (u1, 0.0, 0.0, u4), u1_clipped, \
            f"thrust acceleration {w:.2f} m/s^2 below thrust_accel_min: eq. 27 not invertible"
    nu_z1 = zd[3] + cfg.k11 * (zd[2] - nu_z) + cfg.k12 * (zd[1] - s.vz)
    nu_z2 = zd[4] + cfg.k11 * (zd[3] - nu_z1) + cfg.k12 * (zd[2] - nu_z)
    # Eq. 27 differentiated twice with theta'' = phi'' = 0: the snap's drift.
    (ax, jx, drift_x), (ay, jy, drift_y) = lateral_derivatives(
        (s.pitch, s.pitch_rate, 0.0), (s.roll, s.roll_rate, 0.0), (s.yaw, s.yaw_rate, u4),
        (w, nu_z1 - dfz, nu_z2))
    ex = _errors(ref.x, (s.x, s.vx, ax + fx, jx + dfx))
    ey = _errors(ref.y, (s.y, s.vy, ay + fy, jy + dfy))
    vx = ref.x[4] + _feedback(cfg.k2, ex) - drift_x
    vy = ref.y[4] + _feedback(cfg.k3, ey) - drift_y
    (b11, b12), (b21, b22) = input_rows(s.pitch, s.roll, s.yaw, w)
    det = b11 * b22 - b12 * b21  # -w^2 / (cos^3 theta cos^2 phi): non-zero here
    u2, u3 = (b22 * vx - b12 * vy) / det, (b11 * vy - b21 * vx) / det
    return (u1, u2, u3, u4), u1_clipped, ""


def _errors(desired, actual) -> tuple[float, float, float, float]:
    """e^(k) = F_d^(k) - F^(k) for k = 0..3 (actual given as F, F', F'', F''')."""
    return (desired[0] - actual[0], desired[1] - actual[1], desired[2] - actual[2],
            desired[3] - actual[3])


def _feedback(k, e) -> float:
    """k_1 e^(3) + k_2 e'' + k_3 e' + k_4 e (errata 5: k[0] weighs the 3rd derivative)."""
    return k[0] * e[3] + k[1] * e[2] + k[2] * e[1] + k[3] * e[0]


def _predict(vehicle: VehicleConfig, s: VehicleState, u, dt: float,
             force: Force = NO_FORCE) -> VehicleState:
    """State after ``dt`` under the held command u (and the force per unit mass): 2nd-order
    Taylor step of eq. 1."""
    u1, u2, u3, u4 = u
    cf, sf = math.cos(s.roll), math.sin(s.roll)
    ct, st = math.cos(s.pitch), math.sin(s.pitch)
    cp, sp = math.cos(s.yaw), math.sin(s.yaw)
    ax = u1 * (cp * st * cf + sp * sf) + force[0]
    ay = u1 * (sp * st * cf - cp * sf) + force[1]
    az = u1 * ct * cf - vehicle.g + force[2]
    half = 0.5 * dt * dt
    return VehicleState(
        s.t + dt,
        s.x + s.vx * dt + ax * half, s.y + s.vy * dt + ay * half, s.z + s.vz * dt + az * half,
        s.vx + ax * dt, s.vy + ay * dt, s.vz + az * dt,
        s.roll + s.roll_rate * dt + u3 * half, s.pitch + s.pitch_rate * dt + u2 * half,
        s.yaw + s.yaw_rate * dt + u4 * half,
        s.roll_rate + u3 * dt, s.pitch_rate + u2 * dt, s.yaw_rate + u4 * dt)
