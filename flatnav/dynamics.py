"""Rigid-body model of eq. 1 driven by the rotor thrusts of eq. 2, integrated by RK4.

    x''     = u1 (cos psi sin theta cos phi + sin psi sin phi) - K1 x'/m + Fx/m
    y''     = u1 (sin psi sin theta cos phi - cos psi sin phi) - K2 y'/m + Fy/m
    z''     = u1 cos theta cos phi - g                          - K3 z'/m + Fz/m
    theta'' = u2 - l K4 theta'/I1
    phi''   = u3 - l K5 phi'/I2
    psi''   = u4 - K6 psi'/I3                                               (eq. 1)

with (u1..u4) from the thrusts T1..T4 by eq. 2 and K1..K6 = ``VehicleConfig.drag``.
Additions to the paper's model (the simulator needs them):

* an external world force F (wind gust), added as F/m to the translational
  accelerations; ``gust_force`` gives a (1 - cos) rise and fall;
* the ground z = 0: on the ground the vehicle rests (z = 0, velocities zero,
  attitude level, yaw held) until the net vertical force lifts it; a vehicle
  that reaches z < 0 is put at rest on the ground (inelastic touchdown).

State order is that of ``VehicleState.vector()``:
(x, y, z, vx, vy, vz, roll, pitch, yaw, roll_rate, pitch_rate, yaw_rate).

Integration: classical fixed-step RK4; thrusts are held over a step (zero-order
hold) and the external force is sampled at the step's midpoint. The step is
written with plain floats and ``math``: it runs 1000 times per simulated second;
:func:`stepper` computes what a thrust set fixes (eq. 2's inputs, the drag terms) once for
the steps of a control period.
A NaN thrust or force is not hidden: it propagates into the returned state
(the caller checks ``VehicleState.is_finite()``).
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

from flatnav.config import GustConfig, VehicleConfig
from flatnav.state import VehicleState

Force = tuple[float, float, float]
_NO_FORCE: Force = (0.0, 0.0, 0.0)


def gusts_force(gusts: Sequence[GustConfig], t: float) -> Force:
    """World force of several gusts at time t: their sum (one gust: its force as it is)."""
    if len(gusts) == 1:
        return gust_force(gusts[0], t)
    forces = [gust_force(g, t) for g in gusts]
    return tuple(sum(f[i] for f in forces) for i in range(3))


def gust_force(gust: GustConfig, t: float) -> Force:
    """World force of the gust at time t: peak * (1 - cos(2 pi tau)) / 2 over its window."""
    if gust.duration_s <= 0.0:
        return _NO_FORCE
    tau = (t - gust.start_s) / gust.duration_s
    if not 0.0 < tau < 1.0:
        return _NO_FORCE
    w = 0.5 * (1.0 - math.cos(2.0 * math.pi * tau))
    fx, fy, fz = gust.force_n
    return (w * fx, w * fy, w * fz)


def stepper(vehicle: VehicleConfig, thrusts: Sequence[float], dt: float, ground: bool = True
            ) -> Callable[[Sequence[float], Sequence[float]], tuple[float, ...]]:
    """The RK4 step of eq. 1 for thrusts T1..T4 held over ``dt``: ``f(s, force) -> s'``;
    ``ground`` False: no ground contact (the estimator's smooth model, flatnav/estimator.py).

    The inputs of eq. 2 and the drag coefficients are computed once per thrust set (one
    control period of 10 steps shares them); the arithmetic of each step is that of
    :func:`step`, operation for operation.
    """
    m, l, g = vehicle.m, vehicle.l, vehicle.g
    t1, t2, t3, t4 = thrusts
    # eq. 2
    u1 = (t1 + t2 + t3 + t4) / m
    u2 = l * (-t1 - t2 + t3 + t4) / vehicle.I1
    u3 = l * (-t1 + t2 + t3 - t4) / vehicle.I2
    u4 = vehicle.C * (t1 - t2 + t3 - t4) / vehicle.I3
    k1, k2, k3, k4, k5, k6 = vehicle.drag
    d1, d2, d3 = k1 / m, k2 / m, k3 / m
    d4, d5, d6 = l * k4 / vehicle.I1, l * k5 / vehicle.I2, k6 / vehicle.I3
    h, c = 0.5 * dt, dt / 6.0
    cos, sin = math.cos, math.sin

    def rk4(s: Sequence[float], force: Sequence[float] = _NO_FORCE) -> tuple[float, ...]:
        fx, fy, fz = force
        ax, ay, az = fx / m, fy / m, fz / m - g
        x, y, z, vx, vy, vz, ph, th, ps, wph, wth, wps = s

        if ground and z <= 0.0 and vz <= 0.0 and u1 + az <= 0.0:
            # Resting on the ground (level): thrust is vertical and does not lift it.
            return (x, y, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, ps, 0.0, 0.0, 0.0)

        # The translational accelerations of eq. 1, written out at each stage (a call per
        # stage costs more than the stage); the angular part is linear: no trig.
        # stage 1
        cph, sph, cth, sth, cps, sps = cos(ph), sin(ph), cos(th), sin(th), cos(ps), sin(ps)
        a1x = u1 * (cps * sth * cph + sps * sph) - d1 * vx + ax
        a1y = u1 * (sps * sth * cph - cps * sph) - d2 * vy + ay
        a1z = u1 * cth * cph - d3 * vz + az
        b1ph, b1th, b1ps = u3 - d5 * wph, u2 - d4 * wth, u4 - d6 * wps
        # stage 2
        vx2, vy2, vz2 = vx + h * a1x, vy + h * a1y, vz + h * a1z
        ph2, th2, ps2 = ph + h * wph, th + h * wth, ps + h * wps
        wph2, wth2, wps2 = wph + h * b1ph, wth + h * b1th, wps + h * b1ps
        cph, sph, cth, sth, cps, sps = cos(ph2), sin(ph2), cos(th2), sin(th2), cos(ps2), sin(ps2)
        a2x = u1 * (cps * sth * cph + sps * sph) - d1 * vx2 + ax
        a2y = u1 * (sps * sth * cph - cps * sph) - d2 * vy2 + ay
        a2z = u1 * cth * cph - d3 * vz2 + az
        b2ph, b2th, b2ps = u3 - d5 * wph2, u2 - d4 * wth2, u4 - d6 * wps2
        # stage 3
        vx3, vy3, vz3 = vx + h * a2x, vy + h * a2y, vz + h * a2z
        ph3, th3, ps3 = ph + h * wph2, th + h * wth2, ps + h * wps2
        wph3, wth3, wps3 = wph + h * b2ph, wth + h * b2th, wps + h * b2ps
        cph, sph, cth, sth, cps, sps = cos(ph3), sin(ph3), cos(th3), sin(th3), cos(ps3), sin(ps3)
        a3x = u1 * (cps * sth * cph + sps * sph) - d1 * vx3 + ax
        a3y = u1 * (sps * sth * cph - cps * sph) - d2 * vy3 + ay
        a3z = u1 * cth * cph - d3 * vz3 + az
        b3ph, b3th, b3ps = u3 - d5 * wph3, u2 - d4 * wth3, u4 - d6 * wps3
        # stage 4
        vx4, vy4, vz4 = vx + dt * a3x, vy + dt * a3y, vz + dt * a3z
        ph4, th4, ps4 = ph + dt * wph3, th + dt * wth3, ps + dt * wps3
        wph4, wth4, wps4 = wph + dt * b3ph, wth + dt * b3th, wps + dt * b3ps
        cph, sph, cth, sth, cps, sps = cos(ph4), sin(ph4), cos(th4), sin(th4), cos(ps4), sin(ps4)
        a4x = u1 * (cps * sth * cph + sps * sph) - d1 * vx4 + ax
        a4y = u1 * (sps * sth * cph - cps * sph) - d2 * vy4 + ay
        a4z = u1 * cth * cph - d3 * vz4 + az
        b4ph, b4th, b4ps = u3 - d5 * wph4, u2 - d4 * wth4, u4 - d6 * wps4

        zn = z + c * (vz + 2.0 * (vz2 + vz3) + vz4)
        vzn = vz + c * (a1z + 2.0 * (a2z + a3z) + a4z)
        if ground and zn < 0.0:
            # Touchdown: inelastic contact, the vehicle comes to rest level on the ground.
            return (x + c * (vx + 2.0 * (vx2 + vx3) + vx4),
                    y + c * (vy + 2.0 * (vy2 + vy3) + vy4),
                    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, ps + c * (wps + 2.0 * (wps2 + wps3) + wps4),
                    0.0, 0.0, 0.0)
        return (x + c * (vx + 2.0 * (vx2 + vx3) + vx4),
                y + c * (vy + 2.0 * (vy2 + vy3) + vy4),
                zn,
                vx + c * (a1x + 2.0 * (a2x + a3x) + a4x),
                vy + c * (a1y + 2.0 * (a2y + a3y) + a4y),
                vzn,
                ph + c * (wph + 2.0 * (wph2 + wph3) + wph4),
                th + c * (wth + 2.0 * (wth2 + wth3) + wth4),
                ps + c * (wps + 2.0 * (wps2 + wps3) + wps4),
                wph + c * (b1ph + 2.0 * (b2ph + b3ph) + b4ph),
                wth + c * (b1th + 2.0 * (b2th + b3th) + b4th),
                wps + c * (b1ps + 2.0 * (b2ps + b3ps) + b4ps))

    return rk4


def step(vehicle: VehicleConfig, s: Sequence[float], thrusts: Sequence[float], dt: float,
         force: Sequence[float] = _NO_FORCE, ground: bool = True) -> tuple[float, ...]:
    """One RK4 step of eq. 1 from state ``s`` (12 floats) with thrusts T1..T4 held for ``dt``;
    ``ground`` False: no ground contact (the estimator's smooth model)."""
    return stepper(vehicle, thrusts, dt, ground)(s, force)


def advance(vehicle: VehicleConfig, state: VehicleState, thrusts: Sequence[float],
            duration: float, dt: float,
            force_fn: Callable[[float], Sequence[float]] | None = None) -> VehicleState:
    """Integrate n = round(duration / dt) RK4 steps with the thrusts held; force_fn(t) in N."""
    n = round(duration / dt)
    t0 = state.t
    s = tuple(state.vector().tolist())
    thrusts = tuple(float(v) for v in thrusts)
    rk4 = stepper(vehicle, thrusts, dt)
    for k in range(n):
        s = rk4(s, _NO_FORCE if force_fn is None else force_fn(t0 + (k + 0.5) * dt))
    return VehicleState.from_vector(t0 + n * dt, s)
