"""Batched evaluation of the linear maps (io/compile.numpy_map_rows, lincov/engine.OpBatch, the block form's
StructuredOp.batch) gives the numbers of one evaluation an operation, bit for bit: the same LinOps, the same
block-form arrays in the same memory layout (BLAS rounds a transposed layout differently) and so the same
forward sweep."""
import casadi as ca
import numpy as np

from symascent.io.compile import numpy_map_rows, numpy_views
from symascent.lincov.engine import LinOp, SparseGather
from symascent.lincov.factor import Factor, Structure, StructuredOp, noise_reach, structured_ops

NA, NX, NW = 14, 5, 12         # as tests/unit/test_factor.py: coordinates 0..4 dynamic, 5..13 parameters


def _kernel() -> ca.Function:
    """(z, t, k) → (z⁺, A, B) with a step's structure: sparse x rows, a diagonal elsewhere, noise into x and
    one own channel for parameters 5..9; values vary with (z, t)."""
    z, t, k = ca.SX.sym("z", NA), ca.SX.sym("t"), ca.SX.sym("k", 2)
    A = ca.SX(NA, NA)
    for i in range(NA):
        A[i, i] = 1.0 - 1e-4 * (1.0 + ca.sin(z[i] + t))
    for r in range(NX):
        for c in range(NA):
            if (r + c) % 3:                                  # a structural zero every third entry
                A[r, c] = A[r, c] + 0.3 * ca.cos(z[r] * c + t) * k[0]
    B = ca.SX(NA, NW)
    for r in range(NX):
        for c in range(4):
            B[r, c] = ca.sin(z[r] + c * t)
    for i, ch in zip(range(NX, NX + 5), range(4, 9)):
        B[i, ch] = 1e-3 * (1.0 + z[i] ** 2) * k[1]
    return ca.Function("step", [z, t, k], [z + t, A, B])


def test_map_rows_equals_one_call_an_evaluation():
    f = _kernel()
    rng = np.random.default_rng(1)
    n, k = 37, np.array([1.1, 0.9])                         # 37: chunks of 16 and a remainder
    Z, T = rng.standard_normal((n, NA)), rng.random(n)
    outs = numpy_map_rows(f, n, Z, T, k, chunk=16, trailing_zero=True)
    one = numpy_views(f, sparse=True)
    for e in range(n):
        for o, ref in zip(outs, one(Z[e], T[e], k)):
            assert np.array_equal(o[e], ref)                 # the nonzeros, then the trailing zero


def test_op_batch_gives_the_single_evaluation_maps_and_sweep():
    f = _kernel()
    rng = np.random.default_rng(2)
    n, k = 23, np.array([1.1, 0.9])
    Z, T = rng.standard_normal((n, NA)), rng.random(n)
    batch = SparseGather(f, np.arange(NA), b_out=2).batch(n, Z, T, k)
    ops = batch.linops()
    dense = ca.Function("dense", f.sx_in(), [ca.densify(o) for o in f.call(f.sx_in())])
    ref = [LinOp(*(np.array(x) for x in dense(Z[e], T[e], k)[1:])) for e in range(n)]
    for lop, r in zip(ops, ref):
        assert np.array_equal(lop.A, r.A) and np.array_equal(lop.B, r.B) and lop.unit == r.unit
    L0 = np.zeros((NA, 20))
    L0[:NX, :8] = rng.standard_normal((NX, 8))
    for m, i in enumerate(range(NX, NA)):
        L0[i, 8 + m] = 1.0 + rng.random()
    Q = np.full(NW, 0.7)
    assert np.array_equal(noise_reach(ops, np.arange(NW)), noise_reach(ref, np.arange(NW)))
    st = Structure(ops, L0, Q)
    sweeps = []
    for sops in (structured_ops(ops, st, window=7), [StructuredOp(r, st) for r in ref]):
        F = Factor.from_dense(L0, st.cmask)
        for so in sops:
            so.apply(F)
        sweeps.append(F)
    for name in StructuredOp.__slots__:
        a, b = getattr(next(structured_ops(ops, st)), name, None), getattr(StructuredOp(ref[0], st), name, None)
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, b) and a.strides == b.strides, name
    a, b = sweeps
    assert np.array_equal(a.s, b.s) and np.array_equal(a.Lc, b.Lc) and np.array_equal(a.Lx, b.Lx)
    assert np.array_equal(a.variances_x(np.arange(NX)), a.variances()[a.x])
