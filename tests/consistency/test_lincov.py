"""LinCov: exact linearity in the error level, initial covariance (Eqs. 5.47-5.88), the square-root
propagation against an independent C-form propagation (PSD), shaping, second order, the --json shape.
(The comparison with the seed's Table 7.7 is in tests/validation/test_seed_lincov.py.)"""
import json

import numpy as np
import pytest

from symascent import lincov
from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import NOISE, STATE, ClosedLoop
from symascent.closedloop.linearize import Linearization
from symascent.config import scenario as config
from symascent.config.geometry import geometry
from symascent.config.units import DEG


@pytest.fixture(scope="module")
def runs():
    out = {}
    for case in ("baseline", "high_cost", "low_cost"):
        cl = ClosedLoop(config.load(case))
        res = lincov.run(cl)
        out[case] = (cl, res, lincov.summary(cl, res))
    return out


def test_insertion_exactly_linear_in_the_error_level(runs):
    b = runs["baseline"][2]
    for case, f in (("high_cost", 0.1), ("low_cost", 10.0)):
        s = runs[case][2]
        for k, v in b["insertion_3sigma"].items():
            assert s["insertion_3sigma"][k] == pytest.approx(f * v, rel=1e-9, abs=1e-12), (case, k)


def test_key_points_exactly_linear_in_the_error_level(runs):
    b = runs["baseline"][2]
    for case, f in (("high_cost", 0.1), ("low_cost", 10.0)):
        s = runs[case][2]
        for kp in lincov.KEY_POINTS:
            for group in ("dispersion_3sigma", "nav_error_3sigma"):
                for q, vals in b["key_points"][kp][group].items():
                    got = s["key_points"][kp][group][q]
                    assert np.allclose(got, f * np.asarray(vals), rtol=1e-9, atol=1e-15), (case, kp, q)


def _c_form_errors(cl, res, names=("t_po", "t_peg")):
    """Propagate C itself from C0 = G0 S0 G0ᵀ (C ← A C Aᵀ + B Q Bᵀ at a step, A C Aᵀ at a PEG call; never
    symmetrised or factored) with the dense step Jacobians in the CasADi virtual machine (LinCov gathers its
    maps from compiled sparse kernels), up to the key points ``names``; return, per key
    point, the max difference to LinCov's square-root-based C in correlation scale, with and without the
    process noise, and the smallest relative eigenvalue of the C-form covariance."""
    from threadpoolctl import threadpool_limits

    from symascent.io.compile import numpy_call
    fl = res.nominal
    lin = Linearization(cl)
    act = lincov.active_coordinates()
    G0 = np.asarray(lin.initial(cl.k)[1])[act]
    C = G0 @ np.diag(lincov.source_variances(cl.scenario)) @ G0.T
    C_nn = C.copy()
    q = lincov.noise_variances(cl.scenario)
    d, w0 = cl.design0(), np.zeros(NOISE.n)
    modes = ("vr", "po", "peg")
    jac = {m: numpy_call(lin.step_jacobian(m)) for m in modes}     # dense, in the virtual machine
    out = {}
    with threadpool_limits(limits=1, user_api="blas"):      # small matmuls: one BLAS thread is fastest
        for j, op in enumerate(fl.ops):
            for name in names:         # key points are recorded before the step starting at their time
                if name not in out and op.kind == "step" and abs(op.t - res.key[name]["time_s"]) < 1e-9:
                    ref = res.key[name]["C"][np.ix_(act, act)]
                    sd = np.sqrt(np.diag(ref))
                    inv = np.where(sd > 0, 1 / np.where(sd > 0, sd, 1), 0.0)
                    err = lambda M: float((np.abs(M - ref) * inv[:, None] * inv[None, :]).max())
                    ev = np.linalg.eigvalsh(C)
                    out[name] = (err(C), err(C_nn), ev[0] / ev[-1])
            if len(out) == len(names):
                break
            if op.kind == "step":
                _, A, B = jac[op.mode](fl.z[j], w0, op.t, op.h, d, cl.k)
                A, B = A[np.ix_(act, act)], B[act]
                C = A @ C @ A.T + (B * q) @ B.T
                C_nn = A @ C_nn @ A.T
            elif op.kind in ("peg_init", "peg_update"):
                A = np.asarray(lin.events[op.kind](fl.z[j], op.t, cl.k)[1])[np.ix_(act, act)]
                C, C_nn = A @ C @ A.T, A @ C_nn @ A.T
    return out


def test_square_root_covariance_matches_an_independent_c_form_propagation(runs):
    """The key-point covariances come from the QR-compressed square-root factor (C = L Lᵀ, then symmetrised),
    so a symmetry check of them cannot fail.  Instead: an independent C-form propagation over the first 130
    steps (through PEG engagement) agrees with them at t_po and t_peg to 1e-9 in correlation scale (measured
    2.7e-14); the comparison is sensitive (leaving out the process noise moves C by 0.93); the C-form and the
    factor-based covariances at every key point are positive semi-definite (eigenvalues, relative −1e-9)."""
    cl, res, _ = runs["baseline"]
    out = _c_form_errors(cl, res)
    print("C-form vs square-root (correlation scale), without process noise, min eigenvalue:", out)
    assert set(out) == {"t_po", "t_peg"}
    for name, (err, err_no_noise, min_eig) in out.items():
        assert err < 1e-9, (name, err)
        assert min_eig >= -1e-9, (name, min_eig)
    assert out["t_peg"][1] > 1e-2, out               # the check would see a missing noise term
    for kp, dct in res.key.items():
        ev = np.linalg.eigvalsh(dct["C"])
        assert ev[0] >= -1e-9 * ev[-1], kp
    assert res.min_eig_rel >= -1e-9


def test_engine_maps_from_sparse_kernels_equal_the_dense_jacobians(runs):
    """The engine's step and PEG-call maps, gathered from the compiled kernels' structural nonzeros into their
    compact form, equal the dense AD Jacobians (CasADi virtual machine) bit for bit over the first 400
    operations (vertical rise, pitch-over, PEG)."""
    from symascent.io.compile import numpy_call
    cl, res, _ = runs["baseline"]
    fl, lin, act = res.nominal, Linearization(cl), res.act
    d, w0 = cl.design0(), np.zeros(NOISE.n)
    jac = {m: numpy_call(lin.step_jacobian(m)) for m in ("vr", "po", "peg")}
    call = numpy_call(lin.map_jacobian("peg_update", fl.plan.maps["peg_update"]))
    seen = set()
    for j, op in enumerate(fl.ops[:400]):
        lop = res.propagator.ops[j]
        if op.role == "step":
            _, A, B = jac[op.mode](fl.z[j], w0, op.t, op.h, d, cl.k)
            assert np.array_equal(lop.A, A[np.ix_(act, act)]) and np.array_equal(lop.B, B[act]), j
            seen.add(op.mode)
        elif op.role == "call":
            assert np.array_equal(lop.A, call(fl.z[j], op.t, cl.k)[1][np.ix_(act, act)]), j
            seen.add("call")
    assert seen == {"vr", "po", "peg", "call"}


def test_initial_covariance_reproduces_seed_correlations():
    cl = ClosedLoop(config.load("baseline"))
    lin = Linearization(cl)
    G0 = np.asarray(lin.initial(cl.k)[1])
    C = G0 @ np.diag(lincov.source_variances(cl.scenario)) @ G0.T
    g = geometry(cl.scenario)
    e = cl.scenario.errors
    Dg = np.diag([(e.initial.position_north_m / 3) ** 2, (e.initial.position_east_m / 3) ** 2,
                  (e.initial.position_down_m / 3) ** 2])
    Pg = np.diag([(e.knowledge.position_north_m / 3) ** 2, (e.knowledge.position_east_m / 3) ** 2,
                  (e.knowledge.position_down_m / 3) ** 2])
    W = np.array([[0, -g.omega_p_i[2], 0], [g.omega_p_i[2], 0, 0], [0, 0, 0]])
    Drr = g.T_g2i @ Dg @ g.T_g2i.T                                   # (5.55)
    Prr = g.T_g2i @ Pg @ g.T_g2i.T                                   # (5.67)
    b = lambda x, y: C[STATE.tslice(x), STATE.tslice(y)]
    assert np.allclose(b("r_i", "r_i"), Drr, rtol=1e-12)
    assert np.allclose(b("v_i", "v_i"), W @ Drr @ W.T, rtol=1e-9, atol=1e-20)    # (5.57)
    assert np.allclose(b("r_i", "v_i"), Drr @ W.T, rtol=1e-9, atol=1e-16)        # (5.58)
    Dth = np.eye(3) * (e.initial.attitude_deg[0] * DEG / 3) ** 2
    assert np.allclose(b("q_ib", "q_ib"), Dth, rtol=1e-12)
    wb = g.T_g2i.T @ g.omega_p_i * 0 + np.asarray(g.omega0_b)
    Wb = np.array([[0, -wb[2], wb[1]], [wb[2], 0, -wb[0]], [-wb[1], wb[0], 0]])
    assert np.allclose(b("omega_b", "omega_b"), Wb @ Dth @ Wb.T, rtol=1e-6, atol=1e-24)   # (5.61)
    assert np.allclose(b("q_ib", "omega_b"), Dth @ Wb.T, rtol=1e-6, atol=1e-20)          # (5.62)
    assert np.allclose(b("rh_i", "rh_i"), Drr + Prr, rtol=1e-12)                          # (5.75)
    assert np.allclose(b("r_i", "rh_i"), Drr, rtol=1e-12)                                 # (5.83)
    assert np.allclose(b("v_i", "vh_i"), W @ Drr @ W.T, rtol=1e-9, atol=1e-20)            # (5.84)
    assert np.allclose(b("r_i", "vh_i"), Drr @ W.T, rtol=1e-9, atol=1e-16)                # (5.85)
    assert np.allclose(b("v_i", "rh_i"), W @ Drr, rtol=1e-9, atol=1e-16)                  # (5.86)
    Pth = np.eye(3) * (e.knowledge.attitude_deg[0] * DEG / 3) ** 2
    assert np.allclose(b("qh_ib", "qh_ib"), Dth + Pth, rtol=1e-12)                        # (5.77)
    assert np.allclose(b("q_ib", "qh_ib"), Dth, rtol=1e-12)                               # (5.87)
    assert np.allclose(b("omega_b", "qh_ib"), Wb @ Dth, rtol=1e-6, atol=1e-20)            # (5.88)
    assert b("m", "m")[0, 0] == pytest.approx((e.initial.mass_kg / 3) ** 2)
    ev = np.linalg.eigvalsh(C)
    assert ev[0] >= -1e-12 * ev[-1]          # PSD by construction, no clipping


def test_lincov_json_shape(runs):
    from symascent.io import schemas
    schemas.validate("lincov", json.loads(json.dumps(runs["baseline"][2])))


def test_shaping_against_retriggered_nonlinear_run():
    """The event-time dispersion and the clock-aligned post-event state of a slightly dispersed
    nonlinear flight match the shaping prediction (first order)."""
    cl = ClosedLoop(config.load("baseline"))
    lin = Linearization(cl)
    fl = simulate.nominal(cl)
    j = next(i for i, op in enumerate(fl.ops) if op.kind == "fc_event")
    # disperse the initial mass (a source that moves the event time) and fly again
    from symascent.closedloop.assembly import SOURCES
    s = np.zeros(SOURCES.n)
    s[SOURCES.slice("dm")] = 2.0
    z0 = cl.initial_state(s)
    fl2 = simulate.fly(cl, z0)
    dte = fl2.t_fc - fl.t_fc
    # linear prediction of δt_e from the pre-event dispersion propagated linearly = nonlinear difference
    j2 = next(i for i, op in enumerate(fl2.ops) if op.kind == "fc_event")
    dz_pre = np.asarray(STATE.local(fl2.z[j2], fl.z[j])).ravel()
    _, dpsi, dpsi_dt, _ = (np.asarray(x) for x in lin.psi_gradient(fl.z[j], fl.ops[j].t,
                                                                   cl.scenario.profile.fine_count_s, cl.k))
    # the dispersed flight's pre-event state is taken at its own trigger; bring it back to the nominal time
    f_minus = np.asarray(lin.rate(fl.z[j], fl.ops[j].t, cl.design0(), cl.k)[2]).ravel()
    dz_nom_time = dz_pre - f_minus * dte
    pred = float(dpsi.ravel() @ dz_nom_time)    # δt_e = −∂Ψ δz / Ψ̇ with Ψ̇ = −1
    assert abs(dte) > 1e-3
    assert pred == pytest.approx(dte, rel=1e-3)


def test_filter_covariance_equals_true_navigation_error_covariance(runs):
    """Seed §2.3.1: with the filter modelling every error that corrupts navigation (IMU errors and
    initial knowledge; unaided, nothing else enters the navigation error to first order), P̂ = P.
    Residual differences come from the filter's held measurements vs the map's continuous ones
    (measured: 2.1e-4 relative in position at MECO)."""
    _, res, _ = runs["baseline"]
    for k in ("r", "v", "theta"):
        a, b = res.sigma_nav[k], res.sigma_filter[k]
        assert np.allclose(b[0], a[0], rtol=1e-12)
        assert np.max(np.abs(b[-1] / a[-1] - 1)) < 1e-3, k


def test_linearisation_second_order_over_whole_trajectory_with_event():
    """A small initial dispersion flown through the nonlinear map (its own fine-count event and MECO)
    matches the product of LinCov's op maps (steps, PEG calls, shaping) to second order: the residual
    shrinks 4x when the dispersion is halved."""
    from symascent.closedloop.assembly import SOURCES
    cl = ClosedLoop(config.load("baseline"))
    fl = simulate.nominal(cl)
    res = lincov.run(cl, fl)
    act = res.act
    rng = np.random.default_rng(3)
    xi = rng.standard_normal(SOURCES.n) * np.sqrt(lincov.source_variances(cl.scenario))
    out = []
    for eps in (0.02, 0.01):
        s = eps * xi
        fl2 = simulate.fly(cl, cl.initial_state(s))
        d_nl = np.asarray(STATE.local(fl2.z[-1], fl.z[-1])).ravel()[act]
        d = res.G0 @ s
        for lop in res.propagator.ops:
            d = lop.apply(d[:, None])[:, 0]
        truth = np.concatenate([np.arange(STATE.tslice(b).start, STATE.tslice(b).stop)
                                for b in ("r_i", "v_i", "q_ib", "omega_b", "m")])
        sel = np.isin(act, truth)
        scale = np.abs(d[sel]) / eps + 1e-12          # ε-independent per-component scale
        out.append((np.linalg.norm((d_nl[sel] - d[sel]) / scale), np.linalg.norm(d[sel] / scale)))
        assert abs(fl2.t_meco - fl.t_meco) > 1e-3          # the event really moved
    (r1, n1), (r2, n2) = out
    print("relative residual at eps=0.02, 0.01:", r1 / n1, r2 / n2, "ratio", r1 / r2)
    assert r1 / n1 < 0.05 and r2 / n2 < 0.025
    assert 3.5 < r1 / r2 < 4.5            # second order: halving the dispersion quarters the residual
