"""The C serial map (symascent.io.cmap) against CasADi's own serial map: the same numbers, bit for bit."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from symascent.io import cmap
from symascent.io.compile import compile_many, compiler, library_of, numpy_views


def _kernel():
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u", 2)
    k = ca.SX.sym("k", 4)
    y = ca.vertcat(ca.sin(x[0]) * k[0] + u[0] * x[1], x[2] / (1 + k[1] ** 2) - u[1], ca.exp(-x[0] * k[2]))
    s = ca.sum1(x * x) + k[3] * u[0]
    return ca.Function("cmap_test_kernel", [x, u, k], [y, s], ["x", "u", "k"], ["y", "s"])


@pytest.mark.skipif(compiler() is None, reason="no C compiler")
def test_serial_map_equals_casadi_map_bit_for_bit():
    (f,) = compile_many([_kernel()])
    assert library_of(f) is not None
    B = 37
    rng = np.random.default_rng(5)
    X, U, K = rng.standard_normal((3, B)), rng.standard_normal((2, B)), rng.standard_normal(4)
    ref = numpy_views(f.map("m", "serial", B, [2], []))
    ours = cmap.serial_map(f, B, [2])
    a = [o.copy() for o in ref(X, U, K)]
    b = [o.copy() for o in ours(X, U, K)]
    assert [x.shape for x in a] == [x.shape for x in b] == [(3 * B,), (B,)]
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    # a second call with other inputs overwrites the buffers (no stale column)
    X2 = rng.standard_normal((3, B))
    assert np.array_equal(ref(X2, U, K)[0], ours(X2, U, K)[0])
    # a column-major input is read in place (the Walker's Z.T), a row-major one copied: the same numbers,
    # and a copied input after an in-place one is read from the copy
    Zrows = rng.standard_normal((B, 3))
    want = ref(Zrows.T, U, K)[0].copy()
    assert np.array_equal(ours(Zrows.T, U, K)[0], want)
    assert np.array_equal(ours(np.ascontiguousarray(Zrows.T), U, K)[0], want)
    assert np.array_equal(ours(np.asfortranarray(X2), U, K)[0], ref(X2, U, K)[0])
    assert np.array_equal(ours(X2, U, K)[0], ref(X2, U, K)[0])
    with pytest.raises(TypeError, match="3 expected"):
        ours(X, U)


def test_serial_map_falls_back_to_casadi_map_for_an_uncompiled_function():
    f = _kernel()                                  # the virtual machine: no library
    assert library_of(f) is None
    B = 4
    X, U, K = np.ones((3, B)), np.ones((2, B)), np.arange(4.0)
    got = cmap.serial_map(f, B, [2])(X, U, K)
    want = numpy_views(f.map("m", "serial", B, [2], []))(X, U, K)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


@pytest.mark.skipif(compiler() is None, reason="no C compiler")
def test_serial_map_sparse_outputs_as_numpy_views():
    x = ca.SX.sym("x", 3)
    J = ca.jacobian(ca.vertcat(x[0] * x[1], ca.sin(x[2]), x[0]), x)          # structurally sparse
    (f,) = compile_many([ca.Function("cmap_test_sparse", [x], [J])])
    B = 6
    X = np.random.default_rng(2).standard_normal((3, B))
    want = numpy_views(f.map("m", "serial", B, [], []), sparse=True)(X)[0]
    got = cmap.serial_map(f, B, [], sparse=True)(X)[0]
    assert got.shape == want.shape == (f.nnz_out(0) * B + 1,) and np.array_equal(got, want)
    with pytest.raises(ValueError, match="not dense"):
        cmap.serial_map(f, B)


@pytest.mark.skipif(compiler() is None, reason="no C compiler")
def test_evaluate_rows_equals_casadi_map_with_padding():
    (f,) = compile_many([_kernel()])
    n = 9
    rng = np.random.default_rng(8)
    X, U, K = rng.standard_normal((n, 3)), rng.standard_normal((n, 2)), rng.standard_normal(4)
    got = cmap.evaluate_rows(f, n, (X, U, K), pad=1)
    want = numpy_views(f.map("m", "serial", n, [2], []))(X.T, U.T, K)
    assert got[0].shape == (n, 4) and got[1].shape == (n, 2)
    assert np.array_equal(got[0][:, :3].ravel(), want[0]) and np.array_equal(got[1][:, :1].ravel(), want[1])
    assert not got[0][:, 3].any() and not got[1][:, 1].any()           # the padding stays zero
    assert cmap.evaluate_rows(_kernel(), n, (X, U, K)) is None          # not compiled: the caller's fallback
    with pytest.raises(ValueError, match="input 2"):
        cmap.evaluate_rows(f, n, (X, U, K[:3]))


@pytest.mark.skipif(compiler() is None, reason="no C compiler")
def test_chain_equals_one_call_at_a_time_bit_for_bit():
    z, t, k = ca.SX.sym("z", 3), ca.SX.sym("t"), ca.SX.sym("k", 2)
    call = ca.Function("cmap_chain_call", [z, t, k], [z + ca.vertcat(ca.sin(t) * k[0], k[1] * z[0], 0)])
    cross = ca.Function("cmap_chain_cross", [z, k], [z[0] * k[1] - z[2], ca.sum1(z)])
    step = ca.Function("cmap_chain_step", [z, t, k], [ca.vertcat(z[1], -z[0] * ca.cos(t), z[2] + t * k[0])])
    fc, fx, fs = compile_many([call, cross, step])
    K = np.array([0.3, -1.7])
    stages = [(fc, ["z", "row", K], True), (fx, ["z", K], False), (fs, ["z", "row", K], True)]
    ch = cmap.chain(stages, 16)
    assert ch is not None
    z0, n = np.array([0.2, -0.4, 1.1]), 11
    ts = 0.1 * np.arange(5, 5 + n)
    outs = ch(z0, n, [[ts], [], [ts]])
    zz = z0
    for i in range(n):                         # one compiled call at a time, as the Walker makes them
        zc = np.array(fc(zz, ts[i], K)).ravel()
        x0, x1 = (float(v) for v in fx(zc, K))
        zz = np.array(fs(zc, ts[i], K)).ravel()
        assert np.array_equal(outs[0][0][i], zc) and np.array_equal(outs[2][0][i], zz)
        assert outs[1][0][i, 0] == x0 and outs[1][1][i, 0] == x1
    assert cmap.chain([(call, ["z", "row", K], True)], 4) is None     # not compiled: the caller's fallback
    with pytest.raises(ValueError, match="at most 16"):
        ch(z0, 17, [[ts], [], [ts]])
