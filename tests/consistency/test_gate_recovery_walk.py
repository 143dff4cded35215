"""The gate-recovery rule in the one Walker (``sensors.gate_recovery_after``): a sample whose attitude
estimate starts far outside the star tracker's gate (an injected 1000″ error about the tracker's x axis,
8σ of the predicted residual) is locked out without the rule (every fix rejected), and with it is
rejected ``n`` times, then forced (the gate-recovery count is flight-software memory of the walk, beside
the state) and corrected (with the sample's own P̂; with the nominal gains in part); the counts the
Monte Carlo reports say so.  A batch of one on the CasADi VM over
the first 3.5 s (tracker fixes at 1, 2, 3 s), both filter modes."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import NOISE, STATE
from symascent.closedloop.flight import Walker
from symascent.closedloop.kernels import SingleKernels
from symascent.config.units import ARCSEC
from symascent.math import quaternion as qt


@pytest.fixture(scope="module")
def aided(lincov_case):
    cl, res, _ = lincov_case("baseline_aided")
    return cl, res.nominal


def walk(cl, fl, after: int, own: bool):
    plan = dataclasses.replace(fl.plan, measurements=tuple(dataclasses.replace(me, recover_after=after)
                                                            for me in fl.plan.measurements))
    z0 = fl.z[0].copy()
    qh = STATE.slice("qh_ib")
    z0[qh] = qt.qmul(qt.qexp(np.array([1000.0 * ARCSEC, 0.0, 0.0])), z0[qh])    # body x = tracker x
    mode = {"ekf": fl.filter_cov} if own else {"gains": fl.filter_cov.gains}
    wk = Walker(plan, SingleKernels(simulate.numeric_functions(plan), cl.design0(), cl.k),
                lambda k: np.zeros((1, NOISE.n)), max_steps=int(round(3.5 / plan.dt_s)), **mode)
    Z = wk.run(z0[None])
    err = qt.qlog(qt.qmul(Z[0, STATE.slice("q_ib")], qt.qinv(Z[0, qh])))
    return wk.ws, np.abs(np.asarray(err, float)) / ARCSEC


@pytest.mark.parametrize("own", [False, True], ids=["nominal_gains", "own_covariance"])
def test_locked_out_without_recovery_forced_with_it(aided, own):
    cl, fl = aided
    ws, err = walk(cl, fl, 0, own)
    c = ws.measured["star_tracker"][0]
    assert c.tolist() == [3, 3, 0, 0]                    # scheduled, delivered, accepted, forced
    assert ws.rejected["star_tracker"][0].tolist() == [3, 0, 0]
    assert err[0] > 900.0                                # uncorrected
    for after in (1, 2):
        ws, err = walk(cl, fl, after, own)
        c = ws.measured["star_tracker"][0]
        if own:
            # rejected `after` times, then forced with the sample's own P̂ (still the prior: K ≈ 1), then good;
            # the forced fix counts as accepted (every component used).  What is left (~30″) is in the
            # tracker-error estimates' share of the correction
            assert c.tolist() == [3, 3, 3 - after, 1], (after, c)
            assert ws.rejected["star_tracker"][0].tolist() == [0, 0, 0]
            assert err.max() < 50.0, (after, err)
        else:
            # the nominal gain (from the nominal's P̂, already shrunk by the nominal's earlier fixes) corrects
            # a part only: 1 s rejected, 2 s forced (→ 514″), 3 s rejected again (after = 1); or 1, 2 s
            # rejected and 3 s forced (→ 676″; after = 2)
            assert c.tolist() == [3, 3, 1, 1], (after, c)
            assert ws.rejected["star_tracker"][0].tolist() == [1 if after == 1 else 0, 0, 0]
            assert 400.0 < err[0] < 700.0, (after, err)
