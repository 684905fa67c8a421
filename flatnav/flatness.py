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



# Order-2 Taylor arithmetic on plain floats, (f, f', f''/2): this runs three times per
# command, where numpy jets on scalars cost ten times more.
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


def lateral_derivatives(theta, phi, psi, w):
    """Acceleration, jerk and snap drift of eq. 27 for x and y.

    Each argument is (f, f', f''); with theta'' = phi'' = 0 the snap is the drift
    of the affine map snap = drift + B (u2, u3). Returns
    ((x2, x3, drift_x), (y2, y3, drift_y)).
    """
    jets = [(f[0], f[1], 0.5 * f[2]) for f in (theta, phi, psi, w)]
    (st, ct), (sf, cf), (sp, cp) = (_sincos(j) for j in jets[:3])
    tan_t = _div(st, ct)
    roll_term = _div(sf, _mul(cf, ct))  # tan phi / cos theta
    hx = tuple(a + b for a, b in zip(_mul(tan_t, cp), _mul(roll_term, sp)))
    hy = tuple(a - b for a, b in zip(_mul(tan_t, sp), _mul(roll_term, cp)))
    ax, ay = _mul(jets[3], hx), _mul(jets[3], hy)
    return (ax[0], ax[1], 2.0 * ax[2]), (ay[0], ay[1], 2.0 * ay[2])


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
