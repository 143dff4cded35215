"""Exponential atmosphere, constant-C_D drag in Earth-rotating air, point-mass gravity.

The Earth environment of Betts' Delta III benchmark (Betts 2010, Example 6.15), written as pure
functions that evaluate on numpy arrays and CasADi symbols alike (all arithmetic through
:mod:`symascent.math.smath`).  Any consistent unit system may be used (SI or nondimensional): every
constant is an argument.

    ρ(h) = ρ₀ exp(−h / H),   h = |r| − R_e
    v_r  = v − ω_e × r        (velocity relative to the air, which co-rotates with the Earth)
    D    = −½ C_D S ρ |v_r| v_r
    g    = −μ r / |r|³
"""
from __future__ import annotations

from symascent.math import smath as sm


def density(r_i, r_e, rho0, h_scale):
    """Exponential atmosphere: ρ₀ exp(−(|r| − R_e)/H)."""
    return rho0 * sm.exp(-(sm.norm(r_i) - r_e) / h_scale)


def air_relative_velocity(r_i, v_i, omega_e):
    """v_r = v − ω_e ẑ × r (the atmosphere rotates rigidly with the Earth about inertial z)."""
    w = sm.vec(0.0 * omega_e, 0.0 * omega_e, omega_e)
    return v_i - sm.cross(w, r_i)


def drag_force(r_i, v_i, *, r_e, rho0, h_scale, cd_s, omega_e):
    """D = −½ (C_D S) ρ |v_r| v_r.  ``cd_s`` is the product C_D·S.

    |v_r| v_r is C¹ at v_r = 0, but the derivative of a CasADi ``norm_2`` is not defined there; the
    Radau collocation of :mod:`symascent.design.multiphase` never evaluates the dynamics at a phase's
    initial point (where the vehicle is at rest on the pad), so the exact expression is kept."""
    vr = air_relative_velocity(r_i, v_i, omega_e)
    rho = density(r_i, r_e, rho0, h_scale)
    return -0.5 * cd_s * rho * sm.norm(vr) * vr


def gravity(r_i, mu):
    """Point-mass gravity −μ r/|r|³."""
    rn = sm.norm(r_i)
    return -mu / rn ** 3 * r_i


def rocket_rates(r_i, v_i, m, u_hat, *, thrust, mdot, mu, r_e, rho0, h_scale, cd_s, omega_e):
    """(ṙ, v̇, ṁ) of a point-mass rocket with constant thrust along the unit vector ``u_hat``."""
    d = drag_force(r_i, v_i, r_e=r_e, rho0=rho0, h_scale=h_scale, cd_s=cd_s, omega_e=omega_e)
    vdot = gravity(r_i, mu) + (thrust * u_hat + d) / m
    return v_i, vdot, -mdot + 0.0 * m
