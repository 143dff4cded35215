"""The one linear propagation engine: the operation interface of a nominal flight and its sweeps.

The nominal flight (:func:`symascent.closedloop.flight.nominal`) records its operation list once.  Each
operation gives its tangent maps about the nominal — a step (A, B) from the compiled step-Jacobian
kernels, a guidance call or time-triggered jump A, a state-triggered event its clock-aligned (or
absolute-time) covariance shaping from the AD gradient of its trigger Ψ (seed §5.4):

    δz⁺ = [G + (G f⁻ + G_t − [f⁺]) (−∂Ψ/∂z)/Ψ̇] δz⁻,   δt_e = −(∂Ψ/∂z δz⁻)/Ψ̇,   Ψ̇ = ∂Ψ/∂z f⁻ + ∂Ψ/∂t

(the bracketed f⁺ term only for an event shaped at equal absolute time, ``align_clock = False``).
Three analyses use these maps and nothing else: the square-root forward sweep (LinCov,
:mod:`symascent.lincov.propagate`), the adjoint sweep (the error budget) and its tangent (the design
sensitivities) — :meth:`Propagator.forward` and :meth:`Propagator.adjoint`.
"""
from __future__ import annotations

import time
from functools import cached_property

import numpy as np

from symascent.closedloop.assembly import AID, MODES, NOISE, SENSOR_BLOCKS, STATE, ClosedLoop
from symascent.closedloop.linearize import Linearization
from symascent.fsw.errormodel import NAV_MODELED
from symascent.lincov.factor import Factor, Structure, structured_ops


def active_coordinates(sensors: tuple = ()) -> np.ndarray:
    """Tangent coordinates LinCov propagates.  Without measurement updates the filter's error-parameter
    estimates p̂ start at zero, are driven by no noise and decay only through themselves, so their
    dispersions are identically zero in every flight: dropping them is exact (and ~2.5x cheaper).  So
    are the error states of an aiding sensor not flown and the filter's estimates of them.  ``sensors``:
    the aiding sensors of the flight (its plan's measurements)."""
    off = [b for b in AID if not any(b in SENSOR_BLOCKS[s] or b[2:] in SENSOR_BLOCKS[s] for s in sensors)]
    pruned = set(STATE.tindex((["h_" + n for n in NAV_MODELED] if not sensors else []) + off).tolist())
    return np.array([i for i in range(STATE.nt) if i not in pruned])


def row_variances(M: np.ndarray) -> np.ndarray:
    """Diagonal of M Mᵀ as row sums of squares (M = L, E L or H L of a factor C = L Lᵀ)."""
    return (M * M).sum(axis=1)


class LinOp:
    """The tangent map of one operation on the active coordinates.

    Most rows of A are diagonal: every error parameter (a Gauss–Markov state, or a random constant, τ =
    10⁸ s) maps only onto itself, and a guidance call changes only the flight-software memory.  ``rows``
    are the rows of A with an off-diagonal entry and ``lam`` the diagonal; :meth:`apply` and
    :meth:`pullback` use them, so a map costs |rows|/na of a dense product, with the same result (a
    diagonal row's product is λ·x exactly, its zeros add nothing).  Only that compact form is kept (a
    dense A is ~100 kB an operation, thousands of operations); :attr:`A` rebuilds it exactly.
    ``B`` (na × nw) is a step's noise input; ``event`` the transition name of a state-triggered event,
    ``dpsi`` its ∂Ψ/∂δz⁻ (active coordinates) and ``psidot`` Ψ̇.  ``group``: ``(batch, i)`` when the op's
    arrays are row i of an :class:`OpBatch`'s (so the block form can be built for the whole batch at once),
    else None."""

    __slots__ = ("_B", "event", "dpsi", "psidot", "lam", "rows", "_AR", "lam_off", "unit", "group")

    def __init__(self, A: np.ndarray, B: np.ndarray | None = None, event: str = "",
                 dpsi: np.ndarray | None = None, psidot: float = 0.0):
        lam = A.diagonal().copy()
        rows = np.flatnonzero(np.count_nonzero(A, axis=1) > (lam != 0))
        self._set(lam, rows, A[rows], B)
        self.event, self.dpsi, self.psidot = event, dpsi, psidot

    def _set(self, lam, rows, AR, B) -> None:
        self.lam, self.rows, self._AR, self._B, self.group = lam, rows, AR, B, None
        self.lam_off = lam.copy()                       # the diagonal of the rows outside ``rows``
        self.lam_off[rows] = 0.0
        off = np.ones(len(lam), bool)
        off[rows] = False
        self.unit = bool(np.all(lam[off] == 1.0))       # those rows are the identity's

    @property
    def AR(self) -> np.ndarray:
        """A[rows] (|rows| × na).  An op of an :class:`OpBatch` takes it from the batch's (built there for all
        its ops on first use: the forward sweep gathers its blocks from the nonzeros directly)."""
        if self._AR is None:
            self._AR = self.group[0].AR[self.group[1]]
        return self._AR

    @property
    def B(self) -> np.ndarray | None:
        """The noise input (na × nw), or None.  An op of an :class:`OpBatch` densifies it from the batch's
        nonzero buffer on first use (the forward sweep reads the buffer itself; the adjoint sweep needs B)."""
        if self._B is None and self.group is not None and self.group[0].Bnz is not None:
            self._B = self.group[0].dense_B(self.group[1])
        return self._B

    @property
    def A(self) -> np.ndarray:
        """The dense map (rebuilt from the compact form, exactly)."""
        A = np.diag(self.lam_off)
        A[self.rows] = self.AR
        return A

    def apply(self, L: np.ndarray) -> np.ndarray:
        """A L (a new array)."""
        T = self.AR @ L
        out = L.copy() if self.unit else L * self.lam[:, None]
        out[self.rows] = T
        return out

    def pullback(self, Lam: np.ndarray) -> np.ndarray:
        """Λ A for row vectors Λ (m, na) (a new array)."""
        return Lam * self.lam_off + Lam[:, self.rows] @ self.AR

    def time_row(self) -> np.ndarray:
        """ρ with σ²(t_e) = ρ C⁻ ρᵀ (sign dropped: δt_e = −ρ δz⁻ sgn Ψ̇)."""
        return self.dpsi / abs(self.psidot)


class OpBatch:
    """The compact maps of n operations with the same ``rows`` (the steps of one mode, the calls of one
    guidance map): ``lam`` (n × na); A's nonzeros ``Anz`` (n × (nnz + 1), a trailing zero) with ``iAR`` the
    flat (|rows| × na) gather of A[rows] from a row; for steps the noise inputs' nonzeros ``Bnz`` likewise
    with ``iB`` the gather of a dense (na × nw) B (None: no noise).  Built by batched kernel evaluations
    (:meth:`SparseGather.batch`); its :meth:`linops` are views into these arrays, and the block form of the
    sweep is gathered from the nonzeros for all n at once (:func:`symascent.lincov.factor.structured_ops`)
    — per op, either costs ~20–40 µs of Python/NumPy overhead, thousands of times a flight.  The dense
    A[rows] (:attr:`AR`, for the adjoint sweep) and B (:meth:`dense_B`) are built only when asked for:
    every step's B is 0.25 GB and ~0.15 s of memory traffic the forward sweep does not need."""

    def __init__(self, lam: np.ndarray, rows: np.ndarray, Anz: np.ndarray, iAR: np.ndarray,
                 Bnz: np.ndarray | None = None, iB: np.ndarray | None = None, nw: int = 0):
        self.lam, self.rows, self.Anz, self.iAR, self.Bnz, self.iB, self.nw = lam, rows, Anz, iAR, Bnz, iB, nw
        self.lam_off = lam.copy()                       # as LinOp._set, for every op at once
        self.lam_off[:, rows] = 0.0
        off = np.ones(lam.shape[1], bool)
        off[rows] = False
        self.unit = np.all(lam[:, off] == 1.0, axis=1)

    def __len__(self) -> int:
        return len(self.lam)

    def linops(self) -> list:
        """One :class:`LinOp` per op (views into the batch's arrays)."""
        out = []
        for i in range(len(self)):
            op = LinOp.__new__(LinOp)
            op.lam, op.rows, op._AR, op._B = self.lam[i], self.rows, None, None
            op.lam_off, op.unit, op.group = self.lam_off[i], bool(self.unit[i]), (self, i)
            op.event, op.dpsi, op.psidot = "", None, 0.0
            out.append(op)
        return out

    @cached_property
    def AR(self) -> np.ndarray:
        """A[rows] of every op (n × |rows| × na)."""
        return self.Anz.take(self.iAR, axis=1).reshape(len(self.lam), len(self.rows), -1)

    def dense_B(self, i: int) -> np.ndarray:
        """Op i's noise input, dense (na × nw)."""
        return self.Bnz[i].take(self.iB).reshape(-1, self.nw)


def _dense_index(sp, rows: np.ndarray, cols: np.ndarray, shape: tuple) -> np.ndarray:
    """Flat gather indices into a padded nonzero buffer (:func:`symascent.io.compile.numpy_views` with
    ``sparse``) that lay the entries of sparsity ``sp`` out densely in ``shape``: entry k of the buffer goes to
    (rows[r_k], cols[c_k]) (−1: not gathered); every other position points at the trailing zero."""
    r, c = (np.array(x, int) for x in sp.get_triplet())
    r, c = rows[r], cols[c]
    keep = (r >= 0) & (c >= 0)
    idx = np.full(shape, sp.nnz())
    idx[r[keep], c[keep]] = np.flatnonzero(keep)
    return idx.ravel()


class SparseGather:
    """Evaluates a compiled kernel whose A (output 1) and B (output ``b_out``) are sparse for a batch of
    operations and returns their :class:`OpBatch` on the active coordinates ``act``: ``rows`` are the rows
    with a structural off-diagonal entry, and every block is one ``take`` from the nonzero buffers
    (structural zeros point at the buffers' trailing zero)."""

    def __init__(self, f, act: np.ndarray, b_out: int | None = None):
        self.f, self.b_out = f, b_out
        na = len(act)
        pos = np.full(f.size1_out(1), -1)
        pos[act] = np.arange(na)
        spA = f.sparsity_out(1)
        r, c = (pos[np.array(x, int)] for x in spA.get_triplet())
        self.rows = np.unique(r[(r >= 0) & (c >= 0) & (r != c)])
        to_row = np.full(len(pos), -1)                   # a coordinate's row in A[rows]
        to_row[act[self.rows]] = np.arange(len(self.rows))
        self.iAR = _dense_index(spA, to_row, pos, (len(self.rows), na))
        diag = np.flatnonzero((r >= 0) & (r == c))        # structural diagonal entries (others: zero)
        self.ilam = np.full(na, spA.nnz())
        self.ilam[r[diag]] = diag
        if b_out is not None:
            spB = f.sparsity_out(b_out)
            self.nw = spB.size2()
            self.iB = _dense_index(spB, pos, np.arange(self.nw), (na, self.nw))

    def batch(self, n: int, *args) -> OpBatch:
        """The maps of n operations by batched evaluations of the kernel (:func:`symascent.io.compile.numpy_map_rows`;
        one call an operation adds ~25 µs of Python/NumPy overhead to a step kernel's ~15 µs): each
        argument per operation (n × numel_in) or shared."""
        from symascent.io.compile import numpy_map_rows
        outs = numpy_map_rows(self.f, n, *args, trailing_zero=True)
        Anz = outs[1]
        lam = Anz.take(self.ilam, axis=1)
        if self.b_out is None:
            return OpBatch(lam, self.rows, Anz, self.iAR)
        return OpBatch(lam, self.rows, Anz, self.iAR, outs[self.b_out], self.iB, self.nw)


class RowGather:
    """Calls a compiled kernel whose output 0 is a sparse matrix M (a tangent map's derivative, on the
    active coordinates) and returns ``(rows, M[rows])`` — its rows with a structural nonzero — and, with
    ``b_out``, that output densified: ``((rows, M[rows]), N)``; else ``((rows, M[rows]),)``.  The adjoint
    sweep multiplies such a pair as Λ[:, rows] M[rows]."""

    def __init__(self, f, b_out: int | None = None):
        from symascent.io.compile import numpy_views
        self.call, self.b_out = numpy_views(f, sparse=True), b_out
        sp = f.sparsity_out(0)
        self.rows = np.unique(np.array(sp.get_triplet()[0], int))
        to_row = np.full(sp.size1(), -1)
        to_row[self.rows] = np.arange(len(self.rows))
        self.m = sp.size2()
        self.idx = _dense_index(sp, to_row, np.arange(self.m), (len(self.rows), self.m))
        if b_out is not None:
            spB = f.sparsity_out(b_out)
            self.shapeB = spB.shape
            self.iB = _dense_index(spB, np.arange(spB.size1()), np.arange(spB.size2()), spB.shape)

    def __call__(self, *args) -> tuple:
        outs = self.call(*args)
        pair = (self.rows, outs[0].take(self.idx).reshape(len(self.rows), self.m))
        if self.b_out is None:
            return (pair,)
        return pair, outs[self.b_out].take(self.iB).reshape(self.shapeB)


def _times(Lam: np.ndarray, M) -> np.ndarray:
    """Λ M for a dense M or a row-compact pair (rows, M[rows]) (:class:`RowGather`)."""
    if isinstance(M, tuple):
        rows, MR = M
        return Lam[:, rows] @ MR
    return Lam @ M


class Propagator:
    """The linear maps of one nominal flight (built once, lazily) and the sweeps over them."""

    def __init__(self, cl: ClosedLoop, flight, lin: Linearization | None = None, d=None):
        self.cl, self.fl = cl, flight
        self.lin = lin or Linearization(cl)
        self.plan = flight.plan
        self.act = active_coordinates(tuple(me.name for me in self.plan.measurements))
        self.d = cl.design0() if d is None else np.asarray(d, float)
        self.k = cl.k
        self.timing = {}

    @cached_property
    def ops(self) -> list:
        """One :class:`LinOp` per operation of the flight (index-aligned with ``flight.ops``)."""
        from symascent.io.compile import numpy_views
        fl, lin, act = self.fl, self.lin, self.act
        t1 = time.perf_counter()
        # the steps' and the periodic guidance calls' Jacobians compiled (a call runs every step: peg_update's
        # is 0.07 ms a call in the CasADi virtual machine); those of the once-only jumps and updates stay there
        kinds = {op.kind for op in fl.ops if op.role == "call"}
        jf = lin.compiled_step_jacobians({n: self.plan.maps[n] for n in sorted(kinds)})
        self.timing["compile_s"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        out: list = [None] * len(fl.ops)
        na, nt = len(act), STATE.nt
        # column-major buffers: entry (r, c) of an (nt × m) output is at c·nt + r; the active entries are
        # gathered by one precomputed flat index (13 µs a step instead of 48 µs for copy-out and fancy indexing)
        ia = (act[None, :] * nt + act[:, None]).ravel()
        ib = (np.arange(NOISE.n)[None, :] * nt + act[:, None]).ravel()
        w0 = np.zeros(NOISE.n)
        # the compiled steps and periodic calls write A and B in their structural sparsity: their LinOps are
        # gathered straight into the compact form (no scan of a dense A for its off-diagonal rows)
        gathers = {key: SparseGather(f, act, b_out=2 if ":" not in key else None) for key, f in jf.items()}
        # the steps of each mode and the calls of each periodic map in one batched kernel evaluation each:
        # their inputs are all known from the nominal
        groups: dict = {}
        for j, op in enumerate(fl.ops):
            if op.role == "step":
                groups.setdefault(op.mode, []).append(j)
            elif op.role == "call" and op.kind in kinds:
                groups.setdefault("call:" + op.kind, []).append(j)
        for key, js in groups.items():
            ts = [fl.ops[j].t for j in js]
            if ":" in key:
                args = (fl.z[js], ts, self.k)
            else:
                args = (fl.z[js], w0, ts, [fl.ops[j].h for j in js], self.d, self.k)
            for j, lop in zip(js, gathers[key].batch(len(js), *args).linops()):
                out[j] = lop
        # the once-a-flight derived maps (jumps' and events' Jacobians, rates, trigger gradients), compiled together
        once = [("initial", "", None)]
        for j, op in enumerate(fl.ops):
            if out[j] is None and op.role in ("call", "jump"):
                once.append(("map", op.kind, self.plan.maps[op.kind]))
            elif out[j] is None and op.role == "event":
                tr = self.plan.transition(op.transition)
                once += [("rate", "", None), ("trigger", tr.trigger, self.plan.maps[tr.trigger])]
                once += [("map", tr.jump, self.plan.maps[tr.jump])] if tr.jump is not None else []
        lin.compiled_many(once)
        maps = {}
        for j, op in enumerate(fl.ops):
            if out[j] is not None:
                continue
            elif op.role == "update" and not op.used:     # the filter's use condition kept it out
                out[j] = LinOp(np.eye(na))
            elif op.role == "update":         # a measurement: its gain from the nominal P̂⁻ (zero residual)
                if op.kind not in maps:
                    maps[op.kind] = numpy_views(lin.update_jacobian(op.kind, self.plan.maps[op.kind]))
                _, A, B = maps[op.kind](fl.z[j], w0, op.t, fl.filter_cov.before[j], self.k)
                out[j] = LinOp(A.take(ia).reshape(na, na), B.take(ib).reshape(na, NOISE.n))
            elif op.role in ("call", "jump"):
                if op.kind not in maps:
                    maps[op.kind] = numpy_views(lin.compiled("map", op.kind, self.plan.maps[op.kind]))
                _, A, _ = maps[op.kind](fl.z[j], op.t, self.k)
                out[j] = LinOp(A.take(ia).reshape(na, na))
            else:
                out[j] = self._event(j, op)
        self.timing["jacobians_s"] = time.perf_counter() - t1
        return out

    def _event(self, j: int, op) -> LinOp:
        """The shaping of a state-triggered event at the nominal crossing (see the module docstring)."""
        plan, lin, act, fl = self.plan, self.lin, self.act, self.fl
        tr = plan.transition(op.transition)
        zm, te = fl.z[j], op.t
        na = len(act)
        if tr.jump is not None:
            _, G, Gt = (np.asarray(x) for x in lin.compiled("map", tr.jump, plan.maps[tr.jump])(zm, te, self.k))
            G, Gt = G[np.ix_(act, act)], Gt.ravel()[act]
        else:
            G, Gt = np.eye(na), np.zeros(na)
        src = plan.phase(tr.source).mode
        rate = lin.compiled("rate")
        f_minus = np.asarray(rate(zm, te, self.d, self.k)[MODES.index(src)]).ravel()[act]
        p = np.array(tr.params, float)
        grad = lin.compiled("trigger", tr.trigger, plan.maps[tr.trigger])
        _, dpsi, dpsi_dt, _ = (np.asarray(x) for x in grad(zm, te, p, self.k))
        dpsi = dpsi.ravel()[act]
        psidot = float(dpsi @ f_minus + dpsi_dt.ravel()[0])
        jump_rate = G @ f_minus + Gt.ravel()
        if not tr.align_clock and tr.target is not None:
            zp = fl.z[j + 1]
            f_plus = np.asarray(rate(zp, te, self.d, self.k)[MODES.index(plan.phase(tr.target).mode)]).ravel()[act]
            jump_rate = jump_rate - f_plus
        shaping = G + np.outer(jump_rate, -dpsi / psidot)
        return LinOp(shaping, event=tr.name, dpsi=dpsi, psidot=psidot)

    # -- the sweeps ---------------------------------------------------------------------------------
    def forward(self, L: np.ndarray, Q: np.ndarray, visit=None) -> Factor:
        """Square-root forward sweep C = L Lᵀ in the parameters' block form (:mod:`symascent.lincov.factor`):
        a step L ← [A L, B Q^½] (re-triangularised every two steps), a map or an event L ← A L.  ``L`` is the
        dense initial factor; ``visit(j, F, lop)`` sees the :class:`~symascent.lincov.factor.Factor` of the
        state before op j (``lop`` None at the end), updated in place afterwards: copy what you keep.
        Returns the final factor."""
        st = Structure(self.ops, L, Q)
        F = Factor.from_dense(L, st.cmask)
        for j, (lop, sop) in enumerate(zip(self.ops, structured_ops(self.ops, st, window=256))):
            if visit is not None:
                visit(j, F, lop)
            sop.apply(F)
        if visit is not None:
            visit(len(self.ops), F, None)
        return F

    def adjoint(self, inject: dict, m: int, Q: np.ndarray, tangent=None, nd: int = 0):
        """Adjoint sweep of m output rows λ (row vectors on the active coordinates), backward through the
        same maps: λ ← λ A, with the noise contribution (λ B)² Q of every step.  ``inject[j]`` lists
        (row index, row[, d row per direction]) defined on the state before op j (len(ops) = the end).

        With ``tangent(j, lop) -> [(dA, dB) | None per direction]`` (None: the map does not move along that
        direction) the tangent sweep runs alongside: λ̇ ← λ̇ A + λ Ȧ, d[(λB)²Q] = 2 (λB)(λ̇B + λḂ) Q.
        Returns (λ₀ (m, na), noise contributions (m, nw)[, λ̇₀ (nd, m, na), their tangents (nd, m, nw)])."""
        from threadpoolctl import threadpool_limits
        with threadpool_limits(limits=1, user_api="blas"):     # small matmuls: one BLAS thread is 2–4x faster
            return self._adjoint(inject, m, Q, tangent, nd)

    def _adjoint(self, inject, m, Q, tangent, nd):
        # Λ (m rows) and the tangents Λ̇ (nd × m rows) are carried stacked in one array S, so that every map
        # is pulled back (and every noise input multiplied) once for all of them (row by row the same
        # products as separate ones)
        na = len(self.act)
        S = np.zeros(((1 + nd) * m, na))
        Lam, dLam = S[:m], S[m:].reshape(nd, m, na)          # views into S
        nwc = np.zeros((m, NOISE.n))
        dnwc = np.zeros((nd, m, NOISE.n))
        ops = self.ops
        for j in range(len(ops), -1, -1):
            for item in inject.get(j, []):
                Lam[item[0]] += item[1]
                for p in range(nd):
                    if len(item) > 2:
                        dLam[p, item[0]] += item[2][p]
            if j == 0:
                break
            lop = ops[j - 1]
            tans = tangent(j - 1, lop) if tangent is not None else [None] * nd
            live = [p for p in range(nd) if tans[p] is not None]
            if lop.B is not None:
                bs = S @ lop.B                                # [λB; λ̇B] of every direction at once
                b = bs[:m]
                if nd:
                    db = bs[m:].reshape(nd, m, -1)
                    for p in live:
                        db[p] += Lam @ tans[p][1]
                    dnwc += 2 * b * db * Q
                nwc += b ** 2 * Q
            extra = [(p, _times(Lam, tans[p][0])) for p in live]     # λ Ȧ with the λ before this map
            S = lop.pullback(S)
            Lam, dLam = S[:m], S[m:].reshape(nd, m, na)
            for p, e in extra:
                dLam[p] += e
        if tangent is None and nd == 0:
            return Lam, nwc
        return Lam, nwc, dLam, dnwc
