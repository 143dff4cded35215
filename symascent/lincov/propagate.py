"""Linear covariance analysis (seed Chapter 5) from the exact AD linearisation of the closed-loop map.

The augmented covariance C of the tangent state δz (truth dispersions, navigation dispersions and
flight-software memory, design note §1) is carried in square-root form C = L Lᵀ along the nominal
flight's operation list by the forward sweep of :class:`symascent.lincov.engine.Propagator` (steps
L ← [A L, B Q^½]; guidance calls and jumps L ← A L — the seed's attitude-command pseudo-state and its
covariance correction, §4.4.3/§5.5.3, fall out of differentiating the memory update; state-triggered
events the covariance shaping of seed §5.4 from the AD gradient of their trigger, clock-aligned for the
fine count as the seed's Monte Carlo post-processing is, §7.1.1).  The explicit time dependence of the
post-event dynamics (slosh phase, stored inertia schedule) over the ≤ 0.02 s event-time offsets is
neglected.

C0 = G0 S0 G0ᵀ from the independent initial sources (design note §3).  True navigation errors
P = [M, −I] C [M, −I]ᵀ (seed §5.3).  Output 3σ by AD of the output functions (seed §5.5.5).
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import STATE, ClosedLoop
from symascent.closedloop.linearize import Linearization
from symascent.closedloop.outputs import nav_error_matrix, output_function
from symascent.closedloop.sources import noise_variances, source_variances
from symascent.lincov.engine import Propagator
from symascent.lincov.filter import filter_covariance_history

DISP_KEYS = ("r_i", "v_i", "q_ib", "omega_b", "m")


@dataclass
class LinCovResult:
    """Time histories (at each step start and at the end) and key-point covariances."""
    t: np.ndarray                       # (K,) nominal times
    sigma_disp: dict                    # block → (K, k) 1σ of true dispersions (SI)
    sigma_nav: dict                     # block → (K, k) 1σ of true navigation errors
    sigma_filter: dict                  # block → (K, k) 1σ from the onboard filter covariance P̂
    sigma_out: np.ndarray               # (K, 7) 1σ of OUTPUTS
    key: dict                           # key point → dict(time_s, C, L)
    burn_time_sigma_s: float
    C_meco: np.ndarray
    nominal: simulate.Flight
    propagator: Propagator
    G0: np.ndarray                      # (na, n_sources) initial-source map on the active coordinates
    S0: np.ndarray                      # source variances
    Q: np.ndarray                       # noise variances per step
    event_sigma_s: dict = field(default_factory=dict)    # event name → 1σ of its crossing time
    wall_s: float = 0.0
    min_eig_rel: float = 0.0
    timing: dict = field(default_factory=dict)

    @property
    def act(self) -> np.ndarray:
        return self.propagator.act

    @property
    def probes(self) -> dict:
        """Key point → index into the flight's states (state before that op)."""
        return self.nominal.key_index()

    def end_event(self):
        """The event whose crossing time sets the end of the flight (the burn time), with its op index."""
        plan = self.nominal.plan
        tr = plan.end
        while tr is not None and not tr.state_triggered:
            tr = plan.transition(tr.after) if tr.after else None
        if tr is None:
            return None, None
        j = next(j for j, op in enumerate(self.nominal.ops) if op.role == "event" and op.transition == tr.name)
        return tr, j

    def disp_index(self) -> dict:
        """Positions of the dispersion blocks in the active coordinates."""
        pos = {int(i): n for n, i in enumerate(self.act)}
        return {b: slice(pos[STATE.tslice(b).start], pos[STATE.tslice(b).stop - 1] + 1) for b in DISP_KEYS}

    def H_end(self) -> np.ndarray:
        return self.output_rows[-1]

    output_rows: np.ndarray | None = None     # (K, 7, na) output Jacobians at the recorded states
    closed_loop: ClosedLoop | None = None

    def to_json(self) -> dict:
        """The design-note §5 ``lincov`` summary (:func:`symascent.lincov.summary.summary`)."""
        from symascent.lincov.summary import summary
        return summary(self.closed_loop, self)


def output_jacobians(yfun: ca.Function, Z: np.ndarray) -> np.ndarray:
    """H (K, n_out, nt) of the output function at the states Z (K, n): the compiled function over all K states
    in one call of the C driver (:func:`symascent.io.cmap.evaluate_rows`; the same numbers as the virtual
    machine's), else one zero-copy call a state (building a K-fold map of the function costs ~7x more)."""
    from symascent.io.cmap import evaluate_rows
    from symascent.io.compile import maybe_compile, numpy_views
    (r, c) = yfun.size_out(1)
    if len(Z) and yfun.nnz_out(1) == r * c:
        res = evaluate_rows(maybe_compile(yfun), len(Z), (Z,))
        if res is not None:                  # row k: H's entries column-major
            return res[1].reshape(len(Z), c, r).transpose(0, 2, 1)
    ins = [yfun.sx_in(i) for i in range(yfun.n_in())]
    call = numpy_views(ca.Function(yfun.name() + "_dense", ins, [ca.densify(o) for o in yfun.call(ins)]))
    H = np.empty((Z.shape[0],) + yfun.size_out(1))
    for n, z in enumerate(Z):
        H[n] = call(z)[1].reshape(yfun.size_out(1), order="F")
    return H


def run(cl: ClosedLoop, flight: simulate.Flight | None = None, lin: Linearization | None = None) -> LinCovResult:
    """LinCov about the nominal."""
    # the ~10⁴ small (110 × 110…180) matmuls and QRs run 2–4x faster on one BLAS thread than on
    # several (thread start-up dominates at this size)
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1, user_api="blas"):
        return _run(cl, flight, lin)


def _run(cl, flight, lin) -> LinCovResult:
    """The forward sweep with its recording (histories at step starts, key points, PSD check)."""
    t_wall = time.perf_counter()
    timing = {}
    sc = cl.scenario
    lin = lin or Linearization(cl)
    fl = flight or simulate.nominal(cl, compiled=True)    # compiled kernels: bit-identical to the VM, faster
    timing["nominal_s"] = time.perf_counter() - t_wall
    Q = noise_variances(sc)
    eng = Propagator(cl, fl, lin)
    act = eng.act
    eng.ops
    timing.update(eng.timing)

    # -- initial covariance: square-root form C = L Lᵀ.  Variances are sums of squares of rows of L (or
    # of E L, H L), so a small variance obtained by cancellation of large correlated terms (the
    # clock-aligned angular velocity at t_fc, the navigation errors δx − δx̂) carries round-off of
    # eps·κ instead of eps·κ² as in C-form (κ: ratio of the contributing to the resulting 1σ)
    G0 = np.asarray(lin.compiled("initial")(cl.k)[1])
    S0 = source_variances(sc)
    L = G0[act] * np.sqrt(S0)
    L = L[:, np.any(L != 0, axis=0)]
    E = nav_error_matrix(parameters=False)[:, act]     # the recorded histories: r, v and θ
    yfun = output_function(cl)

    t2 = time.perf_counter()
    lin.compiled("rate")  # load the event-shaping derivatives outside the timed loop
    timing["build_s"] = time.perf_counter() - t2
    t2 = time.perf_counter()
    steps = fl.step_index()
    H_all = output_jacobians(yfun, fl.z[steps])[:, :, act]
    rec = _Recorder(fl, E, H_all, act, steps)
    L = eng.forward(L, Q, rec.visit)
    sig_filter = filter_covariance_history(cl, fl, (G0 * S0) @ G0.T)
    timing["propagation_s"] = time.perf_counter() - t2
    if rec.min_eig < -1e-9:
        warnings.warn(f"lincov: augmented covariance lost positive semi-definiteness "
                      f"(min eigenvalue / max = {rec.min_eig:.3g})")
    Dd, Nn, Oo = (np.sqrt(np.maximum(v, 0)) for v in rec.histories())
    off, sig_disp = 0, {}
    for b in DISP_KEYS:
        k = 1 if b == "m" else 3
        sig_disp[b] = Dd[:, off:off + k]
        off += k
    sig_nav = {"r": Nn[:, 0:3], "v": Nn[:, 3:6], "theta": Nn[:, 6:9]}
    res = LinCovResult(np.array(rec.times), sig_disp, sig_nav, sig_filter, Oo,
                       rec.key, 0.0, rec.key["t_meco"]["C"], fl, eng, G0[act], S0, Q,
                       event_sigma_s=rec.event_sigma, min_eig_rel=rec.min_eig, timing=timing, output_rows=H_all,
                       closed_loop=cl)
    tr, _ = res.end_event()
    res.burn_time_sigma_s = rec.event_sigma[tr.name] if tr is not None else 0.0
    res.wall_s = time.perf_counter() - t_wall
    return res


class _Recorder:
    """What LinCov keeps of the forward sweep: 1σ histories at step starts, key-point factors, event-time
    sigmas and the PSD check (after every event and every 200th operation).  A step's navigation errors
    E C Eᵀ and outputs H_n C H_nᵀ are one :meth:`~symascent.lincov.factor.Factor.variances_split` of the
    stacked rows [E; H_n] (the same numbers as two calls, at half the per-step overhead), the
    dispersions :meth:`~symascent.lincov.factor.Factor.variances_x` of their rows only (as selected rows
    of that stack they would differ by an ulp: a row sum over a column-major L_x runs in another order)."""

    def __init__(self, fl, E, H_all, act, steps):
        self.fl, self.E, self.H_all, self.act = fl, E, H_all, act
        self.step_pos = {int(j): n for n, j in enumerate(steps)}
        self.at_key: dict = {}
        for name, idx in fl.key_index().items():
            self.at_key.setdefault(idx, []).append(name)
        self.times, self.disp, self.rows = [], [], []
        self.key, self.event_sigma = {}, {}
        self.min_eig = np.inf
        pos = {int(i): n for n, i in enumerate(act)}
        self.disp_all = np.concatenate([np.arange(pos[STATE.tslice(b).start], pos[STATE.tslice(b).stop - 1] + 1)
                                        for b in DISP_KEYS])
        self.split = None
        self.prev = None

    def histories(self) -> tuple:
        """The variances at the step starts: dispersions, navigation errors, outputs (K × ·)."""
        return (np.array(self.disp),) + tuple(np.split(np.array(self.rows), [len(self.E)], axis=1))

    def visit(self, j, F, lop):
        fl = self.fl
        if self.prev is not None and (self.prev[1].event or self.prev[0] % 200 == 0):
            L = F.dense()
            C = L @ L.T
            ev = np.linalg.eigvalsh(0.5 * (C + C.T))
            self.min_eig = min(self.min_eig, ev[0] / max(ev[-1], 1e-300))
        for name in self.at_key.get(j, ()):
            if name not in self.key:
                L = F.dense()
                C = L @ L.T
                nt = STATE.nt
                Cf = np.zeros((nt, nt))
                Cf[np.ix_(self.act, self.act)] = 0.5 * (C + C.T)
                Lf = np.zeros((nt, L.shape[1]))
                Lf[self.act] = L
                self.key[name] = {"time_s": fl.key_time(name), "C": Cf, "L": Lf}
        n = self.step_pos.get(j)
        if n is not None:
            self.times.append(fl.ops[j].t if j < len(fl.ops) else fl.t_end)
            if self.split is None:                   # the rows by the factor's parameter / other columns, once
                k = len(self.E)                      # E's rows, then H_n's
                Mc, Mx = np.zeros((k + self.H_all.shape[1], len(F.c))), np.zeros((k + self.H_all.shape[1], len(F.x)))
                Mc[:k], Mx[:k] = self.E[:, F.c], self.E[:, F.x]
                pos_x = np.full(len(self.act), -1)
                pos_x[F.x] = np.arange(len(F.x))
                ix = pos_x[self.disp_all]
                ix = ix if np.all(ix >= 0) else None       # (a dispersion coordinate among the parameters)
                self.split = (Mc, Mx, self.H_all[:, :, F.c], self.H_all[:, :, F.x], k, ix)
            Mc, Mx, Hc, Hx, k, ix = self.split
            Mc[k:], Mx[k:] = Hc[n], Hx[n]
            self.disp.append(F.variances()[self.disp_all] if ix is None else F.variances_x(ix))
            self.rows.append(F.variances_split(Mc, Mx))
        if lop is not None and lop.event:
            self.event_sigma[lop.event] = float(np.sqrt(F.variances_of(lop.dpsi[None])[0])) / abs(lop.psidot)
        self.prev = (j, lop) if lop is not None else None
