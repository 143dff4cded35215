"""Monte Carlo: reproducibility (workers, batching, resume), failure isolation, sources reach the model,
zero uncertainty = nominal, and a small-N LinCov-vs-MC agreement with a fractional-error tolerance.
(The CLI, --rerun, compare and Dask tests are in tests/integration/test_cli_montecarlo.py.)"""

import numpy as np
import pytest

from symascent import lincov, montecarlo
from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import SOURCES, STATE, ClosedLoop, imu_measurements
from symascent.config import scenario as config
from symascent.truth import errors as truth_errors

SC = config.load("baseline")


def same(a, b):
    for k in ("ok", "t_fc", "t_meco", "z_key", "sources"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_identical_with_one_and_two_workers_and_any_batching():
    a = montecarlo.run(SC, 6, 5, batch=3, workers=1)
    b = montecarlo.run(SC, 6, 5, batch=3, workers=2)
    c = montecarlo.run(SC, 6, 5, batch=6, workers=1)
    same(a, b)
    same(a, c)


def test_resume_after_interruption_gives_the_uninterrupted_result(tmp_path):
    full = montecarlo.run(SC, 6, 9, batch=2, out=tmp_path / "a")
    # an interrupted run: the last batch never finished (batch files are written atomically)
    montecarlo.run(SC, 6, 9, batch=2, out=tmp_path / "b")
    (tmp_path / "b" / "mc_batches" / "batch_00002.npz").unlink()
    resumed = montecarlo.run(SC, 6, 9, batch=2, out=tmp_path / "b", resume=True)
    same(full, resumed)
    with pytest.raises(ValueError, match="different run"):
        montecarlo.run(SC, 6, 10, batch=2, out=tmp_path / "b", resume=True)


def test_forced_failure_is_isolated_and_reported():
    clean = montecarlo.run(SC, 4, 3, batch=4)
    bad = montecarlo.run(SC, 4, 3, batch=4, force_fail=(2,))
    assert not bad["ok"][2] and "non-finite" in bad["reason"][2]
    keep = [0, 1, 3]
    np.testing.assert_array_equal(bad["z_key"][keep], clean["z_key"][keep])
    cl = ClosedLoop(SC)
    st = montecarlo.statistics(cl, simulate.nominal(cl), bad, 3)
    assert st.n_failed == 1 and st.n_samples == 4


def test_drawn_accelerometer_bias_reaches_the_measurements():
    cl = ClosedLoop(SC)
    d = montecarlo.draw(SC, 4, 7, 10)
    z0 = cl.initial_state(d.sources)
    s_nb = d.sources.copy()
    s_nb[SOURCES.slice("p_acc_bias")] = 0.0
    z0_nb = cl.initial_state(s_nb)
    w0 = np.zeros(cl.step_function("vr").size1_in(1))
    a, _ = imu_measurements(cl, z0, w0, 0.0, "vr", cl.design0())
    a_nb, _ = imu_measurements(cl, z0_nb, w0, 0.0, "vr", cl.design0())
    b = d.sources[SOURCES.slice("p_acc_bias")]
    sf = d.sources[SOURCES.slice("p_acc_sf")]
    assert np.linalg.norm(b) > 0
    np.testing.assert_allclose(np.asarray(a).ravel() - np.asarray(a_nb).ravel(), (1 + sf) * b, rtol=1e-9, atol=1e-15)
    # and the flown sample carries that bias to MECO: a Gauss-Markov process with τ = 1e8 s wanders
    # by about σ·sqrt(2 t/τ) (0.26 % of σ at MECO) from its drawn initial value
    r = montecarlo.run_batch(SC, 4, [7], 1)
    zb = r["z_key"][0, -1][STATE.slice("acc_bias")]
    es = next(e for e in truth_errors.error_states(SC) if e.name == "acc_bias")
    walk = es.sigma * np.sqrt(2 * r["t_meco"][0] / es.tau_s)
    assert np.all(np.abs(zb - b) <= 5 * walk)
    assert np.all(np.abs(zb - b) < 0.05 * np.abs(b))


def test_zero_uncertainty_samples_equal_the_nominal():
    sc0 = SC.replace(**{"errors.scale": 0.0})
    data = montecarlo.run(sc0, 3, 1, batch=3)
    cl = ClosedLoop(sc0)
    fl = simulate.nominal(cl)
    for i in range(3):
        np.testing.assert_allclose(data["z_key"][i, -1], fl.z[-1], rtol=1e-12, atol=1e-9)
        assert data["t_meco"][i] == pytest.approx(fl.t_meco, abs=1e-12)


def test_small_n_agreement_with_lincov_within_fractional_error():
    N = 64
    data = montecarlo.run(SC, N, 2024, batch=32)
    cl = ClosedLoop(SC)
    fl = simulate.nominal(cl)
    mc = montecarlo.statistics(cl, fl, data, 2024)
    lc = lincov.summary(cl, lincov.run(cl, fl))
    eps = montecarlo.fractional_error(N)      # 8.9 % for N = 64 (seed Eq. 7.3)
    tol = 3.5 * eps                           # a LinCov off by a factor 1.5 or more fails
    for k, v in lc["insertion_3sigma"].items():
        m = mc.insertion_3sigma[k]
        assert abs(m - v) / v <= tol, (k, m, v, tol)
    for kp in ("t_peg", "t_meco"):
        for q in ("position_m", "velocity_mps", "attitude_deg"):
            m = mc.key_points[kp]["dispersion_3sigma"][q][-1]
            v = lc["key_points"][kp]["dispersion_3sigma"][q][-1]
            assert abs(m - v) / v <= tol, (kp, q, m, v)
