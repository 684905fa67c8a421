"""The speed work kept the arithmetic: the fast kernels against the straightforward versions
they replaced (commit bd53908), compared exactly (==, not approx) on random inputs.

A change of the order of operations in a kernel shows here as a difference in the last
digit, before it shows as a different flight.
"""

import math

import numpy as np
import pytest

from flatnav.config import VehicleConfig
from flatnav.dynamics import step, stepper
from flatnav.flatness import input_matrix, input_rows, lateral_derivatives
from flatnav.mixer import mixer_matrix, thrusts_from_inputs
from flatnav.reference import ReferenceTrajectory

V = VehicleConfig()
SEED = 20261215
FAST_SAMPLE = 3   # trials per comparison in the fast tier; the rest are marked bulk


def trials(n: int) -> list:
    return [pytest.param(k, marks=() if k < FAST_SAMPLE else pytest.mark.bulk) for k in range(n)]


def trial_rng(comparison: int, trial: int) -> np.random.Generator:
    """Each trial's own stream, from its comparison and id alone: a failing id reproduces
    when run by itself, in any order, in any tier."""
    return np.random.default_rng([SEED, comparison, trial])


# -- the replaced versions, as they were ------------------------------------------------

def _mul(a, b):
    return a[0] * b[0], a[0] * b[1] + a[1] * b[0], a[0] * b[2] + a[1] * b[1] + a[2] * b[0]


def _div(a, b):
    q0 = a[0] / b[0]
    q1 = (a[1] - b[1] * q0) / b[0]
    return q0, q1, (a[2] - b[1] * q1 - b[2] * q0) / b[0]


def _sincos(g):
    s0, c0 = math.sin(g[0]), math.cos(g[0])
    s1, c1 = c0 * g[1], -s0 * g[1]
    return ((s0, s1, 0.5 * (g[1] * c1 + 2.0 * g[2] * c0)),
            (c0, c1, -0.5 * (g[1] * s1 + 2.0 * g[2] * s0)))


def old_lateral_derivatives(theta, phi, psi, w):
    jets = [(f[0], f[1], 0.5 * f[2]) for f in (theta, phi, psi, w)]
    (st, ct), (sf, cf), (sp, cp) = (_sincos(j) for j in jets[:3])
    tan_t = _div(st, ct)
    roll_term = _div(sf, _mul(cf, ct))
    hx = tuple(a + b for a, b in zip(_mul(tan_t, cp), _mul(roll_term, sp)))
    hy = tuple(a - b for a, b in zip(_mul(tan_t, sp), _mul(roll_term, cp)))
    ax, ay = _mul(jets[3], hx), _mul(jets[3], hy)
    return (ax[0], ax[1], 2.0 * ax[2]), (ay[0], ay[1], 2.0 * ay[2])


def old_input_matrix(theta, phi, psi, w):
    ct, tt = math.cos(theta), math.tan(theta)
    sec2_t, sec2_f, tf = 1.0 / ct ** 2, 1.0 / math.cos(phi) ** 2, math.tan(phi)
    cp, sp = math.cos(psi), math.sin(psi)
    return w * np.array([[sec2_t * cp + tf * tt * sp / ct, sec2_f * sp / ct],
                         [sec2_t * sp - tf * tt * cp / ct, -sec2_f * cp / ct]])


def old_thrusts_from_inputs(vehicle, u):
    raw = mixer_matrix(vehicle) @ np.asarray(u, float)
    clipped = np.clip(raw, 0.0, vehicle.thrust_max_n)
    return clipped, bool(np.any(np.abs(clipped - raw) > 1e-12))


def old_hermite(d, i, s, h):
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
    out = []
    last = d.shape[0] - 1
    for k in range(last + 1):
        p0, p1 = d[k, i], d[k, i + 1]
        if k == last:
            out.append(float(p0 + s * (p1 - p0)))
        else:
            out.append(float(h00 * p0 + h10 * h * d[k + 1, i] + h01 * p1
                             + h11 * h * d[k + 1, i + 1]))
    return tuple(out)


def old_sample(tr, t):
    tt = tr.t
    if t <= tt[0] or t >= tt[-1]:
        i = 0 if t <= tt[0] else len(tt) - 1
        return (t, tuple(tr.x[:, i]), tuple(tr.y[:, i]), tuple(tr.z[:, i]), tuple(tr.yaw[:, i]))
    i = int(np.searchsorted(tt, t, side="right")) - 1
    h = float(tt[i + 1] - tt[i])
    s = (t - float(tt[i])) / h
    return (t, old_hermite(tr.x, i, s, h), old_hermite(tr.y, i, s, h),
            old_hermite(tr.z, i, s, h), old_hermite(tr.yaw, i, s, h))


def old_step(vehicle, s, thrusts, dt,
             force=(0.0, 0.0, 0.0)):
    """One RK4 step of eq. 1 from state ``s`` (12 floats) with thrusts T1..T4 held for ``dt``."""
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
    fx, fy, fz = force
    ax, ay, az = fx / m, fy / m, fz / m - g

    x, y, z, vx, vy, vz, ph, th, ps, wph, wth, wps = s

    if z <= 0.0 and vz <= 0.0 and u1 + az <= 0.0:
        # Resting on the ground (level): thrust is vertical and does not lift it.
        return (x, y, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, ps, 0.0, 0.0, 0.0)

    # Angular part of eq. 1 is linear: its stage derivatives need no trig.
    def acc(vx, vy, vz, ph, th, ps):
        cph, sph = math.cos(ph), math.sin(ph)
        cth, sth = math.cos(th), math.sin(th)
        cps, sps = math.cos(ps), math.sin(ps)
        return (u1 * (cps * sth * cph + sps * sph) - d1 * vx + ax,
                u1 * (sps * sth * cph - cps * sph) - d2 * vy + ay,
                u1 * cth * cph - d3 * vz + az)

    h = 0.5 * dt
    # stage 1
    a1x, a1y, a1z = acc(vx, vy, vz, ph, th, ps)
    b1ph, b1th, b1ps = u3 - d5 * wph, u2 - d4 * wth, u4 - d6 * wps
    # stage 2
    vx2, vy2, vz2 = vx + h * a1x, vy + h * a1y, vz + h * a1z
    ph2, th2, ps2 = ph + h * wph, th + h * wth, ps + h * wps
    wph2, wth2, wps2 = wph + h * b1ph, wth + h * b1th, wps + h * b1ps
    a2x, a2y, a2z = acc(vx2, vy2, vz2, ph2, th2, ps2)
    b2ph, b2th, b2ps = u3 - d5 * wph2, u2 - d4 * wth2, u4 - d6 * wps2
    # stage 3
    vx3, vy3, vz3 = vx + h * a2x, vy + h * a2y, vz + h * a2z
    ph3, th3, ps3 = ph + h * wph2, th + h * wth2, ps + h * wps2
    wph3, wth3, wps3 = wph + h * b2ph, wth + h * b2th, wps + h * b2ps
    a3x, a3y, a3z = acc(vx3, vy3, vz3, ph3, th3, ps3)
    b3ph, b3th, b3ps = u3 - d5 * wph3, u2 - d4 * wth3, u4 - d6 * wps3
    # stage 4
    vx4, vy4, vz4 = vx + dt * a3x, vy + dt * a3y, vz + dt * a3z
    ph4, th4, ps4 = ph + dt * wph3, th + dt * wth3, ps + dt * wps3
    wph4, wth4, wps4 = wph + dt * b3ph, wth + dt * b3th, wps + dt * b3ps
    a4x, a4y, a4z = acc(vx4, vy4, vz4, ph4, th4, ps4)
    b4ph, b4th, b4ps = u3 - d5 * wph4, u2 - d4 * wth4, u4 - d6 * wps4

    c = dt / 6.0
    zn = z + c * (vz + 2.0 * (vz2 + vz3) + vz4)
    vzn = vz + c * (a1z + 2.0 * (a2z + a3z) + a4z)
    if zn < 0.0:
        # Touchdown: inelastic contact, the vehicle comes to rest level on the ground.
        return (x + c * (vx + 2.0 * (vx2 + vx3) + vx4), y + c * (vy + 2.0 * (vy2 + vy3) + vy4),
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



# -- the comparisons ----------------------------------------------------------------------

def _jet(rng, scale):
    return tuple(float(v) for v in rng.normal(0.0, scale, 3))


@pytest.mark.parametrize("trial", trials(300))
def test_lateral_derivatives_are_the_replaced_ones_to_the_last_digit(trial):
    rng = trial_rng(1, trial)
    theta, phi, psi = _jet(rng, 0.3), _jet(rng, 0.3), _jet(rng, 2.0)
    w = (9.81 + float(rng.normal(0, 2)), float(rng.normal(0, 3)), float(rng.normal(0, 10)))
    args = (theta, phi, psi, w)
    assert lateral_derivatives(*args) == old_lateral_derivatives(*args)
    assert input_rows(theta[0], phi[0], psi[0], w[0]) == \
        tuple(map(tuple, old_input_matrix(theta[0], phi[0], psi[0], w[0]).tolist()))
    np.testing.assert_array_equal(input_matrix(theta[0], phi[0], psi[0], w[0]),
                                  old_input_matrix(theta[0], phi[0], psi[0], w[0]))


@pytest.mark.parametrize("trial", trials(300))
def test_thrusts_are_the_replaced_ones_to_the_last_digit(trial):
    rng = trial_rng(2, trial)
    u = (float(rng.uniform(0, 16)), *(float(v) for v in rng.normal(0, 4, 3)))
    thrust, clipped = thrusts_from_inputs(V, u)
    old, old_clipped = old_thrusts_from_inputs(V, u)
    assert thrust == tuple(old.tolist()) and clipped == old_clipped


def _state(rng):
    s = rng.normal(0, 1, 12)
    s[2] = abs(s[2]) * 10 + 0.5   # airborne
    s[6:8] *= 0.3
    return tuple(float(v) for v in s)


@pytest.mark.parametrize("trial", trials(200))
def test_rk4_stepper_is_the_replaced_step_to_the_last_digit(trial):
    rng = trial_rng(3, trial)
    thrusts = tuple(float(v) for v in rng.uniform(0, 4, 4))
    force = tuple(float(v) for v in rng.normal(0, 2, 3)) if trial % 2 else (0.0, 0.0, 0.0)
    s = old = _state(rng)
    rk4 = stepper(V, thrusts, 0.001)
    for _ in range(10):   # one control period, state fed back
        s, old = rk4(s, force), old_step(V, old, thrusts, 0.001, force)
        assert s == old
    assert step(V, old, thrusts, 0.001, force) == old_step(V, old, thrusts, 0.001, force)


def test_rk4_on_the_ground_and_at_touchdown_is_the_replaced_step():
    rest = (1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0)
    falling = (1.0, 2.0, 0.0005, 0.1, 0.0, -1.0, 0.01, 0.02, 0.3, 0.0, 0.0, 0.0)
    for s in (rest, falling):
        for thrusts in ((0.0,) * 4, (1.0,) * 4, (3.0,) * 4):
            assert stepper(V, thrusts, 0.001)(s) == old_step(V, s, thrusts, 0.001)


def test_reference_samples_are_the_replaced_ones_to_the_last_digit():
    rng = trial_rng(4, 0)
    n = 400
    t = np.linspace(2.0, 17.0, n)
    tr = ReferenceTrajectory(t, rng.normal(0, 1, (5, n)), rng.normal(0, 1, (5, n)),
                             rng.normal(0, 1, (5, n)), rng.normal(0, 1, (3, n)))
    times = [0.0, 2.0, 17.0, 20.0, *map(float, rng.uniform(1.5, 17.5, 2000)), *map(float, t[:50])]
    for x in times:
        new = tr.sample(x)
        assert (new.t, new.x, new.y, new.z, new.yaw) == old_sample(tr, x)
