"""Aerodynamics: coefficient tables, air-relative angles, dynamic pressure, forces and moments.

Tables are CasADi interpolants (they evaluate on floats, numpy, SX and MX, with exact derivatives).
Method ``'linear'`` reproduces a DAVE-ML gridded table exactly (S-119 specifies linear
interpolation) and is what the NESC validation uses; its derivative exists everywhere except on the
breakpoints, where it jumps.  Method ``'bspline'`` is CasADi's interpolating cubic B-spline: it
passes through every table point and is C² (degree min(3, n−1) per axis: a 3-point axis
is quadratic), so Jacobians are continuous — use it for gradient-based
design and linearisation (it can overshoot between points with corners, e.g. C_D at α = 0).
Inputs are clamped to the table range (DAVE-ML ``extrapolate="neither"``), so the derivative with
respect to an input outside the range is zero.

Body axes: x forward (nose), y right, z down.  α = atan2(w, u), β = atan2(v, √(u² + w²)) of the
air-relative velocity in body axes; total angle of attack α_T = atan2(√(v² + w²), u).
"""
from __future__ import annotations

import numpy as np

from symascent.math import smath as sm
from symascent.truth.earth.tables import Table


def air_angles(v_air_b_mps):
    """(speed, α, β, α_T) of the air-relative velocity in body axes (rad)."""
    u, v, w = v_air_b_mps[0], v_air_b_mps[1], v_air_b_mps[2]
    speed = sm.norm(v_air_b_mps)
    alpha = sm.atan2(w, u)
    beta = sm.atan2(v, sm.sqrt(u * u + w * w))
    alpha_t = sm.atan2(sm.sqrt(v * v + w * w), u)
    return speed, alpha, beta, alpha_t


def dynamic_pressure(rho_kgpm3, speed_mps):
    return 0.5 * rho_kgpm3 * speed_mps * speed_mps


def mach(speed_mps, sound_speed_mps):
    return speed_mps / sound_speed_mps


def v_air_b(T_i2b, T_ned2i, v_rel_i_mps, v_wind_ned_mps):
    """Air-relative velocity in body axes from the Earth-relative velocity (inertial axes) and
    the wind (NED): T_i2b (v_rel − T_ned2i v_wind)."""
    return sm.mtimes(T_i2b, v_rel_i_mps - sm.mtimes(T_ned2i, v_wind_ned_mps))


def force_b(rho_kgpm3, v_air_b_mps, s_ref_m2, cd, cl=0.0, cy=0.0):
    """Aerodynamic force in body axes: q S (−C_D û + C_L ℓ̂ + C_Y ŷ_b).

    Drag is along −û (û = air-relative velocity direction), lift ⊥ û in the body x–z plane,
    positive up (ℓ̂ = [sin α, 0, −cos α]), side force along body y.  The drag is written
    ½ρ S C_D |V| V, which is C¹ at zero airspeed (a dropped body starts at rest)."""
    speed, alpha, _, _ = air_angles(v_air_b_mps)
    half_rho_s = 0.5 * rho_kgpm3 * s_ref_m2
    qs = half_rho_s * speed * speed
    lift_dir = sm.vec(sm.sin(alpha), 0.0 * alpha, -sm.cos(alpha))
    side_dir = sm.vec(0.0 * alpha, 1.0 + 0.0 * alpha, 0.0 * alpha)
    return -half_rho_s * cd * speed * v_air_b_mps + qs * (cl * lift_dir + cy * side_dir)


def moment_ref_b(qbar_pa, s_ref_m2, b_ref_m, c_ref_m, cl_roll=0.0, cm=0.0, cn=0.0):
    """Aerodynamic moment about the moment reference centre, body axes (q S [b C_l, c C_m, b C_n])."""
    return qbar_pa * s_ref_m2 * sm.vec(b_ref_m * cl_roll, c_ref_m * cm, b_ref_m * cn)


def transfer_moment(m_ref_b, f_b, r_cm_wrt_ref_b):
    """Moment about the centre of mass: M_cm = M_ref + (r_ref − r_cm) × F = M_ref − d × F,
    d = position of the c.m. relative to the moment reference centre (body axes)."""
    return m_ref_b - sm.cross(r_cm_wrt_ref_b, f_b)


_EPS_CROSSFLOW_MPS = 1e-9   # regularises the crossflow direction at α_T = 0 (effect < 1e-18 N)


class MachAlphaAero:
    """Launch-vehicle body-axis aerodynamics: C_A, C_N, C_m tables in (Mach, α_T in deg).

    Axial force −q S C_A along x_b; normal force −q S C_N along the crossflow direction
    ĉ = (0, v, w)/√(v² + w²) (in the plane of x_b and the air-relative velocity, so it acts in any
    roll orientation of an axisymmetric body); pitching moment q S c C_m about the MRC around
    ĉ × x̂_b (positive nose toward the wind).  Tables are :class:`Table` objects (``'bspline'`` for
    C² derivatives, ``'linear'`` to reproduce a table exactly)."""

    def __init__(self, mach_bp, alpha_t_bp_deg, ca, cn, cm, s_ref_m2, c_ref_m, method="bspline"):
        bp = [mach_bp, alpha_t_bp_deg]
        self.ca = Table("CA", bp, ca, method)
        self.cn = Table("CN", bp, cn, method)
        self.cm = Table("Cm", bp, cm, method)
        self.s_ref_m2, self.c_ref_m = s_ref_m2, c_ref_m

    def loads(self, rho_kgpm3, sound_speed_mps, v_air_b_mps):
        """(F_b, M_ref_b, q̄, Mach, α_T in rad) at the moment reference centre."""
        speed, _, _, alpha_t = air_angles(v_air_b_mps)
        m = mach(speed, sound_speed_mps)
        a_deg = alpha_t * (180.0 / np.pi)
        qs = dynamic_pressure(rho_kgpm3, speed) * self.s_ref_m2
        v, w = v_air_b_mps[1], v_air_b_mps[2]
        cross = sm.sqrt(v * v + w * w + _EPS_CROSSFLOW_MPS ** 2)
        c_hat = sm.vec(0.0 * v, v / cross, w / cross)
        x_hat = sm.vec(1.0 + 0.0 * v, 0.0 * v, 0.0 * v)
        f_b = -qs * self.ca(m, a_deg) * x_hat - qs * self.cn(m, a_deg) * c_hat
        m_b = qs * self.c_ref_m * self.cm(m, a_deg) * sm.cross(c_hat, x_hat)
        return f_b, m_b, qs / self.s_ref_m2, m, alpha_t
