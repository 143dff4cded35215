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
