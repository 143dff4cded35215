"""Generic multi-phase optimal control by Legendre–Gauss–Radau (Radau IIA) collocation.

A problem is a chain of phases p = 0 … P−1.  Each phase has the same state x (nx) and control u
(nu) and one autonomous dynamics ẋ = f(x, u, π_p) whose parameter vector π_p (e.g. thrust and mass
flow of the engines burning in that phase) is the phase's own; its duration T_p is fixed or free
within bounds.  Phases are linked by jump maps x_{p+1}(0) = J_p(x_p(T_p), t_p) (staging: drop an
inert mass; position, velocity and time are continuous).  A phase may end on a condition
Ψ_p(x_p(T_p), t_p, ρ_p) = 0 (its duration then is free).  The first state is fixed; the last one obeys
equality terminal conditions ψ(x_f) = 0 (if given) and the objective φ(x_f, t_f) is minimised.
Optional path constraints c(x) ∈ [lb, ub] hold at every collocation point, and a unit-vector control
(|u| = 1, the thrust direction) can be imposed.

Phases, their propulsion π_p, durations and jump maps come from a
:class:`~symascent.closedloop.flightplan.FlightPlan` (:func:`problem_from_plan`): the chain of phases
from the plan's first phase along its transitions to the end of the flight; each phase's ``rates`` map
is f and its ``propulsion`` is π_p; a time-triggered transition fixes the duration of the phase it
ends, a state-triggered one frees it (bounded by the phase's ``max_duration_s``) and imposes its
trigger Ψ = 0 at the phase's end (on the last phase: the terminal conditions); each transition's
``jump`` map (z, t) → z links the phases.  A plan map may take the plan's parameter vector k as one
more, last input (Ψ(z, t, p, k), J(z, t, k)); it then gets ``Problem.k``.  The transcription knows
nothing of a particular vehicle.

Transcription: each phase is cut into N_p intervals of lengths h_j = φ_j T_p (mesh fractions φ_j,
Σφ_j = 1); on each interval the state is the degree-d polynomial through its start and the d Radau
points τ_1 … τ_d = 1, the control is given at the Radau points, and the collocation conditions
Σ_k D_jk X_k = h f(X_j, U_j, π) hold at τ_1 … τ_d (order 2d − 1 for the state).  One CasADi SX
Function of one interval is mapped over all intervals of all phases (``F.map``), the whole NLP is
SX and solved by Ipopt with the exact Hessian.  All quantities are expected nondimensional (the
caller scales).

Mesh refinement (:func:`solve_refined`): after each solve the local error of every interval is the
difference between its collocated end state and an accurate DOP853 integration of the interval from
its collocated start under the interpolated control, relative to 1 + |x|.  Intervals above the
tolerance are split, the previous solution interpolated onto the new mesh as the guess, and the loop
ends when every interval is within tolerance *and* the objective moved by less than its tolerance.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cache

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
IPOPT_DEFAULTS = {"print_level": 0, "sb": "yes", "mu_strategy": "adaptive", "tol": 1e-9,
                  "max_iter": 1000}


class OptimizationFailed(RuntimeError):
    """Ipopt did not converge; ``status`` is its return status."""

    def __init__(self, what: str, status: str):
        self.status = status
        super().__init__(f"{what}: Ipopt did not converge (status {status})")


@dataclass(frozen=True)
class PhaseSpec:
    """One phase: dynamics parameters π, duration (fixed, or the guess if ``free``) and its bounds;
    optionally an end condition Ψ(x, t, ρ) = 0 at the phase's end (``end``, ρ = ``end_params``)."""
    name: str
    params: tuple
    duration: float
    free: bool = False
    duration_bounds: tuple = (0.0, np.inf)
    end: ca.Function | None = None
    end_params: tuple = ()


@dataclass
class Problem:
    """A multi-phase problem (nondimensional).  Functions are CasADi Functions (SX preferred):

    f(x, u, π) → ẋ; jumps[p](x⁻, t) → x⁺ between phases p and p+1; terminal(x_f) → ψ (= 0; None:
    none beyond the phases' end conditions); objective(x_f, t_f) → scalar (minimised); path(x) → c
    with path_lb ≤ c ≤ path_ub."""
    nx: int
    nu: int
    f: ca.Function
    phases: list
    jumps: list
    x0: np.ndarray
    terminal: ca.Function | None
    objective: ca.Function
    t0: float = 0.0
    path: ca.Function | None = None
    path_lb: np.ndarray | None = None
    path_ub: np.ndarray | None = None
    unit_control: bool = True
    x_lb: np.ndarray | None = None
    x_ub: np.ndarray | None = None
    plan: object = None                # the FlightPlan the problem was built from (problem_from_plan)
    k: tuple = ()                      # values of the plan maps' parameter vector k (their optional last input)


def call_map(f: ca.Function, *args, k=()):
    """Evaluate a jump or trigger map on ``args``, appending the parameter vector k when the map takes it
    as its last input (one input more than ``args``)."""
    return f(*args, ca.DM(k)) if f.n_in() == len(args) + 1 else f(*args)


def plan_chain(plan) -> list:
    """(phase, the transition ending it) in flight order: from the plan's first phase along its (non-
    failure) transitions to the end of the flight.  Each phase must be left by exactly one transition."""
    chain, ph = [], plan.phases[0]
    for _ in plan.phases:
        out = plan.leaving(ph.name)
        if len(out) != 1:
            raise ValueError(f"multi-phase: phase '{ph.name}' is left by {len(out)} transitions (one expected)")
        chain.append((ph, out[0]))
        if out[0].target is None:
            return chain
        ph = plan.phase(out[0].target)
    raise ValueError("multi-phase: the flight plan's transitions do not reach the end of the flight")


def _phase_spec(plan, ph, tr, entering, t_entry, t_of) -> PhaseSpec:
    """The transcription's view of one plan phase; ``t_of`` holds the known absolute transition times."""
    if ph.rates is None:
        raise ValueError(f"multi-phase: phase '{ph.name}' has no rates map")
    if tr.state_triggered:
        if ph.max_duration_s is None:
            raise ValueError(f"multi-phase: phase '{ph.name}' ends on a trigger but has no max_duration_s")
        return PhaseSpec(ph.name, tuple(ph.propulsion), ph.max_duration_s, True, (0.0, ph.max_duration_s),
                         plan.maps[tr.trigger], tuple(tr.params))
    if tr.after is not None and tr.after == entering:
        duration = tr.delay_s            # exactly the delay (no round trip through absolute times)
    else:
        t_end = tr.at_s if tr.after is None else t_of.get(tr.after)
        if t_end is None or t_entry is None:
            raise ValueError(f"multi-phase: transition '{tr.name}' is timed from a free time")
        duration = t_end + (0.0 if tr.after is None else tr.delay_s) - t_entry
    return PhaseSpec(ph.name, tuple(ph.propulsion), duration)


def problem_from_plan(plan, x0, objective: ca.Function, *, t0: float = 0.0, **options) -> "Problem":
    """The multi-phase problem of a flight plan: its phases in flight order (:func:`plan_chain`), each
    with its ``rates`` map and ``propulsion``, durations fixed by time-triggered transitions or free under
    state-triggered ones (whose trigger = 0 is imposed at the phase's end), linked by the transitions'
    jump maps (none: continuous state).  ``x0``, ``objective`` and ``options`` (path, bounds,
    ``unit_control``) are the problem's own.  All phases must share one rates map (π carries the rest)."""
    chain = plan_chain(plan)
    rates = {ph.rates for ph, _ in chain}
    if len(rates) != 1:
        raise ValueError(f"multi-phase: the phases use different rates maps {sorted(map(str, rates))}")
    f = plan.maps[rates.pop()]
    phases, jumps, t_of, t_entry, entering = [], [], {}, t0, None
    for k, (ph, tr) in enumerate(chain):
        spec = _phase_spec(plan, ph, tr, entering, t_entry, t_of)
        phases.append(spec)
        t_entry = None if spec.free or t_entry is None else t_entry + spec.duration
        t_of[tr.name], entering = t_entry, tr.name
        if k + 1 < len(chain):
            jumps.append(plan.maps[tr.jump] if tr.jump is not None else _identity_jump(f.size1_in(0)))
    return Problem(f.size1_in(0), f.size1_in(1), f, phases, jumps, np.asarray(x0, float), None, objective,
                   t0=t0, plan=plan, **options)


def _identity_jump(nx: int) -> ca.Function:
    x, t = ca.SX.sym("x", nx), ca.SX.sym("t")
    return ca.Function("continuous", [x, t], [x])


@cache
def radau(d: int):
    """Radau points τ_0 = 0, τ_1 … τ_d = 1 and the differentiation matrix D (d × (d+1))."""
    tau = np.r_[0.0, ca.collocation_points(d, "radau")]
    D = np.zeros((d, d + 1))
    for k in range(d + 1):
        others = [tau[m] for m in range(d + 1) if m != k]
        p = np.poly1d(others, r=True) / np.prod([tau[k] - t for t in others])
        D[:, k] = np.polyder(p)(tau[1:])
    return tau, D


def lagrange(nodes, values, s):
    """Values (n, len(nodes)) of the interpolating polynomial at points s (array) → (n, len(s))."""
    s = np.atleast_1d(s)
    out = np.zeros((values.shape[0], s.size))
    for k, tk in enumerate(nodes):
        lk = np.ones_like(s)
        for m, tm in enumerate(nodes):
            if m != k:
                lk = lk * (s - tm) / (tk - tm)
        out += np.outer(values[:, k], lk)
    return out


def uniform_mesh(counts) -> list:
    """Equal interval fractions: one array per phase."""
    return [np.full(n, 1.0 / n) for n in counts]


@dataclass
class Solution:
    """Collocated solution: per phase X (nx, N d + 1), U (nu, N d), duration, start time, mesh."""
    problem: Problem
    mesh: list
    degree: int
    X: list
    U: list
    durations: np.ndarray
    objective: float
    status: str
    iterations: int
    solve_s: float
    build_s: float
    stats: dict = field(default_factory=dict)

    @property
    def t_starts(self) -> np.ndarray:
        return self.problem.t0 + np.r_[0.0, np.cumsum(self.durations)[:-1]]

    def _locate(self, p: int, t):
        """Interval index and local τ ∈ [0, 1] of times t in phase p."""
        edges = np.r_[0.0, np.cumsum(self.mesh[p])] * self.durations[p]
        s = np.clip(np.asarray(t, float) - self.t_starts[p], 0.0, edges[-1])
        j = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, len(self.mesh[p]) - 1)
        return j, (s - edges[j]) / (edges[j + 1] - edges[j])

    def state(self, p: int, t) -> np.ndarray:
        """Collocation polynomial of the state at times t of phase p → (nx, len(t))."""
        tau, _ = radau(self.degree)
        j, s = self._locate(p, t)
        d = self.degree
        out = np.zeros((self.problem.nx, np.size(t)))
        for jj in np.unique(j):
            m = j == jj
            out[:, m] = lagrange(tau, self.X[p][:, jj * d: jj * d + d + 1], s[m])
        return out

    def control(self, p: int, t) -> np.ndarray:
        """Control polynomial through the Radau points of each interval → (nu, len(t))."""
        tau, _ = radau(self.degree)
        j, s = self._locate(p, t)
        d = self.degree
        out = np.zeros((self.problem.nu, np.size(t)))
        for jj in np.unique(j):
            m = j == jj
            out[:, m] = lagrange(tau[1:], self.U[p][:, jj * d: jj * d + d], s[m])
        return out

    def times(self, p: int) -> np.ndarray:
        """Times of the state points of phase p (start, then the Radau points of every interval)."""
        tau, _ = radau(self.degree)
        edges = np.r_[0.0, np.cumsum(self.mesh[p])] * self.durations[p]
        h = np.diff(edges)
        pts = (edges[:-1, None] + h[:, None] * tau[None, 1:]).ravel()
        return self.t_starts[p] + np.r_[0.0, pts]

    def interval_control(self, p: int, j: int):
        """Fast control of interval j of phase p: (t_a, t_b, u(t)) with u the polynomial through
        the interval's Radau points (normalised to a unit vector if the problem's control is)."""
        tau, _ = radau(self.degree)
        d = self.degree
        edges = self.t_starts[p] + np.r_[0.0, np.cumsum(self.mesh[p])] * self.durations[p]
        ta, tb = edges[j], edges[j + 1]
        C = np.linalg.solve(np.vander(tau[1:], d, increasing=True), self.U[p][:, j * d: j * d + d].T).T
        unit = self.problem.unit_control

        def u(t):
            v = C @ ((t - ta) / (tb - ta)) ** np.arange(d)
            return v / np.sqrt(v @ v) if unit else v
        return ta, tb, u

    @property
    def n_intervals(self) -> list:
        return [len(m) for m in self.mesh]


class Transcription:
    """The NLP of one mesh: built once (SX, mapped interval Function), solvable from any guess."""

    def __init__(self, prob: Problem, mesh: list, degree: int = 3, ipopt: dict | None = None):
        t0 = time.perf_counter()
        self.prob, self.mesh, self.d = prob, [np.asarray(m, float) for m in mesh], degree
        self._layout()
        nlp, self.lbg, self.ubg = self._nlp()
        opts = {**IPOPT_DEFAULTS, **(ipopt or {})}
        self.solver = ca.nlpsol("multiphase", "ipopt", nlp, {"print_time": False, "ipopt": opts})
        self.build_s = time.perf_counter() - t0

    def _layout(self):
        P, nx, nu, d = self.prob, self.prob.nx, self.prob.nu, self.d
        self.Xs, self.Us, self.Ts, blocks = [], [], [], []
        for k, ph in enumerate(P.phases):
            n = len(self.mesh[k]) * d
            X = ca.SX.sym(f"X{k}", nx, n + 1)
            U = ca.SX.sym(f"U{k}", nu, n)
            T = ca.SX.sym(f"T{k}") if ph.free else ca.SX(ph.duration)
            self.Xs.append(X), self.Us.append(U), self.Ts.append(T)
            blocks += [ca.vec(X), ca.vec(U)] + ([T] if ph.free else [])
        self.w = ca.vertcat(*blocks)

    def _interval_function(self) -> ca.Function:
        P, nx, nu, d = self.prob, self.prob.nx, self.prob.nu, self.d
        _, D = radau(d)
        npar = len(P.phases[0].params)
        Xi, Ui = ca.SX.sym("X", nx, d + 1), ca.SX.sym("U", nu, d)
        h, pi = ca.SX.sym("h"), ca.SX.sym("p", npar)
        fm = P.f.map(d)
        res = ca.mtimes(Xi, D.T) - h * fm(Xi[:, 1:], Ui, ca.repmat(pi, 1, d))
        return ca.Function("colloc", [Xi, Ui, h, pi], [res])

    def _nlp(self):
        """Collocation (mapped), unit control, path, links, terminal; objective."""
        P, d = self.prob, self.d
        Xc, Uc, H, Pi = [], [], [], []
        for k, ph in enumerate(P.phases):
            N = len(self.mesh[k])
            Xc += [self.Xs[k][:, j * d: j * d + d + 1] for j in range(N)]
            Uc.append(self.Us[k])
            H.append(ca.DM(self.mesh[k]).T * self.Ts[k])
            Pi.append(ca.repmat(ca.DM(ph.params), 1, N))
        Ntot = len(Xc)
        F = self._interval_function().map(Ntot)
        g, lb, ub = [], [], []

        def add(expr, lo, hi):
            expr = ca.vec(expr)
            g.append(expr), lb.append(np.broadcast_to(lo, expr.shape[0]).astype(float))
            ub.append(np.broadcast_to(hi, expr.shape[0]).astype(float))

        add(F(ca.horzcat(*Xc), ca.horzcat(*Uc), ca.horzcat(*H), ca.horzcat(*Pi)), 0.0, 0.0)
        Uall = ca.horzcat(*Uc)
        if P.unit_control:
            add(ca.sum1(Uall ** 2) - 1.0, 0.0, 0.0)
        if P.path is not None:
            Xpts = ca.horzcat(*[X[:, 1:] for X in self.Xs])
            pm = P.path.map(Xpts.shape[1])
            add(pm(Xpts), np.tile(P.path_lb, Xpts.shape[1]), np.tile(P.path_ub, Xpts.shape[1]))
        t_end = [P.t0 + sum(self.Ts[: k + 1]) for k in range(len(P.phases))]
        for k, J in enumerate(P.jumps):
            add(self.Xs[k + 1][:, 0] - call_map(J, self.Xs[k][:, -1], t_end[k], k=P.k), 0.0, 0.0)
        for k, ph in enumerate(P.phases):
            if ph.end is not None:
                add(call_map(ph.end, self.Xs[k][:, -1], t_end[k], ca.DM(ph.end_params), k=P.k), 0.0, 0.0)
        if P.terminal is not None:
            add(P.terminal(self.Xs[-1][:, -1]), 0.0, 0.0)
        tf = P.t0 + sum(self.Ts[k] for k in range(len(P.phases)))
        J = P.objective(self.Xs[-1][:, -1], tf)
        return ({"x": self.w, "f": J, "g": ca.vertcat(*g)}, np.concatenate(lb), np.concatenate(ub))

    def _bounds(self):
        P, nx, nu = self.prob, self.prob.nx, self.prob.nu
        lbx, ubx = [], []
        xl = np.full(nx, -np.inf) if P.x_lb is None else np.asarray(P.x_lb, float)
        xu = np.full(nx, np.inf) if P.x_ub is None else np.asarray(P.x_ub, float)
        for k, ph in enumerate(P.phases):
            n = len(self.mesh[k]) * self.d
            lo, hi = np.tile(xl, (n + 1, 1)), np.tile(xu, (n + 1, 1))
            if k == 0:
                lo[0], hi[0] = P.x0, P.x0
            lbx += [lo.ravel(), np.full(nu * n, -1.5 if P.unit_control else -np.inf)]
            ubx += [hi.ravel(), np.full(nu * n, 1.5 if P.unit_control else np.inf)]
            if ph.free:
                lbx.append([ph.duration_bounds[0]]), ubx.append([ph.duration_bounds[1]])
        return np.concatenate(lbx), np.concatenate(ubx)

    def pack(self, guess) -> np.ndarray:
        """Initial point from ``guess(p, t, T)`` → (X (nx, n), U (nu, n)) at absolute times t of
        phase p whose duration is T; ``guess.durations`` gives the phase durations."""
        P, tau = self.prob, radau(self.d)[0]
        T = np.asarray(guess.durations, float)
        t = P.t0
        out = []
        for k, ph in enumerate(P.phases):
            edges = np.r_[0.0, np.cumsum(self.mesh[k])] * T[k]
            pts = t + np.r_[0.0, (edges[:-1, None] + np.diff(edges)[:, None] * tau[None, 1:]).ravel()]
            X, U = guess(k, pts, T[k])
            out += [np.asarray(X, float).T.ravel(), np.asarray(U, float)[:, 1:].T.ravel()]
            if ph.free:
                out.append([T[k]])
            t += T[k]
        return np.concatenate(out)

    def solve(self, guess, lam=None) -> Solution:
        """Solve from a guess (see :meth:`pack`); raise :class:`OptimizationFailed` if Ipopt fails."""
        lbx, ubx = self._bounds()
        args = {"x0": np.clip(self.pack(guess), lbx, ubx), "lbx": lbx, "ubx": ubx, "lbg": self.lbg,
                "ubg": self.ubg}
        t0 = time.perf_counter()
        r = self.solver(**args)
        solve_s = time.perf_counter() - t0
        st = self.solver.stats()
        if st["return_status"] not in CONVERGED:
            raise OptimizationFailed("multi-phase NLP", st["return_status"])
        return self._unpack(np.array(r["x"]).ravel(), float(r["f"]), st, solve_s)

    def _unpack(self, w, f, st, solve_s) -> Solution:
        P, nx, nu, d = self.prob, self.prob.nx, self.prob.nu, self.d
        X, U, T, i = [], [], [], 0
        for k, ph in enumerate(P.phases):
            n = len(self.mesh[k]) * d
            X.append(w[i: i + nx * (n + 1)].reshape(n + 1, nx).T)
            i += nx * (n + 1)
            U.append(w[i: i + nu * n].reshape(n, nu).T)
            i += nu * n
            if ph.free:
                T.append(w[i])
                i += 1
            else:
                T.append(ph.duration)
        return Solution(P, self.mesh, d, X, U, np.array(T), f, st["return_status"],
                        int(st["iter_count"]), solve_s, self.build_s,
                        {k: st[k] for k in ("iter_count", "return_status") if k in st})


class _SolutionGuess:
    """A previous solution used as the guess on another mesh (interpolated)."""

    def __init__(self, sol: Solution):
        self.sol, self.durations = sol, sol.durations

    def __call__(self, p, t, T):
        U = self.sol.control(p, t)
        return self.sol.state(p, t), U / np.linalg.norm(U, axis=0) if self.sol.problem.unit_control else U


def interval_errors(sol: Solution, rtol: float = 1e-11) -> list:
    """Local error of every interval: |collocated end − DOP853 from collocated start| / (1 + |x|)."""
    P, d = sol.problem, sol.degree
    f = P.f
    out = []
    for p, ph in enumerate(P.phases):
        pi = np.asarray(ph.params, float)
        errs = np.zeros(len(sol.mesh[p]))
        for j in range(len(sol.mesh[p])):
            ta, tb, u = sol.interval_control(p, j)

            def rhs(t, x, u=u, pi=pi):
                return np.array(f(x, u(t), pi)).ravel()
            x0, x1 = sol.X[p][:, j * d], sol.X[p][:, j * d + d]
            r = solve_ivp(rhs, (ta, tb), x0, method="DOP853", rtol=rtol, atol=rtol)
            scale = 1.0 + np.max(np.abs(sol.X[p][:, j * d: j * d + d + 1]), axis=1)
            errs[j] = np.max(np.abs(r.y[:, -1] - x1) / scale)
        out.append(errs)
    return out


def refine(mesh: list, errors: list, tol: float, order: int, max_split: int = 4) -> list:
    """Split every interval with error e > tol into ⌈(e/tol)^(1/order)⌉ (≤ max_split) equal parts."""
    new = []
    for m, e in zip(mesh, errors):
        parts = []
        for frac, err in zip(m, e):
            n = 1 if err <= tol else int(min(max_split, max(2, np.ceil((err / tol) ** (1.0 / order)))))
            parts += [frac / n] * n
        new.append(np.array(parts))
    return new


def solve_refined(prob: Problem, mesh: list, guess, *, err_tol: float = 1e-7, obj_tol: float = 1e-6,
                  max_rounds: int = 6, degree: int = 3, ipopt: dict | None = None, say=lambda s: None):
    """Solve, estimate interval errors, refine, re-solve from the interpolated previous solution.

    Ends when every interval error ≤ ``err_tol`` and the objective moved by less than ``obj_tol``
    (absolute, in the problem's units) from the previous mesh.  Returns (solution, history)."""
    history, sol, prev, split_tol = [], None, None, err_tol
    for rnd in range(max_rounds):
        tr = Transcription(prob, mesh, degree, ipopt)
        sol = tr.solve(guess if sol is None else _SolutionGuess(sol))
        errs = interval_errors(sol)
        emax = float(max(e.max() for e in errs))
        moved = None if prev is None else abs(sol.objective - prev)
        history.append({"round": rnd, "intervals": sol.n_intervals, "objective": sol.objective,
                        "moved": moved, "max_error": emax, "iterations": sol.iterations,
                        "build_s": sol.build_s, "solve_s": sol.solve_s, "status": sol.status})
        say(f"  mesh {rnd}: intervals {sol.n_intervals} objective {sol.objective:.10f} "
            f"max err {emax:.2e} iter {sol.iterations} solve {sol.solve_s:.2f} s")
        if emax <= err_tol and moved is not None and moved < obj_tol:
            break
        prev = sol.objective
        new = refine(mesh, errs, split_tol, degree + 1)
        if all(len(a) == len(b) for a, b in zip(new, mesh)):
            split_tol *= 0.5    # all within tolerance but the optimum still moved: split finer
            new = refine(mesh, errs, split_tol, degree + 1)
            if all(len(a) == len(b) for a, b in zip(new, mesh)):
                new = [np.repeat(m / 2.0, 2) for m in mesh]
        mesh = new
    return sol, history
