"""The closed-loop truth environment selected by [planet] (symascent/truth/environment.py): gravity models on
floats, numpy and CasADi alike, their AD Jacobians against central differences (≤ 1e-6), the closed loop
flying the selected model (and the lunar default unchanged), and the Gauss–Markov atmosphere dispersions."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from symascent.closedloop import flight
from symascent.closedloop.assembly import ClosedLoop
from symascent.config import geometry
from symascent.config import scenario as config
from symascent.truth import environment as env
from symascent.truth import errors as truth_errors
from symascent.truth import models
from symascent.truth.earth import atmosphere, gravity, winds

RNG = np.random.default_rng(5)
MU_E = 3.986004418e14
J2_SPEC = env.GravitySpec("j2", gravity.J2_WGS84, gravity.A_WGS84_M)


def _jac_error(f_np, x0, delta):
    """‖J_AD − J_CD‖_max / ‖J_AD‖_max of ``f_np`` (written once, evaluated on SX and on floats)."""
    x = ca.SX.sym("x", len(x0))
    y = f_np(x)
    fn = ca.Function("f", [x], [y, ca.jacobian(y, x)])
    J = np.asarray(fn(x0)[1])
    Jfd = np.zeros_like(J)
    for k in range(len(x0)):
        e = np.zeros(len(x0))
        e[k] = delta
        Jfd[:, k] = (np.asarray(fn(x0 + e)[0]).ravel() - np.asarray(fn(x0 - e)[0]).ravel()) / (2 * delta)
    return np.max(np.abs(J - Jfd)) / np.max(np.abs(J))


def _random_position(r_m):
    u = RNG.normal(size=3)
    return r_m * u / np.linalg.norm(u)


@pytest.mark.parametrize("spec", [env.GravitySpec(), env.GravitySpec("inverse_square"), J2_SPEC],
                         ids=lambda s: s.model)
def test_gravity_models_numpy_casadi_and_ad(spec):
    for _ in range(5):
        r = _random_position(6.6e6)
        g = np.asarray(env.acceleration(r, MU_E, spec), float).ravel()
        x = ca.SX.sym("r", 3)
        g_sx = np.asarray(ca.Function("g", [x], [env.acceleration(x, MU_E, spec)])(r)).ravel()
        np.testing.assert_allclose(g_sx, g, rtol=1e-14, atol=0)
        assert _jac_error(lambda y: env.acceleration(y, MU_E, spec), r, 1.0) <= 1e-6


def test_point_mass_is_the_seed_expression_bit_for_bit_and_j2_the_earth_model():
    r = _random_position(1.75e6)
    mu = 4.902777969e12
    assert np.array_equal(env.acceleration(r, mu), models.gravity(r, mu))
    assert np.array_equal(env.acceleration(r, mu, env.GravitySpec("inverse_square")), models.gravity(r, mu))
    r = _random_position(6.5e6)
    np.testing.assert_array_equal(np.asarray(env.acceleration(r, MU_E, J2_SPEC), float),
                                  np.asarray(gravity.j2(r, MU_E), float))
    dj2 = np.asarray(env.acceleration(r, MU_E, J2_SPEC), float).ravel() - models.gravity(r, MU_E)
    assert 1e-4 < np.linalg.norm(dj2) / np.linalg.norm(models.gravity(r, MU_E)) < 3e-3   # the J2 term's order
    with pytest.raises(ValueError, match="gravity model"):
        env.acceleration(r, MU_E, env.GravitySpec("newton"))


def test_gravity_spec_of_the_scenario():
    assert env.gravity_spec(config.load("baseline").planet) == env.GravitySpec("point_mass", 0.0, 1738090.18)
    sc = config.load("baseline", {"planet.gravity": "j2", "planet.j2": 2.03e-4})
    assert env.gravity_spec(sc.planet) == env.GravitySpec("j2", 2.03e-4, 1738090.18)


@pytest.fixture(scope="module")
def baseline_summary():
    cl = ClosedLoop(config.load("baseline"))
    fl = flight.nominal(cl)
    return fl, flight.summary(cl, fl)


def test_the_closed_loop_flies_the_selected_gravity(baseline_summary):
    """inverse_square is the point-mass field: the same flight bit for bit; the Moon's J2 (2.03e-4) changes it,
    and PEG still inserts (the onboard navigation keeps its point-mass model)."""
    fl0, s0 = baseline_summary
    cl = ClosedLoop(config.load("baseline", {"planet.gravity": "inverse_square"}))
    fl = flight.nominal(cl)
    assert np.array_equal(fl.z, fl0.z) and np.array_equal(fl.times, fl0.times)
    cl = ClosedLoop(config.load("baseline", {"planet.gravity": "j2", "planet.j2": 2.03e-4}))
    fl = flight.nominal(cl)
    s = flight.summary(cl, fl)
    assert not np.array_equal(fl.z[-1], fl0.z[-1])
    assert s["insertion"]["altitude_m"] != s0["insertion"]["altitude_m"]
    assert abs(s["insertion_error"]["altitude_m"]) < 100.0 and abs(s["insertion_error"]["speed_mps"]) < 1.0


def test_a_fixed_planet_has_no_rotation_in_the_geometry():
    g0 = geometry.geometry(config.load("baseline"))
    g = geometry.geometry(config.load("baseline", {"planet.rotating": False}))
    assert np.linalg.norm(g0.omega_p_i) > 0 and np.all(g.omega_p_i == 0.0)
    assert np.all(g.v0_i == 0.0) and np.array_equal(g.r0_i, g0.r0_i)


# -- Gauss–Markov atmosphere dispersions ------------------------------------------------------------

P = env.AtmosphereDispersion()


def _step(d, xi, dh):
    return np.asarray(env.dispersion_step(np.asarray(d, float), np.asarray(xi, float), dh, P), float).ravel()


def test_dispersion_step_is_stationary_with_its_sigma():
    """Linear in (d, ξ) with φ = e^{−|Δh|/L} and c = σ √(1 − φ²): the variance φ²σ² + c² stays σ²."""
    sig = np.r_[P.sigma_wind_ned_mps, P.sigma_density_rel]
    corr = np.r_[[P.corr_alt_wind_m] * 3, P.corr_alt_density_m]
    for dh in (-350.0, 10.0, 1200.0):
        phi = _step(np.ones(4), np.zeros(4), dh)
        c = _step(np.zeros(4), np.ones(4), dh)
        np.testing.assert_allclose(phi, np.exp(-abs(dh) / corr), rtol=1e-12)
        np.testing.assert_allclose(phi ** 2 * sig ** 2 + c ** 2, sig ** 2, rtol=1e-12)


def test_dispersion_correlation_composes_over_altitude():
    """Exact discretisation: two noise-free steps Δh₁, Δh₂ equal one step Δh₁ + Δh₂ (no step-size error)."""
    d0 = RNG.normal(size=4)
    two = _step(_step(d0, np.zeros(4), 700.0), np.zeros(4), 1300.0)
    np.testing.assert_allclose(two, _step(d0, np.zeros(4), 2000.0), rtol=1e-13)


def test_dispersion_models_on_casadi_equal_numpy_and_ad():
    d0, xi0 = RNG.normal(size=4), RNG.normal(size=4)
    d, xi, h = ca.SX.sym("d", 4), ca.SX.sym("xi", 4), ca.SX.sym("h")
    f = ca.Function("f", [d, xi, h], [env.dispersion_step(d, xi, h, P)])
    np.testing.assert_allclose(np.asarray(f(d0, xi0, 800.0)).ravel(), _step(d0, xi0, 800.0), rtol=1e-14)
    x0 = np.r_[d0, xi0, 800.0]
    assert _jac_error(lambda x: env.dispersion_step(x[0:4], x[4:8], x[8], P), x0, 1e-3) <= 1e-6
    air = atmosphere.us76(9000.0)
    rho = ca.SX.sym("dr", 4)
    g = ca.Function("g", [rho], [env.dispersed_air(air, rho).density_kgpm3, env.dispersed_wind(
        np.array([1.0, 2.0, 0.0]), rho)])
    dd = np.array([0.5, -0.5, 0.1, 0.05])
    out = g(dd)
    assert float(out[0]) == pytest.approx(float(air.density_kgpm3) * 1.05, rel=1e-14)
    np.testing.assert_allclose(np.asarray(out[1]).ravel(), [1.5, 1.5, 0.1], rtol=1e-14)
    disp = env.dispersed_air(air, dd)
    assert (disp.temperature_k, disp.pressure_pa, disp.sound_speed_mps) == (
        air.temperature_k, air.pressure_pa, air.sound_speed_mps)


def test_dispersion_parameters_come_from_the_scenario():
    """errors.atmosphere holds 3σ (scaled by errors.scale like every error); the defaults are the 1σ of
    docs/earth.md §4 (winds.WindDensityDispersion); they are not error states of the lunar map."""
    p = env.atmosphere_dispersion(config.load("baseline").errors)
    ref = winds.WindDensityDispersion()
    np.testing.assert_allclose(p.sigma_wind_ned_mps, ref.sigma_wind_ned_mps, rtol=1e-15)
    assert p.sigma_density_rel == pytest.approx(ref.sigma_density_rel, rel=1e-15)
    assert (p.corr_alt_wind_m, p.corr_alt_density_m) == (ref.corr_alt_wind_m, ref.corr_alt_density_m)
    p10 = env.atmosphere_dispersion(config.load("low_cost").errors)
    assert p10.sigma_density_rel == pytest.approx(10 * p.sigma_density_rel)
    names = {e.name for e in truth_errors.error_states(config.load("baseline"))}
    assert names == set(truth_errors.ERROR_SIZES) and not any("wind" in n or "density" in n for n in names)
