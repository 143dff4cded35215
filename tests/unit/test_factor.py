"""The parameters' block form of the square-root sweep (lincov/factor.py) carries the same covariance as the
dense square-root sweep L ← qr([A L, B Q^½]) through steps, maps and events, keeps the parameter block
diagonal, and puts every coordinate that breaks the form among the others."""
import numpy as np
import pytest

from symascent.lincov.engine import LinOp
from symascent.lincov.factor import Factor, Structure, StructuredOp, noise_reach, split

NA, NX, NW = 14, 5, 12         # coordinates 0..4 dynamic, 5..13 parameters; noise 0..3 into x, 4..8 parameters


def _ops(rng, n_steps=12, unit_calls=True):
    ops = []
    for k in range(n_steps):
        A = np.diag(1.0 - 1e-4 * rng.random(NA))
        A[:NX] = rng.standard_normal((NX, NA)) * 0.3       # x rows depend on everything
        A[:NX, :NX] += np.eye(NX)
        B = np.zeros((NA, NW))
        B[:NX, :4] = rng.standard_normal((NX, 4))
        for i, ch in zip(range(NX, NX + 5), range(4, 9)):   # one own channel for parameters 5..9
            B[i, ch] = 1e-3 * (1 + rng.random())
        ops.append(LinOp(A, B))
        C = np.eye(NA)                                       # a guidance-call-like map: two x rows only
        C[3] = rng.standard_normal(NA)
        C[1, 7] = 0.5
        if not unit_calls:
            C[0, 0] = 0.9
        ops.append(LinOp(C))
    return ops


def _L0(rng):
    L = np.zeros((NA, 20))
    L[:NX, :8] = rng.standard_normal((NX, 8))
    for n, i in enumerate(range(NX, NA)):                   # each parameter its own source, also into x
        L[i, 8 + n] = 1.0 + rng.random()
        L[n % NX, 8 + n] = 0.2
    return L


def _dense(ops, L, Q):
    sq = np.sqrt(Q)
    for lop in ops:
        L = lop.apply(L)
        if lop.B is not None:
            L = np.linalg.qr(np.hstack([L, lop.B * sq]).T, mode="r").T
    return L


@pytest.mark.parametrize("unit_calls", [True, False])
def test_block_sweep_equals_the_dense_square_root_sweep(unit_calls):
    rng = np.random.default_rng(4)
    ops, L0 = _ops(rng, unit_calls=unit_calls), _L0(rng)
    Q = np.full(NW, 0.7)
    st = Structure(ops, L0, Q)
    assert np.flatnonzero(st.cmask).tolist() == list(range(NX, NA))
    F = Factor.from_dense(L0, st.cmask)
    assert np.allclose(F.dense() @ F.dense().T, L0 @ L0.T, rtol=0, atol=1e-14)
    for lop in ops:
        StructuredOp(lop, st).apply(F)
    C, Cd = F.dense() @ F.dense().T, (lambda L: L @ L.T)(_dense(ops, L0, Q))
    scale = np.sqrt(np.outer(np.diag(Cd), np.diag(Cd)))
    assert np.max(np.abs(C - Cd) / scale) < 1e-12
    np.testing.assert_allclose(F.variances(), np.diag(Cd), rtol=1e-12)
    M = rng.standard_normal((3, NA))
    np.testing.assert_allclose(F.variances_of(M), np.diag(M @ Cd @ M.T), rtol=1e-12)
    Cpp = C[NX:, NX:]
    assert np.count_nonzero(Cpp - np.diag(np.diag(Cpp))) == 0          # the parameter block stays diagonal


def test_coordinates_that_break_the_form_are_carried_with_the_others():
    rng = np.random.default_rng(5)
    ops, L0 = _ops(rng), _L0(rng)
    Q = np.full(NW, 0.7)
    nzq = np.flatnonzero(Q > 0)
    A = np.eye(NA)
    A[6, 9] = 0.1                                            # parameter 6 now depends on parameter 9
    B = np.zeros((NA, NW))
    B[10, 9], B[11, 9] = 1.0, 1.0                            # one channel into parameters 10 and 11
    B[12, 10], B[12, 11] = 1.0, 1.0                          # two channels into parameter 12
    ops = ops + [LinOp(A, B)]
    L0[13, 0] = 0.3                                          # parameter 13: a second initial column
    c = split(ops, L0, noise_reach(ops, nzq))
    assert not c[[6, 10, 11, 12, 13]].any() and c[[5, 7, 8, 9]].all()
    st = Structure(ops, L0, Q)
    F = Factor.from_dense(L0, st.cmask)
    for lop in ops:
        StructuredOp(lop, st).apply(F)
    Ld = _dense(ops, L0, Q)
    np.testing.assert_allclose(F.variances(), (Ld * Ld).sum(axis=1), rtol=1e-12)
