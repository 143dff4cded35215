"""CasADi Jacobians of the Earth environment models equal central differences (test oracle only).

Metric: ‖J_AD − J_CD‖_max / ‖J_AD‖_max ≤ 1e-6 per Jacobian (norm-wise relative, so that entries
that are zero by symmetry do not make the relative error meaningless), at random states inside
the tables and away from layer boundaries and table breakpoints.  Steps are chosen for each
model so that truncation (∝ δ²) and round-off (∝ ε/δ) are both far below 1e-6.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from symascent.truth.earth import aero, atmosphere, dml, geodesy, gravity, nesc, sixdof, winds

RNG = np.random.default_rng(11)
TOL = 1e-6
WORST = {}


def _check(name, build, x0, delta):
    x = ca.SX.sym("x", len(x0))
    y = build(x)
    f = ca.Function("f", [x], [y, ca.jacobian(y, x)])
    _, J = f(x0)
    J = np.asarray(J)
    Jfd = np.zeros_like(J)
    for k in range(len(x0)):
        e = np.zeros(len(x0))
        e[k] = delta[k] if np.ndim(delta) else delta
        yp = np.asarray(f(x0 + e)[0]).ravel()
        ym = np.asarray(f(x0 - e)[0]).ravel()
        Jfd[:, k] = (yp - ym) / (2 * e[k])
    scale = np.max(np.abs(J))
    # a Jacobian that is exactly zero (e.g. T in an isothermal layer): compare absolutely
    err = np.max(np.abs(J - Jfd)) / scale if scale > 0 else np.max(np.abs(Jfd))
    WORST[name] = max(WORST.get(name, 0.0), err)
    assert err <= TOL, (name, x0, err)
    return err


def _away_from_boundaries(h_geo):
    return min(abs(h_geo - hb) for hb, _, _ in atmosphere.LAYERS) > 50.0


@pytest.mark.parametrize("k", range(8))
def test_atmosphere_us76(k):
    while True:
        z = RNG.uniform(-1000.0, 120000.0)
        if _away_from_boundaries(atmosphere.geopotential_m(z)):
            break

    def build(x):
        a = atmosphere.us76(x[0])
        return ca.vertcat(a.temperature_k, a.pressure_pa, a.density_kgpm3, a.sound_speed_mps)
    # relative error per output row (p and ρ span many decades over the profile)
    for row in range(4):
        _check(f"us76[{row}]", lambda x, r=row: build(x)[r], np.array([z]), 0.5)


def test_atmosphere_exponential():
    _check("exponential", lambda x: atmosphere.exponential(x[0]).density_kgpm3,
           np.array([RNG.uniform(0, 80000.0)]), 0.5)


@pytest.mark.parametrize("k", range(4))
def test_gravity(k):
    r = geodesy.ecef_from_geodetic(RNG.uniform(-1.4, 1.4), RNG.uniform(-3, 3),
                                   RNG.uniform(0, 4e5), geodesy.WGS84)
    _check("gravity.j2", gravity.j2, r, 10.0)
    _check("gravity.point", gravity.point_mass, r, 10.0)


@pytest.mark.parametrize("k", range(4))
def test_geodesy(k):
    r = geodesy.ecef_from_geodetic(RNG.uniform(-1.4, 1.4), RNG.uniform(-3, 3),
                                   RNG.uniform(-1e3, 4e5), geodesy.WGS84)

    def build(x):
        return ca.vertcat(*geodesy.geodetic_from_ecef(x, geodesy.WGS84))
    _check("geodetic_from_ecef", build, r, 1.0)
    v = RNG.normal(0, 500.0, 3)
    t = RNG.uniform(0, 100.0)

    def nav(x):
        lat, lon, alt, v_ned = geodesy.navigation_outputs(x[0:3], x[3:6], x[6], geodesy.WGS84)
        return ca.vertcat(lat, lon, alt, v_ned)
    _check("navigation_outputs", nav, np.concatenate([r, v, [t]]), np.r_[[1.0] * 3, [1e-3] * 3, 1.0])


@pytest.mark.parametrize("k", range(4))
def test_winds(k):
    h = RNG.uniform(100.0, 9000.0)
    _check("nesc08_shear", lambda x: winds.nesc08_shear_ned(x[0]), np.array([h]), 1.0)
    x0 = np.r_[RNG.normal(0, 3.0), RNG.normal(), RNG.uniform(0.1, 5.0), RNG.uniform(10.0, 100.0)]
    _check("gm_step", lambda x: winds.gm_step(x[0], x[1], x[2], x[3], 2.0), x0, 1e-4)
    x1 = np.r_[RNG.normal(0, 3.0), RNG.normal(), RNG.uniform(10.0, 500.0)]
    _check("gm_step_altitude", lambda x: winds.gm_step_altitude(x[0], x[1], x[2], 2000.0, 3.0),
           x1, 1e-3)


def _twostage_force(method):
    m = dml.load(str(nesc.NESC_DIR / "models" / "twostage_aero.dml"), method)

    def build(x):
        v_b, rho = x[0:3], x[3]
        _, alpha, beta, _ = aero.air_angles(v_b)
        c = m.evaluate({"alpha": alpha * 180 / np.pi, "beta": beta * 180 / np.pi})
        f = aero.force_b(rho, v_b, c["sref"], c["totalCoefficientOfDrag"],
                         c["totalCoefficientOfLift"], c["aeroBodyForceCoefficient_Y"])
        mom = aero.moment_ref_b(aero.dynamic_pressure(rho, aero.air_angles(v_b)[0]), c["sref"],
                                c["bspan"], c["cbar"], c["aeroBodyMomentCoefficient_Roll"],
                                c["aeroBodyMomentCoefficient_Pitch"],
                                c["aeroBodyMomentCoefficient_Yaw"])
        return ca.vertcat(f, aero.transfer_moment(mom, f, ca.DM([3.7, 0.0, 0.0])))
    return build


def _random_air_b():
    while True:
        a, b = RNG.uniform(-8.5, 8.5, 2)
        # keep the table inputs (α, β, α_T) ≥ 0.1° from breakpoints: linear tables jump there
        at = np.hypot(a, b)
        if all(min(abs(v - bp) for bp in np.arange(-10, 11, 2)) > 0.1 for v in (a, b, at)):
            break
    speed = RNG.uniform(100.0, 1500.0)
    a, b = np.radians(a), np.radians(b)
    return speed * np.array([np.cos(a) * np.cos(b), np.sin(b), np.sin(a) * np.cos(b)])


@pytest.mark.parametrize("method", ["linear", "bspline"])
@pytest.mark.parametrize("k", range(3))
def test_aero_twostage(method, k):
    x0 = np.r_[_random_air_b(), RNG.uniform(0.01, 1.2)]
    _check(f"aero.{method}", _twostage_force(method), x0, np.r_[[1e-3] * 3, 1e-6])


@pytest.mark.parametrize("cid", ["08", "09"])
def test_sixdof_rates(cid):
    case = nesc.load_cases()[cid]
    env = nesc.environment(case)
    veh = nesc.sphere_from_dml()
    x0 = nesc.initial_state(case, veh, env)
    x0[3:6] += RNG.normal(0, 50.0, 3)
    _check(f"sixdof.rates[{cid}]", lambda x: sixdof.rates(x, 1.3, env, veh), x0,
           np.r_[[1.0] * 3, [1e-3] * 3, [1e-6] * 4, [1e-6] * 3, 1e-4])


def _mach_alpha_model(method):
    mach = np.array([0.0, 0.8, 1.2, 2.0, 4.0])
    al = np.array([0.0, 2.0, 4.0, 8.0, 12.0])
    M, A = np.meshgrid(mach, al, indexing="ij")
    ca_t = 0.3 + 0.2 * np.exp(-((M - 1.1) / 0.4) ** 2) + 0.002 * A
    cn_t = (2.0 + 0.3 * M) * np.radians(A) + 0.5 * np.radians(A) ** 2
    cm_t = -0.5 * cn_t
    return aero.MachAlphaAero(mach, al, ca_t, cn_t, cm_t, 10.0, 3.7, method)


@pytest.mark.parametrize("method", ["linear", "bspline"])
@pytest.mark.parametrize("k", range(3))
def test_aero_mach_alpha_tables(method, k):
    model = _mach_alpha_model(method)
    while True:
        speed = RNG.uniform(50.0, 1200.0)
        a_t = RNG.uniform(0.3, 11.5)
        m = speed / 300.0
        if min(abs(m - b) for b in (0.8, 1.2, 2.0)) > 0.02 and \
                min(abs(a_t - b) for b in (2.0, 4.0, 8.0)) > 0.1:
            break
    phi = RNG.uniform(0, 2 * np.pi)
    at = np.radians(a_t)
    v_b = speed * np.array([np.cos(at), np.sin(at) * np.sin(phi), np.sin(at) * np.cos(phi)])

    def build(x):
        f, mom, *_ = model.loads(x[3], 300.0, x[0:3])
        return ca.vertcat(f, mom)
    _check(f"aero.mach_alpha.{method}", build, np.r_[v_b, RNG.uniform(0.05, 1.2)],
           np.r_[[1e-3] * 3, 1e-6])


def test_report_worst():
    """Prints the worst relative error per model (run with -s to see it)."""
    for k, v in sorted(WORST.items()):
        print(f"AD vs CD {k:24s} {v:.2e}")
