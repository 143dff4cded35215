"""Thin Ipopt helpers shared by the sizing and the trajectory optimisations: the accepted return
statuses, a guarded ``Opti.solve`` and one CasADi Callback for numpy functions with an exact Jacobian
(the sizing constraints over the design variables, the closed-loop profile problem)."""
from __future__ import annotations

import casadi as ca
import numpy as np

#: Ipopt return statuses accepted as converged
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


class OptimizationFailed(RuntimeError):
    """An optimisation did not converge; ``status`` is Ipopt's return status."""

    def __init__(self, what: str, status: str, detail: str = ""):
        self.what = what
        self.status = status
        super().__init__(f"{what}: Ipopt did not converge (status {status})" + (f": {detail}" if detail else ""))


def solve_opti(opti: ca.Opti):
    """``(solution, stats, error)`` of Opti's solve.  When Ipopt stops without converging the solution is
    ``None``, the stats carry its ``return_status`` and ``iter_count`` and ``error`` is the last line of
    CasADi's message (empty on success)."""
    try:
        sol = opti.solve()
    except RuntimeError as exc:
        return None, opti.stats(), (str(exc).splitlines() or [""])[-1]
    return sol, opti.stats(), ""


class NumpyCallback(ca.Callback):
    """A CasADi function of dense column inputs evaluated by numpy, optionally with an exact Jacobian.

    ``fn(*inputs)`` gets the inputs as 1-D float arrays and returns the outputs (anything ``ca.DM``
    accepts) of shapes ``out_shapes``.  ``jacobian(*inputs)``, if given, returns the blocks
    ∂output_i/∂input_j in CasADi's order (i outer, j inner), each (numel of output i) × (size of input j);
    CasADi asks for it through :meth:`get_jacobian`, whose extra inputs (the nominal outputs) are unused.
    The Jacobian callback is kept on the instance: CasADi holds no Python reference to it."""

    def __init__(self, name: str, in_sizes, out_shapes, fn, jacobian=None, opts=None):
        ca.Callback.__init__(self)
        self.in_sizes = [int(n) for n in in_sizes]
        self.out_shapes = [tuple(int(k) for k in s) for s in out_shapes]
        self.fn, self.jacobian_fn = fn, jacobian
        self.jacobian_callback = None
        self.construct(name, opts or {})

    def get_n_in(self):
        return len(self.in_sizes)

    def get_n_out(self):
        return len(self.out_shapes)

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.in_sizes[i], 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(*self.out_shapes[i])

    def eval(self, arg):
        xs = [np.asarray(a, float).ravel() for a in arg[: len(self.in_sizes)]]
        return [ca.DM(v) for v in self.fn(*xs)]

    def has_jacobian(self):
        return self.jacobian_fn is not None

    def get_jacobian(self, name, inames, onames, opts):
        n_in = len(self.in_sizes)
        sizes = self.in_sizes + [r * c for r, c in self.out_shapes]
        blocks = [(r * c, n) for r, c in self.out_shapes for n in self.in_sizes]
        self.jacobian_callback = NumpyCallback(name, sizes, blocks, lambda *a: self.jacobian_fn(*a[:n_in]),
                                               opts=opts)
        return self.jacobian_callback
