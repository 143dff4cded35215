"""The gate-recovery rule of the navigation filter (``sensors.gate_recovery_after``): after n fixes of a sensor
rejected in a row (per residual component) the next delivered fix is used without the gate and the count
restarts.  The forced update itself (:func:`symascent.fsw.ekf.update` with ``force``, the flight software's
update map) and the counting rule (:func:`~symascent.fsw.ekf.recovery_force`,
:func:`~symascent.fsw.ekf.count_rejections`) on injected outlier sequences."""
from __future__ import annotations

import numpy as np
import pytest

from symascent.config import scenario as config
from symascent.config.geometry import geometry
from symascent.fsw import ekf
from symascent.fsw.aiding import aiding_params, noise_covariance
from symascent.fsw.filtercov import AIDED_FILTER, measurement_function, update_function
from symascent.math import quaternion as qt


@pytest.fixture(scope="module")
def ap():
    return aiding_params(config.load("baseline_aided"))


def state_and_covariance(seed: int = 2):
    """A mid-ascent filter state and a full, well-conditioned P̂ (1σ ~50 m, 0.5 m/s, 1e-5 otherwise)."""
    sc = config.load("baseline_aided")
    g = geometry(sc)
    rng = np.random.default_rng(seed)
    up = g.r0_i / np.linalg.norm(g.r0_i)
    east = np.cross(g.omega_p_i / np.linalg.norm(g.omega_p_i), up)
    east /= np.linalg.norm(east)
    x = {"r_i": g.r0_i + 8e3 * up + 4e4 * east, "v_i": 600.0 * east + 40.0 * up,
         "q_ib": qt.qmul(qt.qexp(np.array([0.1, -0.9, 0.05])), g.q0_ib)}
    for b in AIDED_FILTER.blocks[3:]:
        x[b.name] = 1e-5 * rng.standard_normal(b.size)
    s = np.full(AIDED_FILTER.nt, 1e-5)
    s[AIDED_FILTER.tslice("r_i")] = 50.0
    s[AIDED_FILTER.tslice("v_i")] = 0.5
    A = rng.standard_normal((AIDED_FILTER.nt, AIDED_FILTER.nt))
    P = (A @ A.T / AIDED_FILTER.nt + 0.5 * np.eye(AIDED_FILTER.nt)) * np.outer(s, s)
    return np.asarray(AIDED_FILTER.pack(x), float), P


def test_forced_component_gives_the_ungated_update(ap):
    """A beacon range 10σ off its prediction: force 0 drops it (the range-rate-only update, accepted 0,
    used (0, 1)); force (1, 0) uses it (the gate's own verdict still (0, 1)) — the update is exactly the
    ungated one (K = P̂ Hᵀ S⁻¹ on both components, Joseph P̂⁺), accepted 1, used (1, 1); a forced sensor
    without data is still not used."""
    f = update_function("beacon", ap)
    x0, P = state_and_covariance()
    y_pred, H = (np.asarray(v) for v in measurement_function("beacon", ap)(x0, 10.0))
    R = noise_covariance("beacon", ap)
    S = H @ P @ H.T + R
    sd = np.sqrt(np.diag(S))
    res = np.array([10.0 * sd[0], 0.5 * sd[1]])
    y = y_pred.ravel() + res
    xp, Pp, acc, r, _, used, passed = f(x0, P, y, 1.0, 10.0, np.zeros(2))
    assert float(acc) == 0.0 and np.asarray(used).ravel().tolist() == [0.0, 1.0]
    assert np.asarray(passed).ravel().tolist() == [0.0, 1.0]
    h1 = H[1:2]
    k1 = P @ h1.T / S[1, 1]
    np.testing.assert_allclose(np.asarray(xp).ravel(), np.asarray(AIDED_FILTER.retract(x0, (k1 * res[1]).ravel()),
                                                                  float), rtol=1e-12, atol=1e-9)
    xf, Pf, accf, _, _, usedf, passedf = f(x0, P, y, 1.0, 10.0, np.array([1.0, 0.0]))
    assert float(accf) == 1.0 and np.asarray(usedf).ravel().tolist() == [1.0, 1.0]
    assert np.asarray(passedf).ravel().tolist() == [0.0, 1.0]          # the gate's verdict: a forced acceptance
    K = P @ H.T @ np.linalg.inv(S)
    np.testing.assert_allclose(np.asarray(xf).ravel(), np.asarray(AIDED_FILTER.retract(x0, K @ res), float),
                               rtol=1e-12, atol=1e-8)
    np.testing.assert_allclose(np.asarray(Pf), ekf.joseph(P, K, H, R), rtol=1e-9, atol=1e-12 * np.max(np.abs(P)))
    # the same update as a gate that lets everything through
    dx_open, P_open, acc_open, _, _, _ = ekf.update(P, H, R, res, 1.0, np.inf)
    np.testing.assert_allclose(np.asarray(Pf), P_open, rtol=1e-9, atol=1e-12 * np.max(np.abs(P)))
    assert acc_open == 1.0
    # the numeric ekf.update agrees: force 0 rejects, force 1 uses
    _, _, a0, _, m0, _ = ekf.update(P, H, R, res, 1.0, 3.0, np.zeros(2))
    dx1, _, a1, _, m1, _ = ekf.update(P, H, R, res, 1.0, 3.0, np.array([1.0, 0.0]))
    assert (a0, list(m0), a1, list(m1)) == (0.0, [0.0, 1.0], 1.0, [1.0, 1.0])
    np.testing.assert_allclose(dx1, dx_open, rtol=1e-12)
    # no data: nothing used, forced or not
    xn, Pn, accn, _, _, usedn, _ = f(x0, P, y, 0.0, 10.0, np.ones(2))
    assert float(accn) == 0.0 and not np.asarray(usedn).any()
    np.testing.assert_array_equal(np.asarray(xn).ravel(), x0)
    np.testing.assert_array_equal(np.asarray(Pn), P)


def test_recovery_force_and_count():
    assert ekf.recovery_force(np.array([0, 1, 2, 5]), 2).tolist() == [0.0, 0.0, 1.0, 1.0]
    assert ekf.recovery_force(np.array([0, 1, 2, 5]), 0).tolist() == [0.0] * 4      # 0: never
    rej = np.array([[0, 3], [1, 1]])
    # sample 0 delivered: component 0 rejected (+1), component 1 used (reset); sample 1 not delivered: kept
    out = ekf.count_rejections(rej, np.array([True, False]), np.array([[0.0, 1.0], [0.0, 0.0]]))
    assert out.tolist() == [[1, 0], [1, 1]]


def scalar_filter(after: int, offset_sigma: float, n_fix: int, blank=()):
    """A one-state filter whose estimate starts ``offset_sigma`` prior σ off the truth, with noise-free
    direct fixes (H = 1) every step except at ``blank``, gated at 3σ with the recovery rule: per fix, the
    (used, forced) flags and the error after it."""
    P = np.array([[1.0]])
    H, R = np.array([[1.0]]), np.array([[0.01]])
    err, rej, hist = offset_sigma, np.zeros(1, int), []
    for k in range(n_fix):
        delivered = k not in blank
        F = ekf.recovery_force(rej, after)
        dx, Pn, _, _, m, _ = ekf.update(P, H, R, np.array([err]), 1.0 if delivered else 0.0, 3.0, F)
        err -= float(np.asarray(dx).ravel()[0])
        P = Pn if delivered else P
        rej = ekf.count_rejections(rej, delivered, m)
        hist.append((bool(m[0] > 0.5), bool(delivered and F[0] > 0.5), err))
    return hist


def test_counting_rule_on_an_injected_outlier_sequence():
    """An estimate 4σ off (residual 4σ of S = P + R ≈ P): without recovery every fix is rejected for good
    (locked out); with recovery after 2 the fixes 1, 2 are rejected, 3 is forced (and corrects it), and the
    later ones pass the gate; a blanked fix in between neither counts nor resets."""
    locked = scalar_filter(0, 4.0, 6)
    assert [u for u, _, _ in locked] == [False] * 6 and locked[-1][2] == 4.0
    rec = scalar_filter(2, 4.0, 6)
    assert [(u, f) for u, f, _ in rec] == [(False, False), (False, False), (True, True)] + [(True, False)] * 3
    assert abs(rec[2][2]) < 0.1 * 4.0
    blanked = scalar_filter(2, 4.0, 6, blank=(1,))
    assert [(u, f) for u, f, _ in blanked] == [(False, False), (False, False), (False, False), (True, True),
                                                (True, False), (True, False)]
    once = scalar_filter(1, 4.0, 3)
    assert [(u, f) for u, f, _ in once] == [(False, False), (True, True), (True, False)]
