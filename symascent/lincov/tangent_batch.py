"""Batched evaluation of the design sensitivities' tangent kernels (Ȧ_k, Ḃ_k of every operation and
design direction) for the tangent of the budget's adjoint sweep (:meth:`Propagator.adjoint`).

The sweep asks for the tangent maps one operation at a time.  Calling the compiled tangent kernel once per
operation and direction (~6,000 steps and guidance calls, two directions) costs ~50 µs of compiled code and
as much again in Python: the argument copies into CasADi's buffer, the trigger, the gather of the sparse
output.  Here the kernel is evaluated for a chunk of operations at once through CasADi's serial map of the
same compiled Function (``Function.map``: the map calls the compiled code in a loop; nothing new is
compiled), and the chunk's nonzeros are scattered into dense answers by one assignment per output.  Every
element of the map is the same compiled call on the same inputs, so the results are bit-identical to the
per-operation calls.

The sweep runs from the last operation to the first, so each kernel's items are queued in that order and a
chunk is evaluated when the sweep first reaches one of its operations; only two chunks per kernel are kept
rather than every operation's dense Ȧ and Ḃ (~170 kB each).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from symascent.io.cmap import serial_map
from symascent.lincov.engine import RowGather

#: operations×directions evaluated per map call: large enough that the per-call Python is small (~2 µs an
#: item), small enough that a kernel's two dense answer buffers stay ~11 MB (16–128 measured: within noise)
CHUNK = 32
#: map sizes are rounded up to a multiple of this (the padding repeats the last item), so a few mapped
#: Functions serve every schedule
ROUND = 16


class BatchedKernel:
    """A compiled tangent kernel whose output 0 is a sparse Ȧ on the active coordinates (and, with
    ``b_out``, output ``b_out`` a sparse Ḃ), evaluated for up to :data:`CHUNK` items at once.  ``shared``:
    the names of the inputs common to all items (passed once to the map).  The answers per item are those of
    :class:`~symascent.lincov.engine.RowGather` on the single kernel: Ȧ as ``(rows, Ȧ[rows])`` — or, when
    every row has a structural nonzero, the dense Ȧ itself (the sweep's product Λ Ȧ is then the same
    product, without a column gather of Λ) — and Ḃ dense.

    The dense answers are views into two buffers per kernel, used in turn: their structural zeros are
    written once, and a call scatters only the nonzeros (~15 % of Ȧ, 3 % of Ḃ; a gather of the dense
    blocks cost 4× as much).  An answer is therefore valid until the kernel's next-but-one call, which is
    all the sweep needs: it uses an operation's answers before asking for the next operation, and a chunk
    spans more than one operation (``CHUNK`` > the number of directions)."""

    def __init__(self, f: ca.Function, shared: tuple[str, ...], b_out: int | None = None):
        self.f, self.b_out = f, b_out
        self.shared = [f.index_in(n) for n in shared]
        self.names = [f.name_in(i) for i in range(f.n_in())]
        g = RowGather(f, b_out=b_out)                    # the single kernel's layout of the answers
        self.rows, self.full = g.rows, len(g.rows) == f.size1_out(0)
        self.shapes = [(len(g.rows), g.m)] + ([g.shapeB] if b_out is not None else [])
        self.outs = [0] + ([b_out] if b_out is not None else [])
        self.pos = [self._positions(g.idx, f.nnz_out(0))]
        if b_out is not None:
            self.pos.append(self._positions(g.iB, f.nnz_out(b_out)))
        self._maps: dict = {}
        self._buffers = None
        self._turn = 0

    @staticmethod
    def _positions(idx: np.ndarray, nnz: int) -> np.ndarray:
        """Where each nonzero of the kernel's output goes in the flattened dense answer (the inverse of the
        gather ``idx``, whose value nnz marks a structural zero)."""
        pos = np.full(nnz, -1)
        at = np.flatnonzero(idx < nnz)
        pos[idx[at]] = at
        assert np.all(pos >= 0), "every nonzero has a place in the dense answer"
        return pos

    def _mapped(self, n: int):
        """The serial map of n items (built once per n)."""
        if n not in self._maps:        # the loop in C for a compiled kernel (else CasADi's serial map)
            self._maps[n] = serial_map(self.f, n, self.shared, sparse=True)
        return self._maps[n]

    def __call__(self, varying: dict, shared: dict) -> list:
        """Answers of the N ≤ CHUNK items whose non-shared inputs are the rows of ``varying[name]`` ((N,
        numel) or (N,)); ``shared[name]``: the shared inputs.  Returns one ``(Ȧ, Ḃ or None)`` per item."""
        n = len(next(iter(varying.values())))
        assert n <= CHUNK, "at most CHUNK items a call"
        size = -(-n // ROUND) * ROUND
        args = []
        for i, name in enumerate(self.names):
            if i in self.shared:
                args.append(shared[name])
                continue
            x = np.asarray(varying[name], float).reshape(n, -1)
            if size > n:
                x = np.concatenate([x, np.repeat(x[-1:], size - n, axis=0)])
            args.append(x.T)                              # column i = item i (CasADi's horzcat of items)
        res = self._mapped(size)(*args)
        if self._buffers is None:
            self._buffers = [[np.zeros((CHUNK, *s)) for s in self.shapes] for _ in range(2)]
        dense = self._buffers[self._turn]
        self._turn ^= 1
        for D, o, pos in zip(dense, self.outs, self.pos):
            D.reshape(CHUNK, -1)[:n, pos] = res[o][:n * len(pos)].reshape(n, len(pos))
        dA = dense[0][:n] if self.full else [(self.rows, a) for a in dense[0][:n]]
        dB = dense[1][:n] if self.b_out is not None else [None] * n
        return list(zip(dA, dB))


class SweepTangents:
    """The ``tangent(j, lop)`` answers of the adjoint sweep: per operation, one ``(Ȧ, Ḃ)`` or None per
    direction.  :meth:`queue` registers a kernel's items (operation j, direction p) with a function giving
    their inputs; :meth:`put` sets an answer directly; :meth:`at` returns operation j's answers, evaluating
    the chunks that reach down to j first (the sweep asks in decreasing j)."""

    def __init__(self, nops: int, nd: int):
        assert nd < CHUNK, "a chunk spans more than one operation (the answer buffers' validity)"
        self.nd, self.chunk = nd, CHUNK
        self.out: list = [None] * nops
        self.queues: list = []

    def put(self, j: int, p: int, value) -> None:
        if self.out[j] is None:
            self.out[j] = [None] * self.nd
        self.out[j][p] = value

    def queue(self, kernel: BatchedKernel, js: np.ndarray, ps: np.ndarray, inputs, shared: dict) -> None:
        """Items (js[i], ps[i]) of one kernel; ``inputs(js, ps)`` → the varying inputs of those items."""
        order = np.lexsort((ps, -js))                      # the sweep's order: last operation first
        self.queues.append({"kernel": kernel, "js": js[order], "ps": ps[order], "inputs": inputs,
                            "shared": shared, "next": 0})

    def _run(self, q: dict) -> None:
        a, b = q["next"], q["next"] + self.chunk
        js, ps = q["js"][a:b], q["ps"][a:b]
        for j, p, v in zip(js.tolist(), ps.tolist(), q["kernel"](q["inputs"](js, ps), q["shared"])):
            self.put(j, p, v)
        q["next"] = a + len(js)

    def at(self, j: int) -> list:
        for q in self.queues:
            while q["next"] < len(q["js"]) and q["js"][q["next"]] >= j:
                self._run(q)
        out, self.out[j] = self.out[j], None                # released: the sweep does not come back
        return out if out is not None else [None] * self.nd
