"""Truth models (symascent.plant.models) and flight-software model pieces against independent checks."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from symascent.config import scenario as config
from symascent.fsw import navigation, peg
from symascent.math import quaternion as qt
from symascent.truth import models

RNG = np.random.default_rng(3_1_4)
SC = config.load("baseline")
PP = models.plant_params(SC)
MU = SC.planet.mu_m3ps2


# -- (a) IMU compensation is the first-order inverse of the IMU model ------------------------------

def _imu_params(rng, x_scale):
    return dict(sf=1e-4 * rng.normal(size=3), nonortho_g=1e-4 * rng.normal(size=6),
                ortho_e=1e-4 * rng.normal(size=3), bias=1e-4 * x_scale * rng.normal(size=3))


def _residual(x, p, k):
    pk = {n: k * v for n, v in p.items()}
    y = models.imu_measure(x, pk["sf"], pk["nonortho_g"], pk["ortho_e"], pk["bias"], np.zeros(3))
    xc = navigation.compensate(y, pk["sf"], pk["nonortho_g"], pk["ortho_e"], pk["bias"])
    return np.linalg.norm(xc - x)


@pytest.mark.parametrize("seed", range(5))
def test_imu_compensation_inverts_to_first_order(seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=3) * [5.0, 0.3, 0.3]       # e.g. a thrust acceleration, m/s²
    p = _imu_params(rng, np.linalg.norm(x))
    r = [_residual(x, p, k) for k in (8.0, 4.0, 2.0, 1.0)]
    ratios = np.array(r[:-1]) / np.array(r[1:])
    np.testing.assert_allclose(ratios, 4.0, rtol=2e-3)
    # O(|p|²)|x| with a modest constant
    pn = max(np.abs(v).max() for v in p.values())
    assert r[-1] < 10 * pn ** 2 * np.linalg.norm(x)


def test_imu_model_is_first_order_perturbation():
    """The uncompensated measurement differs from x at first order (so the test above is not vacuous),
    and the model matches the linearised form (I + [s\\] − Γ − [ε×]) x + b."""
    x = np.array([4.0, -0.5, 0.2])
    p = _imu_params(np.random.default_rng(7), np.linalg.norm(x))
    y = models.imu_measure(x, p["sf"], p["nonortho_g"], p["ortho_e"], p["bias"], np.zeros(3))
    G = np.array(models.sm.nonortho(p["nonortho_g"]))
    lin = x + p["sf"] * x - G @ x - np.cross(p["ortho_e"], x) + p["bias"]
    assert np.linalg.norm(y - x) > 1e-4
    # remainder is second order: ~|p| times the first-order part (|p| ~ 1e-4)
    assert np.linalg.norm(y - lin) < 1e-3 * np.linalg.norm(y - x)


# -- (b) conservation laws of the rigid-body equations ---------------------------------------------

def _rk4_rigid(state, dt, n, pp):
    """RK4 on (r, v, q, ω, m) with zero thrust, ACS moment and disturbances."""
    z3 = np.zeros(3)

    def f(s):
        r, v, q, w, m = s[0:3], s[3:6], s[6:10], s[10:13], s[13]
        rd, vd, qd, wd, md, _ = models.rigid_body_rates(r, v, q, w, m, z3, z3, z3, z3, pp)
        return np.concatenate([rd, vd, qd, wd, [md]])

    s = np.array(state, float)
    out = [s]
    for _ in range(n):
        k1 = f(s)
        k2 = f(s + 0.5 * dt * k1)
        k3 = f(s + 0.5 * dt * k2)
        k4 = f(s + dt * k3)
        s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(s)
    return np.array(out)


def test_orbit_energy_and_angular_momentum_conserved():
    r0 = np.array([1753e3, 0.0, 0.0])
    v0 = np.array([0.0, 1650.0 * np.cos(0.3), 1650.0 * np.sin(0.3)])   # horizontal, inclined plane
    q0 = np.array([0.0, 0.0, 0.0, 1.0])
    # zero thrust with the nominal flow would drive the mass through zero in 2000 s; the translational
    # equations do not depend on m when f_b = 0, so hold it.
    pp = dataclasses.replace(PP, mdot_kgps=0.0)
    hist = _rk4_rigid(np.concatenate([r0, v0, q0, np.zeros(3), [PP.wet_mass_kg]]), 1.0, 2000, pp)
    r, v = hist[:, 0:3], hist[:, 3:6]
    E = 0.5 * np.sum(v * v, axis=1) - MU / np.linalg.norm(r, axis=1)
    h = np.cross(r, v)
    assert np.max(np.abs(E / E[0] - 1)) < 1e-9
    assert np.max(np.linalg.norm(h - h[0], axis=1)) / np.linalg.norm(h[0]) < 1e-9
    # it is a genuinely elliptic arc (radius changes by > 20 km over the 2000 s)
    rn = np.linalg.norm(r, axis=1)
    assert rn.max() - rn.min() > 20e3
    assert E[0] < 0


def test_torque_free_rotation_conserves_energy_and_momentum():
    pp = dataclasses.replace(PP, inertia_dry_kgm2=PP.inertia_wet_kgm2)
    m = 4500.0
    Jd = np.asarray(models.inertia(m, pp))
    w0 = np.array([0.1, 0.05, -0.02])
    q0 = np.array(qt.qexp(np.array([0.3, -0.2, 0.5])))
    r0 = np.array([1753e3, 0.0, 0.0])
    v0 = np.array([0.0, 1650.0, 0.0])
    dt, n = 0.02, 5000                                 # 100 s, several nutation periods
    hist = _rk4_rigid(np.concatenate([r0, v0, q0, w0, [m]]), dt, n, pp)
    q, w = hist[:, 6:10], hist[:, 10:13]
    Ek = 0.5 * np.sum(Jd * w * w, axis=1)
    Hb = Jd * w
    Hn = np.linalg.norm(Hb, axis=1)
    assert np.max(np.abs(Ek / Ek[0] - 1)) < 1e-9
    assert np.max(np.abs(Hn / Hn[0] - 1)) < 1e-9
    # the inertial angular momentum vector T(q)ᵀ J ω is constant (checks the q̇ convention too)
    Hi = np.array([qt.qdcm(q[k] / np.linalg.norm(q[k])).T @ Hb[k] for k in range(0, n + 1, 50)])
    assert np.max(np.linalg.norm(Hi - Hi[0], axis=1)) / Hn[0] < 1e-9
    # the body rate really changes (not a trivial principal-axis spin)
    assert np.max(np.linalg.norm(w - w0, axis=1)) > 0.01


def test_inertia_interpolates_wet_to_dry():
    np.testing.assert_allclose(models.inertia(PP.wet_mass_kg, PP), PP.inertia_wet_kgm2)
    np.testing.assert_allclose(models.inertia(PP.dry_mass_kg, PP), PP.inertia_dry_kgm2)


def test_mass_flow():
    v = SC.vehicle
    assert PP.mdot_kgps == pytest.approx(v.thrust_n / (v.isp_s * v.g0_mps2), rel=1e-15)


# -- (c) PEG thrust integrals -----------------------------------------------------------------------

def _quad_integrals(L, tau, ve):
    T = tau * (1 - np.exp(-L / ve))
    a = lambda s: ve / (tau - s)
    kw = dict(epsabs=0.0, epsrel=1e-13, limit=200)
    integral = lambda g: quad(g, 0.0, T, **kw)[0]
    return T, dict(L=integral(a), J=integral(lambda s: a(s) * s), H=integral(lambda s: a(s) * s * s),
                   S=integral(lambda s: (T - s) * a(s)), Q=integral(lambda s: (T - s) * s * a(s)),
                   P=integral(lambda s: (T - s) * s * s * a(s)))


VE = SC.vehicle.isp_s * SC.vehicle.g0_mps2
TAU0 = VE * SC.vehicle.wet_mass_kg / SC.vehicle.thrust_n


@pytest.mark.parametrize("L,tau,ve", [
    (1900.0, TAU0, VE),            # PEG engagement-sized burn
    (1000.0, 0.8 * TAU0, VE),
    (300.0, 450.0, VE),
    (100.0, 430.0, VE),            # ~13 s to go
    (2500.0, 1000.0, 3000.0),
    (50.0, 60.0, 400.0),
])
def test_thrust_integrals_against_quadrature(L, tau, ve):
    T, J, S, Q, P, H = peg.thrust_integrals(L, tau, ve)
    T_ref, ref = _quad_integrals(L, tau, ve)
    assert ref["L"] == pytest.approx(L, rel=1e-12)    # T is the burn time of the Δv L
    got = dict(L=L, J=J, H=H, S=S, Q=Q, P=P)
    for k in ref:
        assert got[k] == pytest.approx(ref[k], rel=1e-9), k


@pytest.mark.xfail(strict=True, reason=(
    "closed forms cancel catastrophically for small L/ve: at L=30 m/s (t_go ≈ 4 s, fine count), "
    "tau≈422 s, ve=3138 m/s the relative errors against quadrature are H 1.7e-10, Q 3.4e-10, "
    "P 7.2e-8 (P 3e-6 at L=10, 5e-4 at L=3)"))
def test_thrust_integrals_late_burn_precision():
    L, tau, ve = 30.0, 3444.0 * VE / SC.vehicle.thrust_n, VE
    T, J, S, Q, P, H = peg.thrust_integrals(L, tau, ve)
    _, ref = _quad_integrals(L, tau, ve)
    got = dict(L=L, J=J, H=H, S=S, Q=Q, P=P)
    for k in ref:
        assert got[k] == pytest.approx(ref[k], rel=1e-9), k


def test_thrust_integral_identities():
    L, tau, ve = 1500.0, 700.0, VE
    T, J, S, Q, P, H = peg.thrust_integrals(L, tau, ve)
    assert S == pytest.approx(L * T - J, rel=1e-12)
    assert Q == pytest.approx(J * T - H, rel=1e-12)
    Qp = Q - S * J / L
    assert Qp < 0                                     # Q' = −∫ a (s − K)² ds < 0


# -- (d) Kepler propagation -------------------------------------------------------------------------

def _two_body(r0, v0, t):
    def f(_, y):
        r = y[:3]
        return np.concatenate([y[3:], -MU * r / np.linalg.norm(r) ** 3])
    sol = solve_ivp(f, (0.0, t), np.concatenate([r0, v0]), method="DOP853", rtol=1e-12, atol=1e-9)
    return sol.y[:3, -1], sol.y[3:, -1]


@pytest.mark.parametrize("r_alt,v,fpa_deg,dt", [
    (10e3, 1600.0, 5.0, 300.0),      # suborbital, climbing
    (15e3, 1686.0, 0.0, 300.0),      # near the insertion state
    (2e3, 1200.0, 20.0, 300.0),      # steep suborbital arc
    (15e3, 1686.0, 0.0, -120.0),     # backward
])
@pytest.mark.parametrize("iters", [8, 12])
def test_kepler_against_numerical_integration(r_alt, v, fpa_deg, dt, iters):
    R = SC.planet.radius_m + r_alt
    g = np.radians(fpa_deg)
    lat, az = np.radians(26.0), np.radians(293.0)
    up = np.array([np.cos(lat), 0.0, np.sin(lat)])
    north = np.array([-np.sin(lat), 0.0, np.cos(lat)])
    east = np.cross(up, north) * -1.0
    hor = np.cos(az) * north + np.sin(az) * east
    r0 = R * up
    v0 = v * (np.sin(g) * up + np.cos(g) * hor)
    r1, v1 = peg.kepler(r0, v0, dt, MU, iters)
    r_ref, v_ref = _two_body(r0, v0, dt)
    assert np.linalg.norm(np.asarray(r1) - r_ref) < 1e-3
    assert np.linalg.norm(np.asarray(v1) - v_ref) < 1e-5


# -- (e) Gauss-Markov step --------------------------------------------------------------------------

def test_gauss_markov_step_deterministic_part():
    p = RNG.normal(size=3)
    for h, dt, tau in [(0.1, 0.1, 10.0), (0.03, 0.1, 10.0), (0.1, 0.1, 1e8), (1.0, 1.0, 0.5)]:
        np.testing.assert_allclose(models.gauss_markov_step(p, np.zeros(3), h, dt, tau),
                                   np.exp(-h / tau) * p, rtol=1e-15)


def test_gauss_markov_stationary_variance():
    """A full step with w ~ N(0, σ²(1−e^{−2dt/τ})) keeps the variance σ² (exact discretisation)."""
    sigma, dt, tau = 2.0, 0.1, 0.7
    rng = np.random.default_rng(1)
    p = sigma * rng.normal(size=200_000)
    w = sigma * np.sqrt(1 - np.exp(-2 * dt / tau)) * rng.normal(size=p.size)
    p1 = models.gauss_markov_step(p, w, dt, dt, tau)
    assert np.var(p1) == pytest.approx(sigma ** 2, rel=0.01)
    assert np.corrcoef(p, p1)[0, 1] == pytest.approx(np.exp(-dt / tau), abs=0.005)
