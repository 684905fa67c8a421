"""The flat map of the lateral dynamics: eqs. 27 and 28.

With u1 from eq. 15 the horizontal acceleration of eq. 1 is (eq. 27)

    (x'', y'') = w h(theta, phi, psi),   w = u1 cos theta cos phi  (= nu_z + g, eq. 16)
    h = (tan theta cos psi + tan phi sin psi / cos theta,
         tan theta sin psi - tan phi cos psi / cos theta)

and its inverse gives the attitude for a given acceleration (eq. 28). Differentiating
eq. 27 twice, the snap is affine in (u2, u3) = (theta'', phi'') (eq. 29):

    (x^(4), y^(4)) = drift + B (u2, u3),   B = w [dh/dtheta, dh/dphi]

``lateral_derivatives`` evaluates the acceleration, jerk and drift exactly;
``input_matrix`` is B. det B = -w^2 / (cos^3 theta cos^2 phi): B is invertible
whenever w != 0 and the tilt is below 90 degrees, so the only singularities are
vanishing thrust and an upright-to-sideways tilt (the caller checks both).
"""

from __future__ import annotations

import math

import numpy as np



def lateral_derivatives(theta, phi, psi, w):
    """Acceleration, jerk and snap drift of eq. 27 for x and y.

    Each argument is (f, f', f''); with theta'' = phi'' = 0 the snap is the drift
    of the affine map snap = drift + B (u2, u3). Returns
    ((x2, x3, drift_x), (y2, y3, drift_y)).

    Order-2 Taylor arithmetic on plain floats, jets (f, f', f''/2), written out: this
    runs three times per command, where numpy jets on scalars cost ten times more and a
    function call per jet product costs more than the product.
    """
    t0, t1, t2 = theta[0], theta[1], 0.5 * theta[2]
    f0, f1, f2 = phi[0], phi[1], 0.5 * phi[2]
    p0, p1, p2 = psi[0], psi[1], 0.5 * psi[2]
    w0, w1, w2 = w[0], w[1], 0.5 * w[2]
    # sin and cos of each angle jet
    st0, ct0 = math.sin(t0), math.cos(t0)
    st1, ct1 = ct0 * t1, -st0 * t1
    st2, ct2 = 0.5 * (t1 * ct1 + 2.0 * t2 * ct0), -0.5 * (t1 * st1 + 2.0 * t2 * st0)
    sf0, cf0 = math.sin(f0), math.cos(f0)
    sf1, cf1 = cf0 * f1, -sf0 * f1
    sf2, cf2 = 0.5 * (f1 * cf1 + 2.0 * f2 * cf0), -0.5 * (f1 * sf1 + 2.0 * f2 * sf0)
    sp0, cp0 = math.sin(p0), math.cos(p0)
    sp1, cp1 = cp0 * p1, -sp0 * p1
    sp2, cp2 = 0.5 * (p1 * cp1 + 2.0 * p2 * cp0), -0.5 * (p1 * sp1 + 2.0 * p2 * sp0)
    # q = tan theta = st / ct
    q0 = st0 / ct0
    q1 = (st1 - ct1 * q0) / ct0
    q2 = (st2 - ct1 * q1 - ct2 * q0) / ct0
    # r = tan phi / cos theta = sf / (cf ct)
    m0, m1, m2 = cf0 * ct0, cf0 * ct1 + cf1 * ct0, cf0 * ct2 + cf1 * ct1 + cf2 * ct0
    r0 = sf0 / m0
    r1 = (sf1 - m1 * r0) / m0
    r2 = (sf2 - m1 * r1 - m2 * r0) / m0
    # h of eq. 27: hx = q cp + r sp, hy = q sp - r cp
    hx0 = q0 * cp0 + r0 * sp0
    hx1 = (q0 * cp1 + q1 * cp0) + (r0 * sp1 + r1 * sp0)
    hx2 = (q0 * cp2 + q1 * cp1 + q2 * cp0) + (r0 * sp2 + r1 * sp1 + r2 * sp0)
    hy0 = q0 * sp0 - r0 * cp0
    hy1 = (q0 * sp1 + q1 * sp0) - (r0 * cp1 + r1 * cp0)
    hy2 = (q0 * sp2 + q1 * sp1 + q2 * sp0) - (r0 * cp2 + r1 * cp1 + r2 * cp0)
    # (x'', y'') = w h
    return ((w0 * hx0, w0 * hx1 + w1 * hx0, 2.0 * (w0 * hx2 + w1 * hx1 + w2 * hx0)),
            (w0 * hy0, w0 * hy1 + w1 * hy0, 2.0 * (w0 * hy2 + w1 * hy1 + w2 * hy0)))


def input_rows(theta: float, phi: float, psi: float, w: float
               ) -> tuple[tuple[float, float], tuple[float, float]]:
    """B = w d h / d(theta, phi), the snap's sensitivity to (u2, u3), as plain floats."""
    ct, tt = math.cos(theta), math.tan(theta)
    sec2_t, sec2_f, tf = 1.0 / ct ** 2, 1.0 / math.cos(phi) ** 2, math.tan(phi)
    cp, sp = math.cos(psi), math.sin(psi)
    return ((w * (sec2_t * cp + tf * tt * sp / ct), w * (sec2_f * sp / ct)),
            (w * (sec2_t * sp - tf * tt * cp / ct), w * (-sec2_f * cp / ct)))


def input_matrix(theta: float, phi: float, psi: float, w: float) -> np.ndarray:
    """B = w d h / d(theta, phi): the snap's sensitivity to (u2, u3)."""
    return np.array(input_rows(theta, phi, psi, w))


def tilt_from_acceleration(xdd, ydd, zdd, psi, g: float):
    """(theta, phi) of eq. 28 for the acceleration (x'', y'', z'') at yaw psi (arrays or floats).

    atan2 equals eq. 28's arctan for z'' + g > 0 and stays defined at z'' + g = 0.
    """
    xdd, ydd, zdd, psi = (np.asarray(a, float) for a in (xdd, ydd, zdd, psi))
    theta = np.arctan2(np.cos(psi) * xdd + np.sin(psi) * ydd, zdd + g)
    phi = np.arcsin(np.clip((np.sin(psi) * xdd - np.cos(psi) * ydd)
                            / np.sqrt(xdd ** 2 + ydd ** 2 + (zdd + g) ** 2), -1.0, 1.0))
    return theta, phi
