"""Betts' Delta III environment (Betts 2010, Example 6.15) assembled from the Earth truth models.

Exponential atmosphere (:func:`symascent.truth.earth.atmosphere.exponential`), constant-C_D drag in
Earth-rotating air (:func:`symascent.truth.earth.aero.force_b` with zero lift and side force; the
rotation vector of :func:`symascent.truth.earth.geodesy.omega_e_i`), point-mass gravity
(:func:`symascent.truth.earth.gravity.point_mass`) — no second copy of any of them here.  Pure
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
from symascent.truth.earth import aero, atmosphere, geodesy
from symascent.truth.earth import gravity as point_gravity


def density(r_i, r_e, rho0, h_scale):
    """Exponential atmosphere ρ₀ exp(−h/H) at the altitude h = |r| − R_e above the round Earth."""
    return atmosphere.exponential(sm.norm(r_i) - r_e, rho0, h_scale).density_kgpm3


def air_relative_velocity(r_i, v_i, omega_e):
    """v_r = v − ω_e ẑ × r (the atmosphere rotates rigidly with the Earth about inertial z)."""
    return v_i - sm.cross(geodesy.omega_e_i(geodesy.EarthShape(f=0.0, omega_radps=omega_e)), r_i)


def drag_force(r_i, v_i, *, r_e, rho0, h_scale, cd_s, omega_e):
    """D = −½ (C_D S) ρ |v_r| v_r.  ``cd_s`` is the product C_D·S (the aerodynamic force model with the
    reference area folded into the coefficient and no lift; with no lift the force is along −v_r in
    any frame).

    |v_r| v_r is C¹ at v_r = 0, but the derivative of a CasADi ``norm_2`` is not defined there; the
    Radau collocation of :mod:`symascent.design.multiphase` never evaluates the dynamics at a phase's
    initial point (where the vehicle is at rest on the pad), so the exact expression is kept."""
    vr = air_relative_velocity(r_i, v_i, omega_e)
    return aero.force_b(density(r_i, r_e, rho0, h_scale), vr, 1.0, cd_s)


def gravity(r_i, mu):
    """Point-mass gravity −μ r/|r|³."""
    return point_gravity.point_mass(r_i, mu)


def rocket_rates(r_i, v_i, m, u_hat, *, thrust, mdot, mu, r_e, rho0, h_scale, cd_s, omega_e):
    """(ṙ, v̇, ṁ) of a point-mass rocket with constant thrust along the unit vector ``u_hat``."""
    d = drag_force(r_i, v_i, r_e=r_e, rho0=rho0, h_scale=h_scale, cd_s=cd_s, omega_e=omega_e)
    vdot = gravity(r_i, mu) + (thrust * u_hat + d) / m
    return v_i, vdot, -mdot + 0.0 * m
