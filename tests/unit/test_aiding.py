"""Aiding sensors and the filter's measurement update (issue 12), as pure pieces: the truth's sensor
models and their availability, the flight software's design models, the AD update map against central
differences, the residual gate, the Joseph form, and the ``[sensors]`` configuration."""
from __future__ import annotations

import re

import casadi as ca
import numpy as np
import pytest

from symascent.config import scenario as config
from symascent.config.geometry import geometry
from symascent.config.scenario import ConfigError
from symascent.config.sensors import tracker_T_b2s
from symascent.config.units import ARCSEC, DEG
from symascent.fsw import ekf
from symascent.fsw.aiding import MEASUREMENTS, aiding_params, noise_covariance, predict, residual
from symascent.fsw.filtercov import AIDED_FILTER, measurement_function, update_function
from symascent.math import quaternion as qt
from symascent.truth import errors as truth_errors
from symascent.truth import sensors as ts

SENSORS = tuple(MEASUREMENTS)


@pytest.fixture(scope="module")
def sc():
    return config.load("baseline_aided", {"sensors.altimeter.enabled": True, "sensors.altimeter.max_range_m": 2e4})


@pytest.fixture(scope="module")
def ap(sc):
    return aiding_params(sc)


def flight_like_state(sc, rng) -> np.ndarray:
    """A filter state as in mid-ascent: 8 km up, 40 km downrange, 600 m/s, pitched over, small p̂."""
    g = geometry(sc)
    up = g.r0_i / np.linalg.norm(g.r0_i)
    east = np.cross(g.omega_p_i / np.linalg.norm(g.omega_p_i), up)
    east /= np.linalg.norm(east)
    x = {"r_i": g.r0_i + 8e3 * up + 4e4 * east, "v_i": 600.0 * east + 40.0 * up,
         "q_ib": qt.qmul(qt.qexp(np.array([0.1, -0.9, 0.05])), g.q0_ib)}
    for b in AIDED_FILTER.blocks[3:]:
        x[b.name] = 1e-5 * rng.standard_normal(b.size)
    return AIDED_FILTER.pack(x)


def covariance(rng, n, scales) -> np.ndarray:
    A = rng.standard_normal((n, n))
    C = A @ A.T / n + 0.5 * np.eye(n)
    return C * np.outer(scales, scales)


def filter_scales() -> np.ndarray:
    """Typical 1σ per filter tangent coordinate (m, m/s, rad, then the error parameters)."""
    s = np.full(AIDED_FILTER.nt, 1e-5)
    s[AIDED_FILTER.tslice("r_i")] = 50.0
    s[AIDED_FILTER.tslice("v_i")] = 0.5
    s[AIDED_FILTER.tslice("q_ib")] = 1e-3
    s[AIDED_FILTER.tslice("bcn_range_bias")] = 1.0
    s[AIDED_FILTER.tslice("bcn_rate_bias")] = 1e-3
    return s


def truth_measurement(sensor, x_true: dict, t, sc, ap, noise=None):
    """The truth's sensor reading of a true state whose sensor errors equal the given blocks."""
    g = geometry(sc)
    if sensor == "star_tracker":
        nu = np.zeros(3) if noise is None else noise
        return ts.star_tracker_measure(x_true["q_ib"], ap.q_bs, x_true["st_bias"], x_true["st_misalign"], nu)
    if sensor == "beacon":
        r_pad, v_pad = ts.pad_state_i(g.r0_i, g.omega_p_i, t)
        nu = np.zeros(2) if noise is None else noise
        return ts.beacon_measure(x_true["r_i"], x_true["v_i"], r_pad, v_pad, x_true["bcn_range_bias"][0],
                                 x_true["bcn_rate_bias"][0], nu)
    nu = 0.0 if noise is None else noise
    return ts.altimeter_measure(x_true["r_i"], sc.planet.radius_m, x_true["alt_sf"], nu)


# -- truth and flight software agree where they must -------------------------------------------------

@pytest.mark.parametrize("sensor", SENSORS)
def test_design_model_equals_truth_without_errors_and_noise(sensor, sc, ap):
    """The nominal residual is zero: with the estimate equal to the truth, the filter predicts exactly
    what the error-free, noise-free sensor reads (here 120 s after lift-off, the pad has moved)."""
    x = AIDED_FILTER.unpack(flight_like_state(sc, np.random.default_rng(1)))
    t = 120.0
    r = residual(sensor, np.asarray(truth_measurement(sensor, x, t, sc, ap), float).ravel(),
                 np.asarray(predict(sensor, x, t, ap), float).ravel())
    assert np.max(np.abs(r)) < 1e-12 * (1 + np.max(np.abs(np.asarray(predict(sensor, x, t, ap), float))))


def test_tracker_mounting_and_noise_axes(sc, ap):
    T = tracker_T_b2s((0.0, 1.0, 0.0))
    np.testing.assert_allclose(T @ T.T, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(T[2], [0.0, 1.0, 0.0], atol=1e-15)
    assert np.linalg.det(T) > 0
    np.testing.assert_allclose(qt.qdcm(ap.q_bs), T, atol=1e-14)
    # noise about the boresight only shows as a residual about tracker z
    x = AIDED_FILTER.unpack(flight_like_state(sc, np.random.default_rng(2)))
    x["st_bias"] = np.zeros(3)                 # (with a bias the residual has the second-order BCH term b × ν / 2)
    nu = np.array([0.0, 0.0, 70 * ARCSEC])
    r = residual("star_tracker", truth_measurement("star_tracker", x, 0.0, sc, ap, nu),
                 predict("star_tracker", x, 0.0, ap))
    np.testing.assert_allclose(r, nu, atol=1e-15)
    np.testing.assert_allclose(ap.noise_sigma["star_tracker"] / ARCSEC, [5.0, 5.0, 70.0])
    np.testing.assert_allclose(ap.noise_sigma["beacon"], [1.0, 1e-3])


# -- the update map ---------------------------------------------------------------------------------

def tangent_map(f, x0, P, y, valid, t):
    """δx ↦ x⁺(x0 ⊕ δx) ⊖ x⁺(x0): the update in tangent coordinates (numpy)."""
    xp0 = np.asarray(f(x0, P, y, valid, t, 0)[0]).ravel()

    def g(dx):
        xp = np.asarray(f(np.asarray(AIDED_FILTER.retract(x0, dx), float), P, y, valid, t, 0)[0]).ravel()
        return np.asarray(AIDED_FILTER.local(xp, xp0), float)
    return g


@pytest.mark.parametrize("sensor", SENSORS)
def test_ad_update_map_matches_central_differences(sensor, sc, ap):
    """The AD Jacobian of the whole gated update (gain and H re-evaluated at the perturbed estimate,
    a non-zero residual) equals central differences to 1e-6 relative, column by column."""
    rng = np.random.default_rng(3)
    f = update_function(sensor, ap)
    x0 = flight_like_state(sc, rng)
    sig = filter_scales()
    P = covariance(rng, AIDED_FILTER.nt, sig)
    t = 95.0
    xt = AIDED_FILTER.unpack(np.asarray(AIDED_FILTER.retract(x0, 0.3 * sig * rng.standard_normal(len(sig))), float))
    y = np.asarray(truth_measurement(sensor, xt, t, sc, ap), float).ravel()
    assert float(f(x0, P, y, 1.0, t, 0)[2]) == 1.0              # accepted: the gate is not crossed below
    xs, dxs = ca.SX.sym("x", AIDED_FILTER.n), ca.SX.sym("dx", AIDED_FILTER.nt)
    xp0 = f(x0, P, y, 1.0, t, 0)[0]
    g = AIDED_FILTER.local(f(AIDED_FILTER.retract(xs, dxs), P, y, 1.0, t, 0)[0], xp0)
    J_ad = np.asarray(ca.Function("J", [xs, dxs], [ca.jacobian(g, dxs)])(x0, np.zeros(AIDED_FILTER.nt)))
    gm = tangent_map(f, x0, P, y, 1.0, t)
    worst = 0.0
    for j in range(AIDED_FILTER.nt):
        # 0.01σ steps: smaller ones are limited by round-off (x̂⁺ ⊖ x̂⁺₀ cancels 1.7e6 m positions; at
        # 1e-3σ the differences are off by 1e-6, at 1e-4σ by 2e-5, while 1e-2σ gives 1.4e-7 and 3.6e-7)
        h = 1e-2 * sig[j]
        e = np.zeros(AIDED_FILTER.nt)
        e[j] = h
        col = (gm(e) - gm(-e)) / (2 * h)
        worst = max(worst, float(np.max(np.abs(col - J_ad[:, j])) / np.max(np.abs(J_ad[:, j]))))
    assert worst <= 1e-6, worst


@pytest.mark.parametrize("sensor", SENSORS)
def test_zero_residual_jacobian_is_the_linear_update(sensor, sc, ap):
    """On the nominal (residual zero) the AD Jacobian of the update is the LinCov update map:
    ∂x̂⁺/∂x̂ = I − K H and ∂x̂⁺/∂ỹ = K, with K = P Hᵀ (H P Hᵀ + R)⁻¹ from the given P̂."""
    rng = np.random.default_rng(4)
    f = update_function(sensor, ap)
    x0 = flight_like_state(sc, rng)
    P = covariance(rng, AIDED_FILTER.nt, filter_scales())
    t = 60.0
    y_pred, H = (np.asarray(v) for v in measurement_function(sensor, ap)(x0, t))
    y0 = y_pred.ravel()
    kind, ny, nr = MEASUREMENTS[sensor]
    xs, dxs, dys = ca.SX.sym("x", AIDED_FILTER.n), ca.SX.sym("dx", AIDED_FILTER.nt), ca.SX.sym("dy", nr)
    y_pert = qt.qmul(qt.qexp(dys), ca.DM(y0)) if kind == "quat" else ca.DM(y0) + dys
    xp0 = f(x0, P, y0, 1.0, t, 0)[0]
    g = AIDED_FILTER.local(f(AIDED_FILTER.retract(xs, dxs), P, y_pert, 1.0, t, 0)[0], xp0)
    J = ca.Function("J", [xs, dxs, dys], [ca.jacobian(g, dxs), ca.jacobian(g, dys)])
    Jx, Jy = (np.asarray(v) for v in J(x0, np.zeros(AIDED_FILTER.nt), np.zeros(nr)))
    R = noise_covariance(sensor, ap)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    np.testing.assert_allclose(Jx, np.eye(AIDED_FILTER.nt) - K @ H, rtol=0, atol=1e-9 * np.max(np.abs(K @ H)))
    np.testing.assert_allclose(Jy, K, rtol=1e-9, atol=1e-12 * np.max(np.abs(K)))


def test_measurement_jacobian_matches_central_differences(sc, ap):
    """H by AD against central differences of ŷ(x̂ ⊕ δx) ⊖ ŷ(x̂), every sensor, 1e-6 relative."""
    rng = np.random.default_rng(5)
    x0 = flight_like_state(sc, rng)
    sig = filter_scales()
    for sensor in SENSORS:
        yfun = measurement_function(sensor, ap)
        y0, H = (np.asarray(v) for v in yfun(x0, 30.0))
        for j in range(AIDED_FILTER.nt):
            h = 1e-3 * sig[j]
            e = np.zeros(AIDED_FILTER.nt)
            e[j] = h
            yp = np.asarray(yfun(np.asarray(AIDED_FILTER.retract(x0, e), float), 30.0)[0]).ravel()
            ym = np.asarray(yfun(np.asarray(AIDED_FILTER.retract(x0, -e), float), 30.0)[0]).ravel()
            rp, rm = (np.asarray(residual(sensor, yy, y0.ravel())) for yy in (yp, ym))
            col = (rp - rm) / (2 * h)
            ref = max(np.max(np.abs(H[:, j])), 1e-12)
            assert np.max(np.abs(col - H[:, j])) <= 1e-6 * ref, (sensor, j)


# -- residual gate ---------------------------------------------------------------------------------

def test_residual_gate_rejects_an_injected_outlier(sc, ap):
    """The gate acts per component: a beacon range 10σ off its prediction is dropped (flag 0) while its
    range rate is still used — the result is exactly the range-rate-only update; both components off:
    x̂ and P̂ unchanged; 1σ and 2.9σ pass, 3.1σ does not; a sensor without data is not used."""
    rng = np.random.default_rng(6)
    f = update_function("beacon", ap)
    x0 = flight_like_state(sc, rng)
    P = covariance(rng, AIDED_FILTER.nt, filter_scales())
    y_pred, H = (np.asarray(v) for v in measurement_function("beacon", ap)(x0, 10.0))
    y_pred = y_pred.ravel()
    R = noise_covariance("beacon", ap)
    sd = np.sqrt(np.diag(H @ P @ H.T + R))
    h1 = H[1:2]
    k1 = P @ h1.T / ((h1 @ P @ h1.T)[0, 0] + R[1, 1])
    for k_sigma, expect in ((10.0, 0.0), (3.1, 0.0), (2.9, 1.0), (1.0, 1.0)):
        res = np.array([k_sigma * sd[0], 0.5 * sd[1]])
        xp, Pp, acc, r, _, _, _ = f(x0, P, y_pred + res, 1.0, 10.0, 0)
        assert float(acc) == expect, k_sigma
        np.testing.assert_allclose(np.asarray(r).ravel(), res, rtol=1e-9, atol=1e-12)
        if expect == 0.0:                        # the range dropped, the range rate used alone
            x_rr = np.asarray(AIDED_FILTER.retract(x0, (k1 * res[1]).ravel()), float)
            np.testing.assert_allclose(np.asarray(xp).ravel(), x_rr, rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(np.asarray(Pp), ekf.joseph(P, k1, h1, R[1:2, 1:2]), rtol=1e-10,
                                       atol=1e-12 * np.max(np.abs(P)))
        else:
            assert np.trace(np.asarray(Pp)) < np.trace(ekf.joseph(P, k1, h1, R[1:2, 1:2]))
    xp, Pp, acc, _, _, _, _ = f(x0, P, y_pred + np.array([10 * sd[0], -10 * sd[1]]), 1.0, 10.0, 0)
    assert float(acc) == 0.0
    np.testing.assert_array_equal(np.asarray(xp).ravel(), x0)
    np.testing.assert_array_equal(np.asarray(Pp), P)
    xp, Pp, acc, _, _, _, _ = f(x0, P, y_pred + 0.1 * sd, 0.0, 10.0, 0)
    assert float(acc) == 0.0
    np.testing.assert_array_equal(np.asarray(xp).ravel(), x0)
    np.testing.assert_array_equal(np.asarray(Pp), P)


def test_gate_per_component():
    S = np.diag([4.0, 1.0])
    assert ekf.gate(np.array([5.9, 2.9]), S, 3.0) == 1.0
    assert ekf.gate(np.array([6.1, 0.0]), S, 3.0) == 0.0
    assert ekf.gate(np.array([0.0, -3.1]), S, 3.0) == 0.0


# -- Joseph form ------------------------------------------------------------------------------------

def test_joseph_low_rank_form_is_the_textbook_product_and_exactly_symmetric():
    """ekf.joseph regroups (I − K H) P (I − K H)ᵀ + K R Kᵀ into rank-m products (O(m n²)): the same matrix as
    the two n × n products to round-off, for optimal and other gains, numpy and CasADi alike, and symmetric
    bit for bit (one triangle mirrored), with under a quarter of the symbolic instructions."""
    rng = np.random.default_rng(11)
    n, m = AIDED_FILTER.nt, 3
    P = covariance(rng, n, filter_scales())
    H = np.zeros((m, n))
    H[:, 6:15] = rng.standard_normal((m, 9)) / filter_scales()[6:15]
    R = np.diag([1e-2, 1.0, 3.0]) * 1e-10
    K0 = ekf.gain(P, H, ekf.innovation_covariance(P, H, R))
    d = np.sqrt(np.diag(P))
    for K in (K0, 0.5 * K0, np.zeros_like(K0)):
        IKH = np.eye(n) - K @ H
        want = IKH @ P @ IKH.T + K @ R @ K.T
        got = ekf.joseph(P, K, H, R)
        assert np.array_equal(got, got.T)
        assert np.max(np.abs(got - want) / np.outer(d, d)) < 1e-13
    np.testing.assert_array_equal(ekf.joseph(P, np.zeros_like(K0), H, R), P)      # K = 0: P unchanged
    Ps, Ks = ca.SX.sym("P", n, n), ca.SX.sym("K", n, m)
    f = ca.Function("j", [Ps, Ks], [ekf.joseph(Ps, Ks, ca.DM(H), ca.DM(R))])
    Pj = np.asarray(f(P, K0))
    assert np.array_equal(Pj, Pj.T)
    np.testing.assert_allclose(Pj, ekf.joseph(P, K0, H, R), rtol=0, atol=1e-13 * np.max(np.abs(P)))
    IKH = ca.DM.eye(n) - ca.mtimes(Ks, ca.DM(H))
    dense = ca.Function("jd", [Ps, Ks], [ca.mtimes([IKH, Ps, IKH.T]) + ca.mtimes([Ks, ca.DM(R), Ks.T])])
    assert f.n_instructions() < 0.25 * dense.n_instructions()


def test_joseph_form_symmetric_psd_and_optimal():
    rng = np.random.default_rng(7)
    n, m = 12, 3
    P = covariance(rng, n, np.logspace(-4, 3, n))
    H = rng.standard_normal((m, n)) * np.logspace(-2, 2, n)
    R = np.diag([1e-2, 1.0, 1e2])
    S = ekf.innovation_covariance(P, H, R)
    K = ekf.gain(P, H, S)
    Pj = ekf.joseph(P, K, H, R)
    np.testing.assert_allclose(Pj, (np.eye(n) - K @ H) @ P, rtol=0, atol=1e-9 * np.max(np.abs(P)))
    for Kx in (K, 0.5 * K, K + 0.1 * rng.standard_normal(K.shape) * np.abs(K).max()):
        Pk = ekf.joseph(P, Kx, H, R)
        assert np.max(np.abs(Pk - Pk.T)) <= 1e-14 * np.max(np.abs(Pk))
        ev = np.linalg.eigvalsh(0.5 * (Pk + Pk.T))
        assert ev[0] >= -1e-13 * ev[-1]
    # the short form loses symmetry for a suboptimal gain; Joseph does not
    Ps = (np.eye(n) - (K + 0.1 * rng.standard_normal(K.shape) * np.abs(K).max()) @ H) @ P
    assert np.max(np.abs(Ps - Ps.T)) > 1e-6 * np.max(np.abs(Ps))


def test_update_function_covariance_is_symmetric_psd(sc, ap):
    rng = np.random.default_rng(8)
    for sensor in SENSORS:
        f = update_function(sensor, ap)
        x0 = flight_like_state(sc, rng)
        P = covariance(rng, AIDED_FILTER.nt, filter_scales())
        y = np.asarray(measurement_function(sensor, ap)(x0, 5.0)[0]).ravel()
        Pp = np.asarray(f(x0, P, y, 1.0, 5.0, 0)[1])
        assert np.max(np.abs(Pp - Pp.T)) <= 1e-13 * np.max(np.abs(Pp))
        ev = np.linalg.eigvalsh(0.5 * (Pp + Pp.T))
        assert ev[0] > -1e-12 * ev[-1]
        assert np.all(np.diag(Pp) <= np.diag(P) * (1 + 1e-12))


# -- availability ---------------------------------------------------------------------------------

def test_star_tracker_unavailable_above_the_rate_limit(sc):
    lim = sc.sensors.star_tracker.max_rate_dps * DEG
    u = np.array([0.6, -0.8, 0.0])
    assert ts.star_tracker_available(0.99 * lim * u, lim) == 1.0
    assert ts.star_tracker_available(1.01 * lim * u, lim) == 0.0
    w = ca.SX.sym("w", 3)
    f = ca.Function("a", [w], [ts.star_tracker_available(w, lim)])
    assert float(f(0.99 * lim * u)) == 1.0 and float(f(1.01 * lim * u)) == 0.0


def test_beacon_lost_below_the_elevation_mask(sc):
    """Straight above the pad: in view; at low altitude far downrange: below the 5° mask (the pad sinks
    under the vehicle's horizon); the threshold is the mask itself."""
    g = geometry(sc)
    mask = sc.sensors.beacon.elevation_mask_deg * DEG
    R = np.linalg.norm(g.r0_i)
    up = g.r0_i / R
    east = np.cross([0.0, 0.0, 1.0], up)
    east /= np.linalg.norm(east)
    assert ts.beacon_available(g.r0_i + 1e4 * up, g.r0_i, mask) == 1.0
    # 15 km up, 250 km downrange along the sphere: elevation below zero
    ang = 250e3 / R
    r_far = (R + 15e3) * (np.cos(ang) * up + np.sin(ang) * east)
    assert np.degrees(np.arcsin(ts.elevation_sin(r_far, g.r0_i))) < 0
    assert ts.beacon_available(r_far, g.r0_i, mask) == 0.0
    for el, expect in ((mask + 1e-4, 1.0), (mask - 1e-4, 0.0)):
        r = g.r0_i + 5e4 * (np.cos(el) * east + np.sin(el) * up)
        assert ts.beacon_available(r, g.r0_i, mask) == expect


def test_beacon_use_margin_is_the_predicted_range_beyond_the_minimum(sc):
    """The filter's use condition reads its own estimate (the stored pad): ρ̂ − ρ_min, zero on the boundary."""
    from symascent.fsw.aiding import stored_pad_state_i, use_margin
    ap = aiding_params(sc)
    r_pad, _ = stored_pad_state_i(ap, 40.0)
    up = r_pad / np.linalg.norm(r_pad)
    for rho, expect in ((9e3, -1e3), (1e4, 0.0), (2.5e4, 1.5e4)):
        m = float(use_margin("beacon", {"r_i": r_pad + rho * up, "v_i": np.zeros(3)}, 40.0, ap, [1e4]))
        assert m == pytest.approx(expect, abs=1e-6)
    with pytest.raises(ValueError, match="star_tracker"):
        use_margin("star_tracker", {}, 0.0, ap, [0.0])


def test_altimeter_max_range(sc):
    g = geometry(sc)
    up = g.r0_i / np.linalg.norm(g.r0_i)
    R = sc.planet.radius_m
    assert ts.altimeter_available(g.r0_i + 9.9e3 * up, R, 1e4) == 1.0
    assert ts.altimeter_available(g.r0_i + 10.1e3 * up, R, 1e4) == 0.0
    assert ts.altimeter_measure(g.r0_i + 1e3 * up, R, 1e-3, 0.0) == pytest.approx(1001.0, rel=1e-12)


def test_pad_moves_with_the_planet(sc):
    g = geometry(sc)
    r, v = ts.pad_state_i(g.r0_i, g.omega_p_i, 300.0)
    assert np.linalg.norm(r) == pytest.approx(np.linalg.norm(g.r0_i), rel=1e-15)
    assert r[2] == g.r0_i[2]
    turned = np.arctan2(r[1], r[0]) - np.arctan2(g.r0_i[1], g.r0_i[0])
    assert turned == pytest.approx(g.omega_p_i[2] * 300.0, rel=1e-9)
    np.testing.assert_allclose(v, np.cross(g.omega_p_i, r), rtol=1e-15)
    # the onboard stored model moves it the same way
    from symascent.fsw.aiding import stored_pad_state_i
    rs, vs = stored_pad_state_i(aiding_params(sc), 300.0)
    np.testing.assert_allclose(rs, r, rtol=1e-15)


# -- configuration -----------------------------------------------------------------------------------

@pytest.mark.parametrize("name", config.SHIPPED)
def test_shipped_cases_and_sensors(name):
    sc = config.load(name)
    if name == "baseline_aided":
        assert sc.sensors.enabled == ("star_tracker", "beacon")
        assert sc.sensors.star_tracker.period_s == 1.0 and sc.sensors.beacon.period_s == 1.0
        base, aided = config.load("baseline").to_dict(), sc.to_dict()
        for d in (base, aided):
            d.pop("meta")
            d.pop("sensors")
        assert base == aided
    else:
        assert sc.sensors.enabled == ()
        assert sc.sensors == config.Scenario().sensors
        assert all(np.all(es.sigma == 0) for es in truth_errors.sensor_error_states(sc))


def test_each_sensor_switchable_from_the_command_line():
    sc = config.load("baseline_aided", {"sensors.star_tracker.enabled": config.parse_value("false")})
    assert sc.sensors.enabled == ("beacon",)
    sc = config.load("baseline", {"sensors.altimeter.enabled": config.parse_value("true"),
                                  "sensors.altimeter.period_s": config.parse_value("0.5")})
    assert sc.sensors.enabled == ("altimeter",) and sc.sensors.altimeter.period_s == 0.5
    es = {e.name: e for e in truth_errors.sensor_error_states(sc)}
    assert es["alt_sf"].sigma[0] == pytest.approx(1e-3)
    assert np.all(es["st_bias"].sigma == 0)


@pytest.mark.parametrize("key,value", [
    ("sensors.star_tracker.enabled", 1),
    ("sensors.beacon.period_s", 0.15),
    ("sensors.beacon.period_s", 0.0),
    ("sensors.beacon.range_noise_m", -1.0),
    ("sensors.star_tracker.boresight_b", [0.0, 0.0, 0.0]),
    ("sensors.star_tracker.max_rate_dps", 0.0),
    ("sensors.beacon.elevation_mask_deg", 95.0),
    ("sensors.beacon.min_range_m", -1.0),
    ("sensors.altimeter.foo", 1.0),
    ("sensors.gate_sigma", 0.0),
    ("sensors.monte_carlo_filter", "both"),
    ("sensors.gate_recovery_after", -1),
    ("sensors.gate_recovery_after", 1.5),
    ("sensors.gate_recovery_after", True),
])
def test_bad_sensor_input_names_the_key(key, value):
    with pytest.raises(ConfigError, match=re.escape(key)):
        config.load("baseline", {key: value})


def test_catalogue_sigmas_are_the_keys_over_three(sc):
    es = {e.name: e for e in truth_errors.sensor_error_states(sc)}
    assert es["st_misalign"].sigma == pytest.approx(np.full(3, 20 * ARCSEC))
    assert es["bcn_range_bias"].sigma[0] == pytest.approx(1.0)
    nz = {n.name: n for n in truth_errors.measurement_noises(sc)}
    np.testing.assert_allclose(nz["nu_st"].sigma / ARCSEC, [5.0, 5.0, 70.0])
    assert [e.name for e in truth_errors.sensor_error_states(sc)] == list(truth_errors.SENSOR_ERROR_SIZES)
    assert all(e.size == truth_errors.SENSOR_ERROR_SIZES[e.name] for e in truth_errors.sensor_error_states(sc))


def test_structured_transition_is_the_dense_propagation():
    """closedloop.aiding.Transition (the own-P̂ Monte Carlo's P̂ ↦ Φ P̂ Φᵀ + Q, only Φ's coupled rows multiplied)
    equals the dense products to round-off and is symmetric bit for bit, also for a coupled row deep in Φ and
    a diagonal Φ."""
    from symascent.closedloop.aiding import Transition
    rng = np.random.default_rng(12)
    n, B = AIDED_FILTER.nt, 4
    P = np.array([covariance(rng, n, filter_scales()) for _ in range(B)])
    Q = covariance(rng, n, 1e-3 * filter_scales())
    for coupled in (range(9), [0, 1, 30], []):
        Phi = np.diag(np.exp(-rng.uniform(0, 1e-2, n)))
        for r in coupled:
            Phi[r] += 1e-2 * rng.standard_normal(n) * filter_scales()[r] / filter_scales()
        got = Transition(Phi, Q)(P)
        want = Phi @ P @ Phi.T + Q
        d = np.sqrt(np.diagonal(want, axis1=1, axis2=2))
        assert np.max(np.abs(got - want) / (d[:, :, None] * d[:, None, :])) < 1e-14
        assert np.array_equal(got, np.swapaxes(got, 1, 2))
