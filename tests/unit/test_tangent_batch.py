"""The batched tangent kernels (symascent.lincov.tangent_batch) give the per-call answers exactly, in the
adjoint sweep's order, including a padded last chunk, a kernel whose Ȧ has an empty row and directions
that do not move (no answer)."""
import casadi as ca
import numpy as np

from symascent.lincov.engine import RowGather
from symascent.lincov.tangent_batch import CHUNK, BatchedKernel, SweepTangents


def _kernel(n: int = 5, empty_row: bool = False) -> ca.Function:
    """A small kernel with the tangent kernels' signature shape: sparse Ȧ (n × n) and Ḃ (n × 2) of
    (z, dz, c), with c shared by all items; row 0 of Ȧ structurally zero with ``empty_row``."""
    z, dz, c = ca.SX.sym("z", n), ca.SX.sym("dz", n), ca.SX.sym("c", 2)
    A = ca.SX(n, n)
    for i in range(1 if empty_row else 0, n):
        A[i, i] = ca.sin(z[i]) * dz[i] + c[0]
        A[i, (i + 2) % n] = z[i] * dz[(i + 1) % n] * c[1]
    B = ca.SX(n, 2)
    B[n - 1, 1] = ca.cos(z[0]) * dz[0]
    return ca.Function("k", [z, dz, c], [A, B], ["z", "dz", "c"], ["dA", "dB"])


def _same(a, b) -> bool:
    if isinstance(a, tuple):
        return np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    return np.array_equal(a, b)


def test_batched_answers_are_the_single_calls_in_the_sweeps_order():
    rng = np.random.default_rng(1)
    nops, nd, n = 3 * CHUNK + 5, 2, 5
    Z, dZ, c = rng.standard_normal((nops, n)), rng.standard_normal((nops, nd, n)), np.array([0.3, -1.7])
    live = rng.random((nops, nd)) < 0.8                      # a direction that does not move has no answer
    for empty_row in (False, True):
        f = _kernel(n, empty_row)
        single = RowGather(f, b_out=1)
        tans = SweepTangents(nops, nd)
        js, ps = np.nonzero(live)
        tans.queue(BatchedKernel(f, shared=("c",), b_out=1), js, ps,
                   lambda a, b: {"z": Z[a], "dz": dZ[a, b]}, {"c": c})
        for j in range(nops - 1, -1, -1):                    # the sweep: last operation first
            got = tans.at(j)
            for p in range(nd):
                if not live[j, p]:
                    assert got[p] is None
                    continue
                dA, dB = single(Z[j], dZ[j, p], c)
                assert _same(got[p][0], dA if empty_row else dA[1]), (j, p)
                assert np.array_equal(got[p][1], dB), (j, p)
