"""Atmospheric 6-DOF equations of motion (pure functions through ``smath``; no CasADi here).

State x (14): r_i (m), v_i (m/s) in the Earth-centred inertial frame; q_ib (inertial→body, the
[v, s] convention of docs/conventions.md §2); ω_b = ω_ib^b (rad/s); m (kg).

    ṙ = v,   v̇ = g(r) + T_b2i F_b / m,   q̇ = −½ [ω; 0] ⊗ q,   ω̇ = J⁻¹ (M_cm − ω × J ω),   ṁ = −ṁ_prop

The environment (Earth shape and rotation, gravity, atmosphere, wind) is an :class:`Environment`;
the vehicle supplies the loads through ``loads(ctx) -> (F_b, M_cm_b, mdot)`` and
``inertia_b(ctx)`` where ``ctx`` is an :class:`AirContext` (air data and state at the current
instant).  The quaternion is renormalised after every RK4 step, as the lunar truth does.  The
CasADi step Functions are built in :mod:`sixdof`.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from symascent.math import quaternion as qt
from symascent.math import smath as sm
from symascent.truth.earth import aero, atmosphere, geodesy, gravity

NX = 14
MASS = 13            # index of the mass in the state
_MU, _J2, _A = gravity.MU_WGS84_M3PS2, gravity.J2_WGS84, gravity.A_WGS84_M   # (the field `gravity` hides the module)

@dataclass(frozen=True)
class Environment:
    earth: geodesy.EarthShape = geodesy.WGS84
    gravity: str = "j2"                  # "j2" | "point" (= NESC "1/R²")
    atmosphere: str = "us76"             # "us76" | "exponential" | "none"
    wind_ned: Callable | None = None     # alt_m -> v_wind_ned (m/s); None: still air
    mu_m3ps2: float = _MU
    j2_coef: float = _J2
    j2_radius_m: float = _A              # reference radius of the J2 term

    def gravity_i(self, r_i):
        if self.gravity == "j2":
            return gravity.j2(r_i, self.mu_m3ps2, self.j2_coef, self.j2_radius_m)
        if self.gravity == "point":
            return gravity.point_mass(r_i, self.mu_m3ps2)
        raise ValueError(f"unknown gravity model {self.gravity!r}")

    def air(self, alt_m):
        if self.atmosphere == "us76":
            return atmosphere.us76(alt_m)
        if self.atmosphere == "exponential":
            return atmosphere.exponential(alt_m)
        if self.atmosphere == "none":
            z = 0.0 * alt_m
            return atmosphere.AirState(z + 1.0, z, z, z + 1.0)
        raise ValueError(f"unknown atmosphere {self.atmosphere!r}")


@dataclass
class AirContext:
    t_s: object
    r_i: object
    v_i: object
    q_ib: object
    omega_b: object
    m_kg: object
    lat_rad: object
    lon_rad: object
    alt_m: object
    v_ned_mps: object
    air: atmosphere.AirState
    v_air_b_mps: object
    T_i2b: object


def unpack(x):
    return x[0:3], x[3:6], x[6:10], x[10:13], x[13]


def context(x, t, env: Environment) -> AirContext:
    """Navigation quantities, air data and air-relative velocity of a state."""
    r_i, v_i, q_ib, w_b, m = unpack(x)
    earth = env.earth
    T_i2e = geodesy.T_i2e(t, earth)
    lat, lon, alt = geodesy.geodetic_from_ecef(sm.mtimes(T_i2e, r_i), earth)
    T_e2ned = geodesy.T_e2ned(lat, lon)
    T_ned2i = sm.T(sm.mtimes(T_e2ned, T_i2e))
    v_rel_i = v_i - sm.cross(geodesy.omega_e_i(earth), r_i)
    v_ned = sm.mtimes(sm.T(T_ned2i), v_rel_i)
    T_i2b = qt.qdcm(q_ib)
    wind = env.wind_ned(alt) if env.wind_ned is not None else sm.vec(0.0, 0.0, 0.0)
    v_air_b = aero.v_air_b(T_i2b, T_ned2i, v_rel_i, wind)
    return AirContext(t, r_i, v_i, q_ib, w_b, m, lat, lon, alt, v_ned, env.air(alt), v_air_b,
                      T_i2b)


def rates(x, t, env: Environment, vehicle):
    """ẋ of the 6-DOF state; ``vehicle`` provides ``loads(ctx)`` and ``inertia_b(ctx)`` (3×3)."""
    ctx = context(x, t, env)
    f_b, m_cm_b, mdot = vehicle.loads(ctx)
    J = vehicle.inertia_b(ctx)
    w = ctx.omega_b
    v_dot = env.gravity_i(ctx.r_i) + sm.mtimes(sm.T(ctx.T_i2b), f_b) / ctx.m_kg
    w_dot = sm.mtimes(_inv3(J), m_cm_b - sm.cross(w, sm.mtimes(J, w)))
    return sm.vec(ctx.v_i, v_dot, qt.qrate(ctx.q_ib, w), w_dot, -mdot + 0.0 * ctx.m_kg)


def _inv3(J):
    """Inverse of a 3×3 matrix by its adjugate (sm arithmetic: numpy and CasADi alike)."""
    a, b, c = J[0, 0], J[0, 1], J[0, 2]
    d, e, f = J[1, 0], J[1, 1], J[1, 2]
    g, h, i = J[2, 0], J[2, 1], J[2, 2]
    co = [[e * i - f * h, c * h - b * i, b * f - c * e],
          [f * g - d * i, a * i - c * g, c * d - a * f],
          [d * h - e * g, b * g - a * h, a * e - b * d]]
    det = a * co[0][0] + b * co[1][0] + c * co[2][0]
    return sm.mat([[x / det for x in row] for row in co])


def rk4_step(x, t, h, env, vehicle):
    """One RK4 step with quaternion renormalisation."""
    xn = sm.rk4(lambda xx, tt: rates(xx, tt, env, vehicle), x, t, h)
    return sm.vec(xn[0:6], qt.qnormalize(xn[6:10]), xn[10:14])


def T_ned2b_euler(yaw_rad, pitch_rad, roll_rad):
    """3-2-1 Euler angles: T_ned2b = R1(φ) R2(θ) R3(ψ) (passive rotations)."""
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    R3 = np.array([[cy, sy, 0], [-sy, cy, 0], [0, 0, 1.0]])
    R2 = np.array([[cp, 0, -sp], [0, 1.0, 0], [sp, 0, cp]])
    R1 = np.array([[1.0, 0, 0], [0, cr, sr], [0, -sr, cr]])
    return R1 @ R2 @ R3


def initial_state(lat_rad, lon_rad, alt_m, v_ned_mps, euler_ypr_rad, omega_b_radps, mass_kg,
                  earth: geodesy.EarthShape):
    """State at t = 0 from geodetic position, Earth-relative NED velocity, 3-2-1 Euler angles of
    the body w.r.t. local NED, body rates ω_ib^b and mass (numpy)."""
    r_i, v_i = geodesy.inertial_from_ned(lat_rad, lon_rad, alt_m, np.asarray(v_ned_mps, float),
                                         0.0, earth)
    T_i2ned = geodesy.T_e2ned(lat_rad, lon_rad) @ geodesy.T_i2e(0.0, earth)
    T_i2b = T_ned2b_euler(*euler_ypr_rad) @ T_i2ned
    q = sm.dense(qt.dcm_to_q(T_i2b))
    return np.concatenate([r_i, v_i, q, np.asarray(omega_b_radps, float), [mass_kg]])
