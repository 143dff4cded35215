"""Aided navigation in the closed loop (issue 12): measurement updates are operations of the flight plan,
flown by the one Walker and linearised by the one engine.

* the aided nominal is the unaided nominal (zero residuals), with the update operations in between;
* geometry ends the beacon (elevation mask) and the rate limit blanks the star tracker in the pitch-over;
* the AD Jacobian of the Monte Carlo's own update operation, with the gain from the nominal P̂⁻, is the
  LinCov update map δe⁺ = (I − K H) δe − K ν, and equals central differences of that operation;
* filter consistency (seed §2.3.1): P̂ equals the true navigation-error covariance of LinCov at every
  measurement;
* the Monte Carlo's batch walk of the aided plan equals single flights of the same draws.
"""
from __future__ import annotations

import numpy as np
import pytest

from symascent import lincov
from symascent.closedloop import flight as simulate
from symascent.closedloop.aiding import aided_nav_error_matrix
from symascent.closedloop.assembly import NOISE, STATE, ClosedLoop
from symascent.closedloop.kernels import wrap_all
from symascent.config import scenario as config
from symascent.config.geometry import geometry
from symascent.fsw.aiding import noise_covariance
from symascent.fsw.errormodel import AIDING_MODELED, NAV_MODELED
from symascent.fsw.filtercov import AIDED_FILTER, measurement_function
from symascent.truth.sensors import elevation_sin, pad_state_i


@pytest.fixture(scope="module")
def aided(lincov_case):
    cl, res, _ = lincov_case("baseline_aided")          # shared with the other files of the session
    return cl, res.nominal, res


def filter_state(z: np.ndarray) -> np.ndarray:
    u = STATE.unpack(z)
    return np.concatenate([u["rh_i"], u["vh_i"], u["qh_ib"]] + [u["h_" + n] for n in NAV_MODELED + AIDING_MODELED])


def updates(fl, sensor, valid=True):
    return [j for j, op in enumerate(fl.ops) if op.role == "update" and op.sensor == sensor and op.valid == valid]


def test_aided_nominal_is_the_unaided_nominal(aided, baseline_flight):
    """Zero residuals on the nominal: every state of the aided nominal outside its update operations is
    bit-identical to the unaided one, and every update leaves the state unchanged."""
    _, fl, _ = aided
    keep = [j for j, op in enumerate(fl.ops) if op.role != "update"] + [len(fl.ops)]
    assert np.array_equal(fl.z[keep], baseline_flight.z)
    for j in updates(fl, "star_tracker") + updates(fl, "beacon"):
        assert np.array_equal(fl.z[j], fl.z[j + 1])


def test_measurement_schedule_from_rates_and_availability(aided):
    """1 Hz from lift-off to MECO; the tracker blanks while the body rate exceeds 2°/s (pitch-over); the
    filter keeps the beacon out until its predicted range reaches sensors.beacon.min_range_m, and the
    beacon ends for good when the vehicle sinks below the pad's 5° elevation mask."""
    cl, fl, _ = aided
    t_st = [fl.ops[j].t for j in updates(fl, "star_tracker", False)]
    assert t_st and min(t_st) > cl.scenario.profile.vertical_rise_s and max(t_st) < cl.scenario.profile.peg_start_s
    bcn = [op for op in fl.ops if op.role == "update" and op.sensor == "beacon"]
    kept_out = [op.t for op in bcn if not op.used]
    ok_b = [op.t for op in bcn if op.used and op.valid]
    lost_b = [op.t for op in bcn if op.used and not op.valid]
    assert kept_out and max(kept_out) < min(ok_b)                   # near the pad: kept out, then used
    assert lost_b and max(ok_b) < min(lost_b)                      # lost once, never regained
    n_sched = int(np.floor(fl.t_meco))
    assert len(bcn) == n_sched
    g = geometry(cl.scenario)
    j = next(j for j, op in enumerate(fl.ops) if op.role == "update" and op.sensor == "beacon" and op.t == lost_b[0])
    r_pad, _ = pad_state_i(g.r0_i, g.omega_p_i, fl.ops[j].t)
    el = np.degrees(np.arcsin(elevation_sin(STATE.unpack(fl.z[j])["r_i"], r_pad)))
    assert el < cl.scenario.sensors.beacon.elevation_mask_deg
    assert el > cl.scenario.sensors.beacon.elevation_mask_deg - 0.2          # just below: it was lost right there


def beacon_ranges(cl, fl):
    """(op index, op, predicted range from the stored pad) of every beacon update of a nominal."""
    g = geometry(cl.scenario)
    return [(j, op, float(np.linalg.norm(STATE.unpack(fl.z[j])["rh_i"] - pad_state_i(g.r0_i, g.omega_p_i, op.t)[0])))
            for j, op in enumerate(fl.ops) if op.role == "update" and op.sensor == "beacon"]


def test_minimum_range_keeps_the_first_beacon_fixes_out(aided):
    """The use condition cuts the first beacon fixes (the range then is of the order of the 100 m 3σ
    position knowledge error): every fix is used exactly when the predicted range is at least
    sensors.beacon.min_range_m; the first used one is the first beyond it; a kept-out fix is LinCov's
    identity and leaves P̂ unchanged.  With a minimum range of zero the first fix, at 1 s, is used."""
    cl, fl, res = aided
    rmin = cl.scenario.sensors.beacon.min_range_m
    assert rmin == 10_000.0
    rows = beacon_ranges(cl, fl)
    assert all(op.used == (rho >= rmin) for _, op, rho in rows)
    first = next(i for i, (_, op, _) in enumerate(rows) if op.used)
    assert first > 60 and rows[first - 1][2] < rmin <= rows[first][2]
    for j, op, _ in rows[:first]:
        lop = res.propagator.ops[j]
        assert lop.B is None and np.array_equal(lop.A, np.eye(len(res.act)))
    # P̂ across a kept-out fix: the prior propagated, not updated (position σ stays at the initial knowledge)
    sig0 = fl.filter_cov.sigma[0, :3]
    j = rows[first - 1][0]
    np.testing.assert_allclose(np.sqrt(np.diag(fl.filter_cov.before[j])[:3]), sig0, rtol=0.1)
    P_used = fl.filter_cov.before[rows[first + 1][0]]
    assert np.sqrt(np.trace(P_used[:3, :3])) < 0.8 * np.sqrt(np.sum(sig0 ** 2))   # the first used fix updated it
    cl0 = ClosedLoop(config.load("baseline_aided", {"sensors.beacon.min_range_m": 0.0}))
    fl0 = simulate.nominal(cl0)
    j0, op0, rho0 = beacon_ranges(cl0, fl0)[0]
    assert op0.t == 1.0 and op0.used and op0.valid and rho0 < 10.0


def test_nominal_gain_update_applies_the_nominal_gain_to_the_samples_residual(aided):
    """The Monte Carlo's nominal-gain update (LinCov's assumption) corrects a sample by K r with the
    nominal's gain K = P̂⁻ H̄ᵀ (H̄ P̂⁻ H̄ᵀ + R)⁻¹ and the sample's own residual r, not by the gain of the
    sample's own H (which, for a sample displaced out of the nominal's plane, has an out-of-plane column
    that the nominal P̂ never learns from); and its AD Jacobian about the nominal is LinCov's update map."""
    import casadi as ca
    cl, fl, res = aided
    j = updates(fl, "beacon")[5]
    op = fl.ops[j]
    P, H = fl.filter_cov.gains("beacon", op.k)
    R = noise_covariance("beacon", cl.ap)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    z = fl.z[j].copy()
    u = STATE.unpack(z)
    n = np.cross(u["r_i"], u["v_i"])
    n /= np.linalg.norm(n)
    for b in ("r_i", "rh_i"):                                       # a dispersed sample: 1 km out of plane
        z[STATE.slice(b)] += 1000.0 * n
    z[STATE.slice("rh_i")] += np.array([0.02, -0.015, 0.01])        # and a navigation error (inside the gate)
    w0 = np.zeros(NOISE.n)
    r, valid, Hs = (np.asarray(x) for x in cl.residual_function("beacon")(z, w0, op.t, cl.k))
    assert float(valid.ravel()[0]) == 1.0
    zn, accepted, _, _, _ = wrap_all(cl.nominal_gain_update_function("beacon"))(z, w0, op.t, P, H, 0, cl.k)
    assert float(accepted[0]) == 1.0
    dx = filter_state(zn) - filter_state(z)
    want = K @ r.ravel()
    # (dx is x̂⁺ − x̂ of |r̂| ≈ 1.7e6 m and |v̂| ≈ 1.7e3 m/s: a few ulp of round-off)
    np.testing.assert_allclose(dx[:3], want[:3], rtol=0, atol=2e-9)
    np.testing.assert_allclose(dx[3:6], want[3:6], rtol=0, atol=2e-12)
    Ks = P @ Hs.T @ np.linalg.inv(Hs @ P @ Hs.T + R)
    assert np.max(np.abs(Ks @ r.ravel() - want)[:3]) > 1e-5         # the sample's own gain is another one
    # linearised about the nominal: the engine's LinOp (built from the update map with P̂⁻)
    U = cl.nominal_gain_update_function("beacon")
    zs, dz, ws, dw = (ca.SX.sym(nm, m) for nm, m in (("z", STATE.n), ("dz", STATE.nt), ("w", NOISE.n), ("dw", NOISE.n)))
    Ps, Hs_, ts, ks = ca.SX.sym("P", *P.shape), ca.SX.sym("H", *H.shape), ca.SX.sym("t"), ca.SX.sym("k", len(cl.k))
    zn_s = U(zs, ws, ts, Ps, Hs_, 0, ks)[0]
    g = STATE.local(U(STATE.retract(zs, dz), ws + dw, ts, Ps, Hs_, 0, ks)[0], zn_s)
    at0 = lambda e: ca.substitute(ca.substitute(e, dz, ca.DM.zeros(STATE.nt)), dw, ca.DM.zeros(NOISE.n))
    J = ca.Function("J", [zs, ws, ts, Ps, Hs_, ks], [at0(ca.jacobian(g, dz)), at0(ca.jacobian(g, dw))])
    A, B = (np.asarray(x) for x in J(fl.z[j], w0, op.t, P, H, cl.k))
    act, lop = res.act, res.propagator.ops[j]
    np.testing.assert_allclose(A[np.ix_(act, act)], lop.A, rtol=0, atol=1e-10 * np.max(np.abs(lop.A)))
    np.testing.assert_allclose(B[act], lop.B, rtol=0, atol=1e-10 * np.max(np.abs(lop.B)))


@pytest.mark.parametrize("sensor", ["star_tracker", "beacon"])
def test_update_linop_is_the_lincov_update_map(aided, sensor):
    """The engine's LinOp of an update (the AD Jacobian of the Monte Carlo's own update map at the nominal,
    gain from the nominal P̂⁻) is, on the filter's error state δe = E δz, the textbook update
    δe⁺ = (I − K H) δe − K ν with K = P̂⁻ Hᵀ (H P̂⁻ Hᵀ + R)⁻¹; the truth is untouched."""
    cl, fl, res = aided
    eng, act = res.propagator, res.act
    E = aided_nav_error_matrix()[:, act]
    truth = np.concatenate([np.arange(STATE.tslice(b).start, STATE.tslice(b).stop)
                            for b in ("r_i", "v_i", "q_ib", "omega_b", "m")])
    rows_truth = np.searchsorted(act, truth)
    nu = {"star_tracker": "nu_st", "beacon": "nu_bcn"}[sensor]
    js = updates(fl, sensor)
    for j in (js[0], js[len(js) // 2], js[-1]):
        lop = eng.ops[j]
        P = fl.filter_cov.before[j]
        _, H = (np.asarray(v) for v in measurement_function(sensor, cl.ap)(filter_state(fl.z[j]), fl.ops[j].t))
        K = P @ H.T @ np.linalg.inv(H @ P @ H.T + noise_covariance(sensor, cl.ap))
        expect = (np.eye(AIDED_FILTER.nt) - K @ H) @ E
        scale = np.max(np.abs(E @ lop.A))
        np.testing.assert_allclose(E @ lop.A, expect, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(E @ lop.B[:, NOISE.slice(nu)], -K, rtol=0, atol=1e-10 * np.max(np.abs(K)))
        np.testing.assert_allclose(lop.A[rows_truth], np.eye(len(act))[rows_truth], rtol=0, atol=1e-14)
        assert np.max(np.abs(K)) > 0


def test_unavailable_update_is_the_identity(aided):
    _, fl, res = aided
    lost = [j for j in updates(fl, "beacon", False) if fl.ops[j].used]          # below the elevation mask
    for j in lost[:3] + updates(fl, "star_tracker", False)[:3]:
        lop = res.propagator.ops[j]
        np.testing.assert_allclose(lop.A, np.eye(len(res.act)), rtol=0, atol=1e-14)    # (quaternion ⊖ round-off)
        assert not np.any(lop.B)


def test_update_jacobian_matches_central_differences_of_the_operation(aided):
    """Central differences of the update operation itself (with the nominal's P̂⁻ and residuals made
    non-zero by the perturbation) agree with the engine's AD map to 1e-6 relative per column, on the
    coordinates a measurement reads: position, velocity, attitude (truth and estimate), the sensor errors."""
    cl, fl, res = aided
    act = res.act
    pos = {int(i): n for n, i in enumerate(act)}
    f = wrap_all(cl.update_function("beacon"))
    j = updates(fl, "beacon")[60]
    z0, t, P = fl.z[j], fl.ops[j].t, fl.filter_cov.before[j]
    w0 = np.zeros(NOISE.n)
    zp0 = f(z0, w0, t, P, 0, cl.k)[0]
    A = res.propagator.ops[j].A
    cols = [STATE.tslice(b).start + c for b in ("r_i", "v_i", "rh_i", "vh_i", "bcn_range_bias", "h_bcn_rate_bias")
            for c in range(STATE.block(b).tsize)]
    # steps small enough to keep the residuals well inside the gate (P̂ there: ~1 m, ~1 mm/s)
    step = {"r_i": 1e-2, "v_i": 1e-5, "rh_i": 1e-2, "vh_i": 1e-5, "bcn_range_bias": 1e-2, "h_bcn_rate_bias": 1e-5}
    worst = 0.0
    for c in cols:
        name = next(b.name for b in STATE.blocks if STATE.tslice(b.name).start <= c < STATE.tslice(b.name).stop)
        h = step[name]
        e = np.zeros(STATE.nt)
        e[c] = h
        gp = np.asarray(STATE.local(f(np.asarray(STATE.retract(z0, e), float), w0, t, P, 0, cl.k)[0], zp0), float)
        gm = np.asarray(STATE.local(f(np.asarray(STATE.retract(z0, -e), float), w0, t, P, 0, cl.k)[0], zp0), float)
        col = ((gp - gm) / (2 * h))[act]
        ref = A[:, pos[c]]
        worst = max(worst, float(np.max(np.abs(col - ref)) / np.max(np.abs(ref))))
    assert worst <= 1e-6, worst


def test_filter_covariance_equals_true_navigation_error_covariance_at_every_measurement(aided):
    """Seed §2.3.1 with updates: the filter models every error that enters its navigation error, so P̂⁻
    of every delivered measurement equals LinCov's E C Eᵀ there (position, velocity, attitude 1σ), to
    1e-3 relative (6.1e-4 measured, at the first tracker fixes; 7.7e-5 after the pitch-over).  In the
    pitch-over (3–13 s, body rate up to 7.9°/s) no fix is delivered now (tracker blanked, beacon not yet
    at its minimum range); a beacon fix there was within 5e-3 of the attitude (the filter's held gyro
    measurement over a step departs from the map's continuous one), which the bound below keeps."""
    cl, fl, res = aided
    E = aided_nav_error_matrix()[:9, res.act]
    want = set(updates(fl, "star_tracker") + updates(fl, "beacon"))
    got = {}

    def visit(j, F, lop):
        if j in want:
            got[j] = np.sqrt(F.variances_of(E))

    L0 = res.G0 * np.sqrt(res.S0)
    res.propagator.forward(L0[:, np.any(L0 != 0, axis=0)], res.Q, visit)
    p = cl.scenario.profile
    worst, worst_po = 0.0, 0.0
    for j in sorted(want):
        rel = np.abs(np.sqrt(np.diag(fl.filter_cov.before[j])[:9]) / got[j] - 1)
        if p.vertical_rise_s < fl.ops[j].t < p.peg_start_s:
            worst = max(worst, float(np.max(rel[:6])))
            worst_po = max(worst_po, float(np.max(rel[6:])))
        else:
            worst = max(worst, float(np.max(rel)))
    assert worst < 1e-3, worst
    assert worst_po < 5e-3, worst_po


def test_aided_lincov_beats_unaided(aided, lincov_case):
    """The navigation errors at MECO and the insertion altitude 3σ, aided vs unaided (the factors are
    printed in the report; here: aiding must reduce them)."""
    cl, _, res = aided
    s_aid = lincov.summary(cl, res)
    s_un = lincov_case("baseline")[2]
    for q in ("position_m", "attitude_deg"):
        assert s_aid["key_points"]["t_meco"]["nav_error_3sigma"][q][3] < 0.5 * s_un["key_points"]["t_meco"][
            "nav_error_3sigma"][q][3]
    assert s_aid["insertion_3sigma"]["altitude_m"] < 0.5 * s_un["insertion_3sigma"]["altitude_m"]


# own P̂: the batch kernels of the per-sample Joseph P̂⁺ take minutes to compile once per structure (slow)
@pytest.mark.parametrize("own", [pytest.param(False, id="nominal_gains"),
                                 pytest.param(True, id="own_covariance", marks=pytest.mark.slow)])
def test_monte_carlo_batch_equals_single_flights_and_counts_measurements(aided, own):
    """The Monte Carlo's batch walk of the aided plan (its batch kernels; the nominal's gains, or every
    sample's own filter covariance) equals single flights of the same draws through the one Walker; every
    sample counts its measurements: scheduled ≥ delivered ≥ accepted (every component within the gate).

    The beacon is used from 10 km (``sensors.beacon.min_range_m``), where its linearised update holds:
    the gate then rejects about what Gaussian residuals give (measured, not asserted; docs/models.md §3.6)."""
    from symascent.montecarlo.batch import BatchKernels, fly_batch
    from symascent.montecarlo.sampling import draw, max_steps
    cl, fl, _ = aided
    idx = [0, 1, 2]
    kern = BatchKernels(cl, len(idx), own=own)
    assert set(kern.batch_own) == ({"update_star_tracker", "filter_update_star_tracker", "update_beacon",
                                    "filter_update_beacon"} if own else set())
    assert any(k.startswith("filter_") for k in kern.single) == own     # nominal gains: no Joseph kernels compiled
    r = fly_batch(cl, kern, fl, 7, idx)
    assert r.ok.all()
    K = max_steps(cl.scenario)
    gains = {"ekf": fl.filter_cov} if own else {"gains": fl.filter_cov.gains}
    for b, i in enumerate(idx):
        d = draw(cl.scenario, 7, i, K)
        z0 = np.asarray(cl.initial(d.sources, cl.k)).ravel()
        one = simulate.fly(cl, z0, noise=lambda k, d=d: d.noise[min(k, K - 1)], plan=fl.plan, record=False, **gains)
        np.testing.assert_allclose(r.z_key[b, -1], one.z[0], rtol=1e-12, atol=1e-9)
    for name in ("star_tracker", "beacon"):
        c = r.measured[name]
        assert np.all(c[:, 0] >= c[:, 1]) and np.all(c[:, 1] >= c[:, 2])
        assert np.all(c[:, 0] == np.ceil(r.t_meco) - 1)            # one a second while the sample flies
    # the residuals stay linear (the beacon's from its minimum range): the gate rejects a few percent at most
    for name in ("star_tracker", "beacon"):
        c = r.measured[name]
        assert np.all(c[:, 2] >= 0.95 * c[:, 1])


def test_own_covariance_of_an_undispersed_sample_is_the_nominal(aided):
    """A sample without any error or noise flies the nominal, and its own filter covariance — propagated
    with the nominal's transitions, updated by its own (zero-residual) measurements — is the nominal P̂."""
    cl, fl, _ = aided
    from symascent.closedloop.flight import Walker
    from symascent.closedloop.kernels import SingleKernels
    funcs = simulate.numeric_functions(fl.plan)
    wk = Walker(fl.plan, SingleKernels(funcs, cl.design0(), cl.k), lambda k: np.zeros((1, NOISE.n)),
                ekf=fl.filter_cov)
    Z = wk.run(fl.z[0][None])
    np.testing.assert_allclose(Z[0], fl.z[-1], rtol=0, atol=1e-9)
    # the nominal P̂ right after its last update (the walker's own P̂ is not carried past the last update)
    j = max(fl.filter_cov.before)
    op = fl.ops[j]
    want = wrap_all(cl.filter_update_function(op.sensor))(fl.z[j], np.zeros(NOISE.n), op.t, fl.filter_cov.before[j],
                                                           0, cl.k)[0]
    want = want.reshape(AIDED_FILTER.nt, AIDED_FILTER.nt, order="F")
    np.testing.assert_allclose(wk.P[0], want, rtol=0, atol=1e-9 * np.max(np.abs(want)))
    # exactly symmetric through the walk (the batch kernels read each P̂ in either layout: BatchKernels.update_own)
    assert np.array_equal(wk.P[0], wk.P[0].T)
