"""Truth models of Rose (2012) §3.1 as pure functions (numpy or CasADi through ``smath``).

Frames: ``_i`` inertial (planet-centred, aligned with the planet-fixed frame at lift-off),
``_b`` body (x out of the nose along the thrust), ``_s`` IMU sensor axes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symascent.math import quaternion as qt
from symascent.math import smath as sm


@dataclass(frozen=True)
class PlantParams:
    mu_m3ps2: float
    thrust_n: float              # vacuum thrust T_vac
    mdot_kgps: float             # mass flow β = T/(Isp g0), Eq. (3.13)
    wet_mass_kg: float
    dry_mass_kg: float
    inertia_wet_kgm2: np.ndarray  # principal inertia at wet mass
    inertia_dry_kgm2: np.ndarray  # principal inertia at dry mass
    slosh_freq_radps: float       # ω_od
    j2: float                     # zonal harmonic of the planet's gravity (used by gravity = "j2" only)
    radius_m: float               # its reference radius


def plant_params(sc) -> PlantParams:
    v = sc.vehicle
    return PlantParams(sc.planet.mu_m3ps2, v.thrust_n, v.thrust_n / (v.isp_s * v.g0_mps2),
                       v.wet_mass_kg, v.dry_mass_kg, np.array(v.inertia_wet_kgm2),
                       np.array(v.inertia_dry_kgm2), sc.errors.slosh.frequency_radps,
                       float(sc.planet.j2), float(sc.planet.radius_m))


# -- small matrices of §3.1.4 ---------------------------------------------------------------------



# -- environment (§3.1.2) -------------------------------------------------------------------------

def gravity(r_i, mu):
    """Point-mass gravity, Eq. (3.8)."""
    rn = sm.norm(r_i)
    return -mu / rn ** 3 * r_i


def slosh(t, c1, c2, w):
    """Sinusoidal disturbance, Eqs. (3.10)/(3.11): c1 sin(ωt) + c2 cos(ωt)."""
    return c1 * sm.sin(w * t) + c2 * sm.cos(w * t)


# -- vehicle (§3.1.1) -----------------------------------------------------------------------------

def inertia(m, pp: PlantParams):
    """Principal inertia (diagonal) as a linear function of wet mass (documented choice)."""
    f = (m - pp.dry_mass_kg) / (pp.wet_mass_kg - pp.dry_mass_kg)
    return pp.inertia_dry_kgm2 + f * (pp.inertia_wet_kgm2 - pp.inertia_dry_kgm2)


def rigid_body_rates(r_i, v_i, q_ib, omega_b, m, f_b, m_b, a_dist_b, alpha_dist_b, pp: PlantParams, g_i=None):
    """Derivatives of (r, v, q, ω, m), Eqs. (3.1)–(3.4), (3.7), (3.9).

    f_b: applied thrust force, m_b: applied ACS moment, a_dist_b / alpha_dist_b: disturbances; g_i: the
    gravitational acceleration of the scenario's model (:func:`symascent.truth.environment.acceleration`),
    default the point mass of Eq. (3.8)."""
    a_ng_b = f_b / m + a_dist_b
    T_i2b = qt.qdcm(q_ib)
    v_dot = (gravity(r_i, pp.mu_m3ps2) if g_i is None else g_i) + sm.mtimes(sm.T(T_i2b), a_ng_b)
    J = inertia(m, pp)
    Jw = J * omega_b
    w_dot = (m_b - sm.cross(omega_b, Jw)) / J + alpha_dist_b
    return v_i, v_dot, qt.qrate(q_ib, omega_b), w_dot, -pp.mdot_kgps + 0 * m, a_ng_b


# -- actuators (§3.1.3) ---------------------------------------------------------------------------

def thrust_force(sf, ma, bias, noise, pp: PlantParams):
    """Applied thrust, Eq. (3.19): (I − [ε×]) {(I + [s\\]) T_vac b1 + b + w}."""
    nominal = sm.vec(pp.thrust_n * (1 + sf[0]), 0 * sf[1], 0 * sf[2])
    f = nominal + bias + noise
    return f - sm.cross(ma, f)


def acs_moment(m_cmd_b, sf, ma, bias, noise):
    """Applied ACS moment, Eq. (3.22): (I − [ε×]) {(I + [s\\]) m_com + b + w}."""
    m = (1 + sf) * m_cmd_b + bias + noise
    return m - sm.cross(ma, m)


# -- IMU (§3.1.4) ---------------------------------------------------------------------------------

def imu_measure(x_b, sf, nonortho_g, ortho_e, bias, noise):
    """Accelerometer (3.29) or gyro (3.30) model: (I + [s\\]) {(I − Γ(γ))(I − [ε×]) x + b + η}."""
    y = x_b - sm.cross(ortho_e, x_b)
    y = y - sm.mtimes(sm.nonortho(nonortho_g), y)
    return (1 + sf) * (y + bias + noise)


# -- error parameters (§3.1.5), exact discretisation ---------------------------------------------

def gauss_markov_step(p, w, h, dt, tau):
    """p(t+h) = e^{−h/τ} p + (h/dt) w,  w ~ N(0, σ²(1 − e^{−2dt/τ})) drawn per step of length dt."""
    return sm.exp(-h / tau) * p + (h / dt) * w
