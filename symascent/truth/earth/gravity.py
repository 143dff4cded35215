"""Earth gravitation in the Earth-centred inertial frame (i), SI.

The inertial frame is aligned with the Earth-fixed frame at t = 0 and its axis 3 is the spin axis
(docs/conventions.md §1, design notes §8), so the zonal J2 term, being axially symmetric about the
spin axis, has the same form in i and in the Earth-fixed frame: the Earth rotation angle ω t
changes only x and y, which the J2 term sees through ρ² = x² + y² alone.  No rotation is needed.
"""
from __future__ import annotations

from symascent.math import smath as sm

MU_WGS84_M3PS2 = 3.986004418e14   # WGS-84 (G) μ including the atmosphere
J2_WGS84 = 1.08262668e-3          # NESC check-case J2 (unnormalised; = −√5 C̄20 of WGS-84)
A_WGS84_M = 6378137.0


def point_mass(r_i, mu_m3ps2=MU_WGS84_M3PS2):
    """Point-mass attraction g = −μ r / |r|³."""
    rn = sm.norm(r_i)
    return -mu_m3ps2 / rn ** 3 * r_i


def inverse_square(r_i, mu_m3ps2=MU_WGS84_M3PS2):
    """The NESC "1/R²" model: magnitude μ/|r|² toward the centre, i.e. the point-mass field."""
    return point_mass(r_i, mu_m3ps2)


def j2(r_i, mu_m3ps2=MU_WGS84_M3PS2, j2_coef=J2_WGS84, a_m=A_WGS84_M):
    """Point mass plus the J2 zonal term (gradient of U = μ/r [1 − J2 (a/r)² P2(z/r)]):

        g_xy = −μ r_xy / r³ [1 + 1.5 J2 (a/r)² (1 − 5 z²/r²)]
        g_z  = −μ z    / r³ [1 + 1.5 J2 (a/r)² (3 − 5 z²/r²)]
    """
    r2 = sm.dot(r_i, r_i)
    rn = sm.sqrt(r2)
    k = 1.5 * j2_coef * a_m * a_m / r2
    s2 = r_i[2] * r_i[2] / r2
    c = -mu_m3ps2 / (r2 * rn)
    return sm.vec(c * r_i[0] * (1 + k * (1 - 5 * s2)),
                  c * r_i[1] * (1 + k * (1 - 5 * s2)),
                  c * r_i[2] * (1 + k * (3 - 5 * s2)))
