"""The square-root factor of LinCov's covariance with the random-constant structure, and its forward step.

Most active coordinates are error parameters (Gauss–Markov states and random constants, τ = 10⁸ s): every
operation maps such a coordinate c only onto itself (its row of A is λ_c e_c), one noise channel at most
drives it (and no other parameter), and one initial source at most sets it.  Their covariance block then
stays diagonal through the whole flight, whatever the other coordinates x (truth kinematics, navigation,
flight-software memory) do, and the factor C = L Lᵀ keeps the block form (rows c, then x)

    L = [ diag(s)   0  ]
        [   L_c    L_x ],

s (n_c) the parameters' 1σ, L_c (n_x × n_c) their columns' effect on x, L_x (n_x × m) the rest.  A step
δz⁺ = A δz + B w then costs products with the n_x rows of A only, one Givens rotation per parameter (its
column against its own noise column, elementwise) and a QR of an (m + n_c + n_w,x) × n_x matrix instead of
the dense (n_a + 2 n_w) × n_a one: the same C in exact arithmetic, still a square root (a variance by
cancellation keeps round-off eps·κ, not eps·κ²).  Which coordinates qualify is read off the operations'
maps, the noise inputs and the initial factor of the flight at hand (:func:`split`); any that do not are
carried in x, so the form holds for every flight plan (events, guidance calls, measurement updates).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.linalg.lapack import dgeqrf as _geqrf


def noise_reach(ops, nzq: np.ndarray) -> np.ndarray:
    """(n_a × len(nzq)) booleans: noise channel ``nzq[k]`` reaches coordinate i in some op.  The ops of a
    batch (``lop.group``, :class:`symascent.lincov.engine.OpBatch`) are read off its nonzero buffer at once."""
    hit = None
    batches = {}
    for lop in ops:
        if lop.group is not None:
            batches[id(lop.group[0])] = lop.group[0]
        elif lop.B is not None:
            h = lop.B[:, nzq] != 0
            hit = h if hit is None else hit | h
    for b in batches.values():
        if b.Bnz is not None:
            h = np.any(b.Bnz != 0, axis=0)[b.iB].reshape(-1, b.nw)[:, nzq]
            hit = h if hit is None else hit | h
    return hit if hit is not None else np.zeros((len(ops[0].lam) if ops else 0, len(nzq)), bool)


def split(ops, L0: np.ndarray, hit: np.ndarray) -> np.ndarray:
    """Boolean mask (active coordinates) of the parameters c: rows of A diagonal in every op, at most one
    noise channel (``hit``, :func:`noise_reach`) into each, none into two, at most one initial column of L0
    into each, none into two."""
    na = L0.shape[0]
    c = np.ones(na, bool)
    for lop in ops:
        c[lop.rows] = False
    init = L0 != 0
    while True:
        bad = np.zeros(na, bool)
        for M in (hit, init):
            Mc = M & c[:, None]
            shared = Mc.sum(axis=0) > 1                  # a channel / column into two parameters
            bad |= np.any(Mc[:, shared], axis=1)
            bad |= c & (Mc.sum(axis=1) > 1)              # a parameter fed by two
        if not bad.any():
            return c
        c &= ~bad


class Factor:
    """C = L Lᵀ on the active coordinates in the block form of the module docstring.  ``c``/``x``: the
    positions of the parameters and of the other coordinates; ``s`` (n_c), ``Lc`` (n_x × n_c), ``Lx``
    (n_x × m)."""

    def __init__(self, c: np.ndarray, x: np.ndarray, s: np.ndarray, Lc: np.ndarray, Lx: np.ndarray):
        self.c, self.x, self.s, self.Lc, self.Lx = c, x, s, Lc, Lx

    @classmethod
    def from_dense(cls, L: np.ndarray, cmask: np.ndarray) -> Factor:
        """The block form of a dense factor L whose parameter rows each have at most one nonzero column,
        shared with no other parameter row (:func:`split` guarantees it for the initial factor)."""
        c, x = np.flatnonzero(cmask), np.flatnonzero(~cmask)
        own = np.zeros(len(c), int) - 1
        for n, i in enumerate(c):
            nzc = np.flatnonzero(L[i])
            if len(nzc) > 1:
                raise ValueError(f"coordinate {i}: {len(nzc)} initial columns; not a parameter")
            if len(nzc):
                own[n] = nzc[0]
        s = np.zeros(len(c))
        Lc = np.zeros((len(x), len(c)))
        has = own >= 0
        sign = np.sign(L[c[has], own[has]])              # a column's sign is free: make s ≥ 0
        s[has] = L[c[has], own[has]] * sign
        Lc[:, has] = L[np.ix_(x, own[has])] * sign
        rest = np.setdiff1d(np.arange(L.shape[1]), own[has])
        if np.any(L[np.ix_(c, rest)] != 0):
            raise ValueError("a parameter row has an entry outside its own column")
        return cls(c, x, s, Lc, L[np.ix_(x, rest)])

    def dense(self) -> np.ndarray:
        """L (n_a × (n_c + m)) in the active coordinates' order."""
        nc = len(self.c)
        L = np.zeros((len(self.c) + len(self.x), nc + self.Lx.shape[1]))
        L[self.c, np.arange(nc)] = self.s
        L[self.x, :nc] = self.Lc
        L[self.x, nc:] = self.Lx
        return L

    def variances(self) -> np.ndarray:
        """diag C."""
        out = np.empty(len(self.c) + len(self.x))
        out[self.c] = self.s ** 2
        out[self.x] = (self.Lc * self.Lc).sum(axis=1) + (self.Lx * self.Lx).sum(axis=1)
        return out

    def variances_x(self, ix: np.ndarray) -> np.ndarray:
        """diag C at the other coordinates ``x[ix]``: :meth:`variances` of a few rows, the same numbers (each
        row's sum of squares runs in the order of L_x's own layout, column-major after a QR)."""
        Lc, Lx = self.Lc[ix], self.Lx[ix]
        if not self.Lx.flags.c_contiguous:
            Lx = np.asfortranarray(Lx)
        return (Lc * Lc).sum(axis=1) + (Lx * Lx).sum(axis=1)

    def variances_of(self, M: np.ndarray) -> np.ndarray:
        """diag(M C Mᵀ) as row sums of squares of M L."""
        return self.variances_split(M[:, self.c], M[:, self.x])

    def variances_split(self, Mc: np.ndarray, Mx: np.ndarray) -> np.ndarray:
        """:meth:`variances_of` for M given by its parameter and other columns (M_c, M_x): for a loop
        over many factors with one M, split once."""
        a = Mc * self.s + Mx @ self.Lc
        b = Mx @ self.Lx
        return (a * a).sum(axis=1) + (b * b).sum(axis=1)


@lru_cache(maxsize=8)
def _upper(n: int) -> np.ndarray:
    """The 0/1 mask of an upper triangle (n × n): R from LAPACK's packed QR output."""
    return np.triu(np.ones((n, n)))


class Structure:
    """The block form of one flight's sweep: the parameters (``cmask``, :func:`split`), the other
    coordinates, and per parameter the position (in ``nzq``) of its one noise channel; the channels that
    reach x rows and whether a parameter's own channel does (``coupled``).  Index arrays are flat
    positions into an op's (n_a × n_a) A-rows and (n_a × n_w) B, so one ``take`` gathers each block."""

    def __init__(self, ops, L0: np.ndarray, Q: np.ndarray):
        nzq = np.flatnonzero(Q > 0)
        hit = noise_reach(ops, nzq)
        self.cmask = split(ops, L0, hit)
        na = len(self.cmask)
        self.c, self.x = np.flatnonzero(self.cmask), np.flatnonzero(~self.cmask)
        self.nx = len(self.x)
        self.perm = np.concatenate([self.x, self.c])     # A's columns: x first, then c
        self.pos_x = np.full(na, -1)
        self.pos_x[self.x] = np.arange(self.nx)
        chan = np.full(len(self.c), -1)
        rr, kk = np.nonzero(hit[self.c])
        chan[rr] = kk
        own = np.flatnonzero(chan >= 0)                  # parameters with a noise channel
        reach_x = np.any(hit[self.x], axis=0)
        self.coupled = bool(np.any(reach_x[chan[own]]))
        xo = nzq[np.setdiff1d(np.flatnonzero(reach_x), chan[own])]     # channels into x only
        nw = ops_noise_width(ops)
        sq = np.sqrt(Q)
        self.own = own
        self.q_at = self.c[own] * nw + nzq[chan[own]]    # each owned channel's entry in B
        self.q_scale = sq[nzq[chan[own]]]
        self.bxo_at = (self.x[:, None] * nw + xo[None, :]).ravel()
        self.bxo_scale = np.tile(sq[xo], self.nx)
        self.nxo = len(xo)
        self.bxc_at = (self.x[:, None] * nw + nzq[chan[own]][None, :]).ravel()


def ops_noise_width(ops) -> int:
    """The number of noise channels of the flight's steps (columns of B)."""
    for lop in ops:
        if lop.group is not None and lop.group[0].Bnz is not None:
            return lop.group[0].nw
        if lop.B is not None:
            return lop.B.shape[1]
    raise StopIteration("no step with a noise input")


def structured_ops(ops, st: Structure, window: int | None = None):
    """The :class:`StructuredOp` of every op, in order (an iterator); those of one batch (``lop.group``) built
    together by fancy indexing over its stacked arrays (:meth:`StructuredOp.batch`; per op the construction
    is ~20 µs of NumPy call overhead), ``window`` ops at a time (default: all) as a sweep consumes them —
    a window's blocks are still in cache when applied and its memory is reused (a whole flight's blocks
    are ~0.1 GB of fresh pages every sweep)."""
    window = window or max(len(ops), 1)
    for w0 in range(0, len(ops), window):
        part = ops[w0:w0 + window]
        out: list = [None] * len(part)
        runs: dict = {}
        for p, lop in enumerate(part):
            if lop.group is None:
                out[p] = StructuredOp(lop, st)
            else:
                runs.setdefault(id(lop.group[0]), (lop.group[0], [], []))
                runs[id(lop.group[0])][1].append(p)
                runs[id(lop.group[0])][2].append(lop.group[1])
        for b, ps, idx in runs.values():
            idx = np.array(idx)
            if np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
                idx = slice(int(idx[0]), int(idx[0]) + len(idx))          # a run of the batch: views, no copies
            for p, so in zip(ps, StructuredOp.batch(b, idx, st)):
                out[p] = so
        yield from out


class StructuredOp:
    """One operation's map restricted to the block form: λ on the parameters, A's x rows (only those with
    an off-diagonal entry multiplied, the others scaled by λ) split into their x and c columns, and for a
    step its noise: each parameter's own channel q (1σ) with its x column, the other channels' x rows.
    ``ARc`` None: those rows have no entry in the parameters' columns (built by :meth:`batch`)."""

    __slots__ = ("lam_c", "lam_x", "rx", "ARc", "ARx", "unit_x", "noise", "q", "Bxo", "Bxc", "nx")

    def __init__(self, lop, st: Structure):
        lam = lop.lam[st.perm]
        nx = self.nx = st.nx
        self.lam_x, self.lam_c = lam[:nx], lam[nx:]
        self.rx = st.pos_x[lop.rows]
        ARp = lop.AR[:, st.perm]
        self.ARx, self.ARc = ARp[:, :nx], ARp[:, nx:]
        if lop.unit:
            self.unit_x = True
        else:
            tmp = self.lam_x.copy()
            tmp[self.rx] = 1.0
            self.unit_x = bool(np.all(tmp == 1.0))
        self.noise = lop.B is not None
        if self.noise:
            # (StructuredOp.batch: the same gathers and products, for a whole batch)
            B = lop.B
            self.q = np.zeros(len(st.c))
            self.q[st.own] = B.take(st.q_at) * st.q_scale
            self.Bxo = (B.take(st.bxo_at) * st.bxo_scale).reshape(nx, st.nxo)
            self.Bxc = None
            if st.coupled:
                self.Bxc = np.zeros((nx, len(st.c)))
                self.Bxc[:, st.own] = (B.take(st.bxc_at).reshape(nx, len(st.own)) * st.q_scale)

    @classmethod
    def batch(cls, b, idx, st: Structure) -> list:
        """The StructuredOps of ops ``idx`` (indices or a slice) of an :class:`~symascent.lincov.engine.OpBatch`
        ``b``: the blocks of :meth:`__init__` (the same entries and products, so the same numbers) for all at
        once, each op's arrays views into arrays of the batch's size."""
        n, nx = len(b.lam[idx]), st.nx
        rows = (lambda a: a[idx])                                      # (a slice: views)
        lam = np.take(rows(b.lam), st.perm, axis=1)
        lam_x, lam_c = lam[:, :nx], lam[:, nx:]
        rx = st.pos_x[b.rows]
        # A's rows with their columns permuted, gathered from the nonzeros straight into the layout of
        # __init__'s fancy-indexed ``AR[:, perm]`` (column by column: BLAS rounds a product with the
        # transposed layout differently)
        # (a batch whose rows have no structural entry in the parameters' columns, a guidance call's: ARc None,
        # its zero product skipped — the same numbers)
        nnz = b.Anz.shape[1] - 1
        iARt = b.iAR.reshape(len(b.rows), -1)[:, st.perm].T
        with_c = bool(np.any(iARt[nx:] != nnz))
        iARt = iARt if with_c else iARt[:nx]
        ARt = rows(b.Anz).take(iARt.ravel(), axis=1).reshape(n, len(iARt), len(b.rows))
        tmp = lam_x.copy()
        tmp[:, rx] = 1.0
        unit_x = rows(b.unit) | np.all(tmp == 1.0, axis=1)
        noise = b.Bnz is not None
        if noise:
            Bnz = rows(b.Bnz)
            q = np.zeros((n, len(st.c)))
            q[:, st.own] = Bnz.take(b.iB[st.q_at], axis=1) * st.q_scale
            Bxo = (Bnz.take(b.iB[st.bxo_at], axis=1) * st.bxo_scale).reshape(n, nx, st.nxo)
            if st.coupled:
                Bxc = np.zeros((n, nx, len(st.c)))
                Bxc[:, :, st.own] = (Bnz.take(b.iB[st.bxc_at], axis=1).reshape(n, nx, len(st.own)) * st.q_scale)
        ARx = np.swapaxes(ARt[:, :nx], 1, 2)
        ARc = list(np.swapaxes(ARt[:, nx:], 1, 2)) if with_c else [None] * n
        cols = [list(lam_x), list(lam_c), list(ARx), ARc, unit_x.tolist()]
        if noise:
            cols += [list(q), list(Bxo), list(Bxc) if st.coupled else [None] * n]
        out = []
        for parts in zip(*cols):
            so = cls.__new__(cls)
            so.nx, so.rx, so.noise = nx, rx, noise
            so.lam_x, so.lam_c, so.ARx, so.ARc, so.unit_x = parts[:5]
            if noise:
                so.q, so.Bxo, so.Bxc = parts[5:]
            out.append(so)
        return out

    def apply(self, F: Factor) -> None:
        """Carry F across this operation, in place (F's arrays are overwritten or replaced)."""
        s = self.lam_c * F.s
        Lc, Lx = F.Lc, F.Lx
        if len(self.rx):
            Tc = self.ARx @ Lc if self.ARc is None else self.ARc * F.s + self.ARx @ Lc
            Tx = self.ARx @ Lx
        if not self.unit_x:
            Lc *= self.lam_x[:, None]
            Lx *= self.lam_x[:, None]
        if len(self.rx):
            Lc[self.rx] = Tc
            Lx[self.rx] = Tx
        if self.noise:
            # each parameter: its column (s, L_c) and its noise column (q, B_xc) rotated so that the
            # parameter row keeps one entry r = √(s² + q²); the other rotated column has no parameter entry
            q = self.q
            r = np.hypot(s, q)
            live = r > 0
            rs = np.where(live, r, 1.0)
            cs, sn = np.where(live, s / rs, 1.0), q / rs
            if self.Bxc is not None:
                extra = self.Bxc * cs - Lc * sn
                Lc *= cs
                Lc += self.Bxc * sn
            else:
                extra = Lc * -sn
                Lc *= cs
            M = np.concatenate((Lx, extra, self.Bxo), axis=1)
            nx = self.nx
            if M.shape[1] > nx + extra.shape[1] + self.Bxo.shape[1]:     # grown by two steps' noise
                qr = _geqrf(M.T, overwrite_a=True)[0]
                Lx = (qr[:nx] * _upper(nx)).T                           # R (upper), transposed
            else:
                Lx = M
            s = r
        F.s, F.Lc, F.Lx = s, Lc, Lx
