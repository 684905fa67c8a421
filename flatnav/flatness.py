"""The flat map of the lateral dynamics: eqs. 27 and 28.

With u1 from eq. 15 the horizontal acceleration of eq. 1 is (eq. 27)

    (x'', y'') = w h(theta, phi, psi),   w = u1 cos theta cos phi  (= nu_z + g, eq. 16)
    h = (tan theta cos psi + tan phi sin psi / cos theta,
         tan theta sin psi - tan phi cos psi / cos theta)

and its inverse gives the attitude for a given acceleration (eq. 28). Differentiating
eq. 27 twice, the snap is affine in (u2, u3) = (theta'', phi'') (eq. 29):

    (x^(4), y^(4)) = drift + B (u2, u3),   B = w [dh/dtheta, dh/dphi]

``lateral_jets`` evaluates the acceleration, jerk and drift exactly with jets;
``input_matrix`` is B. det B = -w^2 / (cos^3 theta cos^2 phi): B is invertible
whenever w != 0 and the tilt is below 90 degrees, so the only singularities are
vanishing thrust and an upright-to-sideways tilt (the caller checks both).
"""

from __future__ import annotations

import math

import numpy as np

from flatnav.jet import Jet


def lateral_jets(theta, phi, psi, w) -> tuple[Jet, Jet]:
    """Jets of (x, y)'' of eq. 27 from jets of theta, phi, psi and w (any common order)."""
    st, ct = theta.sincos()
    sf, cf = phi.sincos()
    sp, cp = psi.sincos()
    tan_t = st / ct
    roll_term = sf / (cf * ct)  # tan phi / cos theta
    return w * (tan_t * cp + roll_term * sp), w * (tan_t * sp - roll_term * cp)


def input_matrix(theta: float, phi: float, psi: float, w: float) -> np.ndarray:
    """B = w d h / d(theta, phi): the snap's sensitivity to (u2, u3)."""
    ct, tt = math.cos(theta), math.tan(theta)
    sec2_t, sec2_f, tf = 1.0 / ct ** 2, 1.0 / math.cos(phi) ** 2, math.tan(phi)
    cp, sp = math.cos(psi), math.sin(psi)
    return w * np.array([[sec2_t * cp + tf * tt * sp / ct, sec2_f * sp / ct],
                         [sec2_t * sp - tf * tt * cp / ct, -sec2_f * cp / ct]])


def tilt_from_acceleration(xdd, ydd, zdd, psi, g: float):
    """(theta, phi) of eq. 28 for the acceleration (x'', y'', z'') at yaw psi (arrays or floats).

    atan2 equals eq. 28's arctan for z'' + g > 0 and stays defined at z'' + g = 0.
    """
    xdd, ydd, zdd, psi = (np.asarray(a, float) for a in (xdd, ydd, zdd, psi))
    theta = np.arctan2(np.cos(psi) * xdd + np.sin(psi) * ydd, zdd + g)
    phi = np.arcsin(np.clip((np.sin(psi) * xdd - np.cos(psi) * ydd)
                            / np.sqrt(xdd ** 2 + ydd ** 2 + (zdd + g) ** 2), -1.0, 1.0))
    return theta, phi
