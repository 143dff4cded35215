"""Earth environment models: values from their sources, continuity, frames, backends."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from symascent.truth.earth import aero, atmosphere, geodesy, gravity, nesc, winds
from symascent.truth.earth.units import FT_M

# US Standard Atmosphere 1976, Table I (geometric altitude): T (K), p (Pa), ρ (kg/m³), a (m/s),
# printed to 5 significant digits in the standard.
US76_TABLE = [
    (0.0, 288.15, 1.01325e5, 1.2250, 340.29),
    (11000.0, 216.77, 2.2700e4, 3.6480e-1, 295.15),
    (20000.0, 216.65, 5.5293e3, 8.8910e-2, 295.07),
    (32000.0, 228.49, 8.8906e2, 1.3555e-2, 303.02),
    (50000.0, 270.65, 7.9779e1, 1.0269e-3, 329.80),
]


@pytest.mark.parametrize("z,t,p,rho,a", US76_TABLE)
def test_us76_matches_the_standard_table(z, t, p, rho, a):
    s = atmosphere.us76(z)
    assert s.temperature_k == pytest.approx(t, abs=0.01)
    assert s.pressure_pa == pytest.approx(p, rel=6e-5)
    assert s.density_kgpm3 == pytest.approx(rho, rel=6e-5)
    assert s.sound_speed_mps == pytest.approx(a, abs=0.006)


def test_us76_86km_top_and_continuity():
    z_top = atmosphere.top_of_standard_m()
    assert z_top == pytest.approx(86000.0, abs=2.0)
    top = atmosphere.us76(86000.0)
    assert top.pressure_pa == pytest.approx(0.37338, rel=1e-4)      # standard: 3.7338E-01 Pa
    for hb, _, _ in atmosphere.LAYERS[1:]:
        zb = atmosphere.R0_M * hb / (atmosphere.R0_M - hb)
        lo, hi = atmosphere.us76(zb - 1e-6), atmosphere.us76(zb + 1e-6)
        for f in ("temperature_k", "pressure_pa", "density_kgpm3"):
            assert abs(getattr(hi, f) / getattr(lo, f) - 1) < 1e-9


def test_us76_casadi_equals_numpy():
    z = ca.SX.sym("z")
    s = atmosphere.us76(z)
    f = ca.Function("f", [z], [s.temperature_k, s.pressure_pa, s.density_kgpm3])
    for zz in np.linspace(-2000, 150000, 37):
        n = atmosphere.us76(zz)
        c = [float(v) for v in f(zz)]
        assert np.allclose(c, [n.temperature_k, n.pressure_pa, n.density_kgpm3], rtol=1e-14)
    vec = atmosphere.us76(np.array([0.0, 1e4, 9e4]))
    assert vec.density_kgpm3.shape == (3,)


def test_exponential_atmosphere():
    s = atmosphere.exponential(7200.0)
    assert s.density_kgpm3 == pytest.approx(1.225 / np.e)


def test_j2_matches_nesc_gravity_column():
    """|g| at the case 01 and 09 initial points vs the tools' localGravity (sim_04): the J2 term
    is 1.6e-3 of g, the agreement 5e-9 — the constants are the report's."""
    for cid, g_ftps2 in (("01", 32.1065359519), ("09", 32.1988102141)):
        case = nesc.load_cases()[cid]
        env = nesc.environment(case)
        x0 = nesc.initial_state(case, nesc.sphere_from_dml(), env)
        g = np.linalg.norm(gravity.j2(x0[0:3])) / FT_M
        assert g == pytest.approx(g_ftps2, rel=1e-8)
        assert abs(np.linalg.norm(gravity.point_mass(x0[0:3])) / FT_M - g_ftps2) > 1e-2


def test_j2_is_axially_symmetric_and_reduces_to_point_mass():
    r = np.array([4e6, 3e6, 3.5e6])
    c, s = np.cos(0.7), np.sin(0.7)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    assert np.allclose(gravity.j2(Rz @ r), Rz @ gravity.j2(r), rtol=1e-14)
    assert np.allclose(gravity.j2(r, j2_coef=0.0), gravity.point_mass(r), rtol=1e-15)


@pytest.mark.parametrize("seed", range(3))
def test_geodetic_round_trip(seed):
    rng = np.random.default_rng(seed)
    for _ in range(20):
        lat, lon, h = rng.uniform(-1.5, 1.5), rng.uniform(-3.1, 3.1), rng.uniform(-5e3, 1e6)
        r = geodesy.ecef_from_geodetic(lat, lon, h, geodesy.WGS84)
        la, lo, hh = geodesy.geodetic_from_ecef(r, geodesy.WGS84)
        assert abs(la - lat) < 1e-14 and abs(lo - lon) < 1e-14 and abs(hh - h) < 1e-7


def test_round_earth_is_geocentric():
    e = geodesy.round_fixed(6371000.0)
    r = np.array([3e6, 4e6, 5e6])
    lat, _lon, h = geodesy.geodetic_from_ecef(r, e)
    assert lat == pytest.approx(np.arcsin(5e6 / np.linalg.norm(r)), abs=1e-15)
    assert h == pytest.approx(np.linalg.norm(r) - 6371000.0, abs=1e-8)


def test_ned_and_earth_relative_velocity():
    T = geodesy.T_e2ned(0.0, 0.0)
    assert np.allclose(T, [[0, 0, 1], [0, 1, 0], [-1, 0, 0]])
    r_i, v_i = geodesy.inertial_from_ned(0.0, 0.0, 0.0, np.zeros(3), 0.0, geodesy.WGS84)
    assert np.allclose(v_i, [0, geodesy.OMEGA_WGS84_RADPS * geodesy.A_WGS84_M, 0])
    _, _, _, v_ned = geodesy.navigation_outputs(r_i, v_i, 0.0, geodesy.WGS84)
    assert np.allclose(v_ned, 0, atol=1e-12)
    # after t the Earth-fixed frame has turned by ω t: the same inertial point is west of lon 0
    _lat, lon, _, _ = geodesy.navigation_outputs(r_i, v_i * 0, 100.0, geodesy.WGS84)
    assert lon == pytest.approx(-geodesy.OMEGA_WGS84_RADPS * 100.0)


def test_nesc08_wind_profile_and_sign():
    w = winds.nesc08_shear_ned
    assert np.allclose(w(0.0), [0, -20 * FT_M, 0])
    assert np.allclose(w(30000 * FT_M), [0, 70 * FT_M, 0])
    assert np.allclose(w(15000 * FT_M), [0, 25 * FT_M, 0])
    assert np.allclose(w(40000 * FT_M), w(30000 * FT_M))        # held outside the table


def test_gauss_markov_exact_discretisation_keeps_stationary_variance():
    sigma, tau, h = 2.0, 30.0, 0.7
    phi = np.exp(-h / tau)
    q = (winds.gm_step(0.0, 1.0, h, tau, sigma)) ** 2       # driven part variance
    assert phi ** 2 * sigma ** 2 + q == pytest.approx(sigma ** 2)
    assert winds.gm_step(1.5, 0.0, h, tau, sigma) == pytest.approx(1.5 * phi)
    d = winds.WindDensityDispersion()
    w, r = d.step(np.zeros(3), 0.0, np.ones(4), 1e9)        # decorrelated: one σ draw
    assert np.allclose(w, d.sigma_wind_ned_mps) and r == pytest.approx(d.sigma_density_rel)


def test_air_angles_and_forces():
    v = np.array([100.0, 10.0, 20.0])
    speed, alpha, beta, alpha_t = aero.air_angles(v)
    assert alpha == pytest.approx(np.arctan2(20, 100)) and beta == pytest.approx(np.arcsin(10 / speed))
    assert np.cos(alpha_t) == pytest.approx(100 / speed)
    f = aero.force_b(1.0, v, 2.0, 0.3)
    assert np.allclose(f, -0.5 * 1.0 * speed ** 2 * 2.0 * 0.3 * v / speed)
    fl = aero.force_b(1.0, np.array([100.0, 0, 10.0]), 1.0, 0.0, cl=1.0)
    assert fl[2] < 0 and abs(np.dot(fl, [100.0, 0, 10.0])) < 1e-9    # lift up and ⊥ to V
    m = aero.transfer_moment(np.zeros(3), np.array([0, 0, -10.0]), np.array([2.0, 0, 0]))
    assert np.allclose(m, [0, -20.0, 0])   # c.m. 2 m ahead of the MRC, up force: nose down


def test_table_clamps_and_bspline_interpolates():
    t = aero.Table("t", [[0.0, 1.0, 2.0, 3.0]], [0.0, 1.0, 4.0, 9.0], "bspline")
    assert t(2.0) == pytest.approx(4.0) and t(5.0) == pytest.approx(9.0)
    lin = aero.Table("l", [[0.0, 1.0], [0.0, 10.0, 20.0]], [[0, 1, 2], [3, 4, 5]])
    assert lin(0.5, 15.0) == pytest.approx(3.0)
    assert np.allclose(lin(np.array([0.0, 1.0]), np.array([0.0, 20.0])), [0.0, 5.0])


def test_mach_alpha_aero_directions():
    mach = [0.0, 1.0, 2.0, 3.0]
    al = [0.0, 5.0, 10.0, 15.0]
    ones = np.ones((4, 4))
    cn = np.outer(np.ones(4), al) / 10.0
    model = aero.MachAlphaAero(mach, al, 0.3 * ones, cn, -0.5 * cn, 2.0, 1.0, "linear")
    v = np.array([300.0, 0.0, 300.0 * np.tan(np.radians(5.0))])    # α = 5° in the pitch plane
    f, m, q, mach_n, a_t = model.loads(1.0, 340.0, v)
    assert mach_n == pytest.approx(np.linalg.norm(v) / 340.0)
    assert f[0] < 0 and f[2] < 0 and abs(f[1]) < 1e-12          # axial aft, normal force "up"
    assert m[1] < 0 and abs(m[0]) < 1e-12                       # restoring (nose down)
    assert np.degrees(a_t) == pytest.approx(5.0)
    assert f[2] == pytest.approx(-q * 2.0 * 0.5)                # C_N(5°) = 0.5
    # the same crossflow rolled by 90° gives the same loads rotated into y
    f2, m2, *_ = model.loads(1.0, 340.0, np.array([v[0], v[2], 0.0]))
    assert np.allclose([f2[1], m2[2]], [f[2], -m[1]])
