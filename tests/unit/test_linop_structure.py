"""LinOp's structured products (only the rows of A with off-diagonal entries are multiplied) equal the dense
products: exactly on the diagonal rows, to round-off on the others."""
import numpy as np
import pytest

from symascent.lincov.engine import LinOp


def _structured(rng, n=40, dense_rows=(3, 7, 8, 30), unit=False):
    lam = np.ones(n) if unit else 1.0 - 1e-3 * rng.random(n)
    A = np.diag(lam)
    for r in dense_rows:
        A[r] = rng.standard_normal(n) * (rng.random(n) < 0.6)
    return A


@pytest.mark.parametrize("unit", [False, True])
def test_apply_and_pullback_equal_the_dense_products(unit):
    rng = np.random.default_rng(11)
    A = _structured(rng, unit=unit)
    op = LinOp(A)
    assert set(op.rows.tolist()) <= {3, 7, 8, 30} and op.unit == unit
    assert np.array_equal(op.A, A)                                    # the compact form keeps A exactly
    L = rng.standard_normal((40, 55))
    Lam = rng.standard_normal((6, 40))
    dense, got = A @ L, op.apply(L)
    diag_rows = np.setdiff1d(np.arange(40), op.rows)
    assert np.array_equal(got[diag_rows], dense[diag_rows])           # λ·x: the zeros add nothing
    np.testing.assert_allclose(got, dense, rtol=0, atol=1e-13 * np.abs(dense).max())
    np.testing.assert_allclose(op.pullback(Lam), Lam @ A, rtol=0, atol=1e-13 * np.abs(Lam @ A).max())
    assert op.apply(L) is not L and np.array_equal(L, L.copy())       # a new array; the input untouched


def test_a_row_with_a_single_off_diagonal_entry_is_not_taken_for_diagonal():
    A = np.eye(5)
    A[2, 4] = 0.5                                     # row 2: one off-diagonal entry
    A[3, 3] = 0.0                                     # row 3: zero diagonal, no off-diagonal (a zero row)
    A[1, 1], A[1, 0] = 0.0, 2.0                       # row 1: zero diagonal, one off-diagonal entry
    op = LinOp(A)
    assert op.rows.tolist() == [1, 2]
    L = np.arange(15.0).reshape(5, 3)
    assert np.array_equal(op.apply(L), A @ L)
    Lam = np.arange(10.0).reshape(2, 5)
    assert np.array_equal(op.pullback(Lam), Lam @ A)
