"""The propellant-optimal ascent: direct multiple shooting (CasADi ``Opti`` + Ipopt) of the point-mass
ascent with free final time and the thrust direction as a controlled state,

    ṙ = v,  v̇ = g(r) + (F/m) û,  ṁ = −β,  u̇ = ω × u,  ω̇ = α = a₁ e₁ + a₂ e₂,

with û = u/|u|, e₁ = unit(u × h) (h: target-plane normal), e₂ = û × e₁, so the angular acceleration is
perpendicular to the thrust axis and the control a = (a₁, a₂) is piecewise constant over each shooting
interval.  Thrust and mass flow are constant (no throttle), so minimum propellant is minimum burn time.
The first ``profile.vertical_rise_s`` are flown vertically, fixed to the rotating planet (ω = ω_p,
α = 0), exactly as the seed's vertical rise.  The attitude motion is bounded by the ACS capability:
|ω| ≤ ω_max at every node and |α| ≤ α_max on every interval (:mod:`symascent.design.acs_limits`).
Terminal constraints: radius, speed and flight-path angle of Table 6.1 and r·h = v·h = 0 (the target
plane; downrange is free).

The solution is re-simulated from the pad by an adaptive Dormand–Prince integrator (scipy DOP853)
through the truth model's own rigid-body translational dynamics
(:func:`symascent.truth.models.rigid_body_rates`) under the same control history
(:func:`resimulate`); the insertion errors reported are those of the re-simulation.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import STATE, ClosedLoop
from symascent.config.geometry import geometry, plane_normal
from symascent.config.scenario import Scenario
from symascent.config.units import DEG
from symascent.design.acs_limits import ALPHA_MAX_DPS2, OMEGA_MAX_DPS
from symascent.design.ipopt import CONVERGED, OptimizationFailed, solve_opti
from symascent.math import orbit
from symascent.math import quaternion as qt
from symascent.math import smath as sm
from symascent.truth import models as plant


@dataclass(frozen=True)
class AscentModel:
    """SI constants of the point-mass ascent of one scenario."""
    mu: float
    thrust_n: float
    mdot_kgps: float
    m0_kg: float
    r0: np.ndarray
    v0: np.ndarray
    u0: np.ndarray              # thrust direction on the pad (body x = local up)
    omega_p_i: np.ndarray
    h_plane: np.ndarray         # unit target-plane normal
    R_d: float
    V_d: float
    gamma_d: float
    t_vr: float
    omega_max: float            # rad/s
    alpha_max: float            # rad/s²

    @classmethod
    def of(cls, sc: Scenario, omega_max_dps: float = OMEGA_MAX_DPS,
           alpha_max_dps2: float = ALPHA_MAX_DPS2) -> "AscentModel":
        g = geometry(sc)
        pp = plant.plant_params(sc)
        u0 = g.T_g2b.T @ np.array([1.0, 0.0, 0.0])          # body x in NED
        u0 = g.T_g2i @ u0
        h = plane_normal(sc.target.inclination_deg * DEG, sc.target.raan_deg * DEG)
        return cls(sc.planet.mu_m3ps2, pp.thrust_n, pp.mdot_kgps, pp.wet_mass_kg, g.r0_i.copy(),
                   g.v0_i.copy(), u0, g.omega_p_i.copy(), h, sc.planet.radius_m + sc.target.altitude_m,
                   sc.target.speed_mps, sc.target.fpa_deg * DEG, sc.profile.vertical_rise_s,
                   omega_max_dps * DEG, alpha_max_dps2 * DEG)

    @property
    def x0(self) -> np.ndarray:
        return np.concatenate([self.r0, self.v0, [self.m0_kg], self.u0, self.omega_p_i])


NX, NU = 13, 2
XSCALE = np.array([1e6] * 3 + [1e3] * 3 + [1e3] + [1.0] * 3 + [0.1] * 3)


def _frame(u, h):
    """Unit axes e₁ = unit(u × h), e₂ = û × e₁ perpendicular to the thrust axis."""
    uh = sm.unit(u)
    e1 = sm.unit(sm.cross(u, h))
    return uh, e1, sm.cross(uh, e1)


def ascent_rates(x, a, am: AscentModel):
    """Point-mass ascent with the thrust direction as a state (numpy or CasADi)."""
    r, v, m, u, w = x[0:3], x[3:6], x[6], x[7:10], x[10:13]
    uh, e1, e2 = _frame(u, am.h_plane)
    vdot = plant.gravity(r, am.mu) + (am.thrust_n / m) * uh
    return sm.vec(v, vdot, -am.mdot_kgps + 0 * m, sm.cross(w, u), a[0] * e1 + a[1] * e2)


def _rk4_function(am: AscentModel, substeps: int) -> ca.Function:
    x, a, h = ca.SX.sym("x", NX), ca.SX.sym("a", NU), ca.SX.sym("h")
    f = lambda x_, _t: ascent_rates(x_, a, am)
    hs = h / substeps
    xk = x
    for _ in range(substeps):
        xk = sm.rk4(f, xk, 0.0, hs)
    return ca.Function("ascent_interval", [x, a, h], [xk], ["x", "a", "h"], ["x_next"])


@dataclass
class OptimalAscent:
    """Solution of the optimal-ascent NLP (nodes and piecewise-constant controls)."""
    status: str
    success: bool
    t: np.ndarray               # node times, s (N+1)
    X: np.ndarray               # (N+1, 13) node states
    A: np.ndarray               # (N, 2) interval controls, rad/s²
    burn_time_s: float
    propellant_kg: float
    solve_s: float
    iterations: int
    n_vr: int                   # number of (fixed) vertical-rise intervals at the start
    model: AscentModel = field(repr=False, default=None)
    x_start: np.ndarray = field(repr=False, default=None)   # exact initial state (at t[0])


def _mesh(n_vr: int, n_fast: int, n_slow: int, t_fast: float, T_guess: float, t_vr: float):
    """Fixed vertical-rise intervals and the fractions of the free burn time T of the others."""
    h_vr = np.full(n_vr, t_vr / max(n_vr, 1))
    c_fast = np.full(n_fast, t_fast / n_fast / T_guess)
    c_slow = np.full(n_slow, (1.0 - c_fast.sum()) / n_slow)
    return h_vr, np.concatenate([c_fast, c_slow])


def closed_loop_guess(cl: ClosedLoop, fl, t: np.ndarray) -> np.ndarray:
    """Ascent states (r, v, m, u, ω_i) of a closed-loop flight, interpolated at times t."""
    idx = fl.step_index()
    tt = fl.times[idx]
    Z = fl.z[idx]
    S = STATE.unpack(Z)
    n = len(tt)
    U = np.empty((n, 3))
    W = np.empty((n, 3))
    for i in range(n):
        T = np.asarray(qt.qdcm(S["q_ib"][i]), float)
        U[i] = T[0]
        W[i] = T.T @ S["omega_b"][i]
    Y = np.hstack([S["r_i"], S["v_i"], S["m"], U, W])
    t = np.clip(t, tt[0], tt[-1])
    return np.column_stack([np.interp(t, tt, Y[:, j]) for j in range(NX)])


T_SCALE = 300.0             # burn-time variable scale, s


@dataclass
class Transcription:
    """The multiple-shooting NLP of one mesh: the Opti, its scaled variables (Xs, As, Ts) and the states,
    controls and free burn time in SI units (X, A, T)."""
    opti: ca.Opti
    Xs: ca.MX
    As: ca.MX
    Ts: ca.MX
    X: ca.MX
    A: ca.MX
    T: ca.MX


def transcribe(am: AscentModel, x_start: np.ndarray, h_vr: np.ndarray, c: np.ndarray, substeps: int,
               regularisation: float) -> Transcription:
    """Defects, initial state, ACS limits, terminal conditions and the objective (minimum time plus a small
    control-effort term) over ``len(h_vr)`` fixed vertical-rise intervals and free intervals of
    fractions ``c`` of the burn time."""
    n_vr = len(h_vr)
    N = n_vr + len(c)
    F = _rk4_function(am, substeps)
    opti = ca.Opti()
    Xs = opti.variable(NX, N + 1)
    As = opti.variable(NU, len(c))
    Ts = opti.variable()
    X = ca.diag(XSCALE) @ Xs
    T = T_SCALE * Ts
    A = am.alpha_max * As
    H = ca.horzcat(ca.DM(h_vr).T, T * ca.DM(c).T)
    Aall = ca.horzcat(ca.DM.zeros(NU, n_vr), A)
    Fm = F.map(N)
    Xn = Fm(X[:, :-1], Aall, H)
    opti.subject_to(ca.vec((Xn - X[:, 1:]) / XSCALE) == 0)
    opti.subject_to(Xs[:, 0] == x_start / XSCALE)
    # ACS limits
    W = X[10:13, :]
    opti.subject_to(ca.sum1(W ** 2).T / am.omega_max ** 2 <= 1)
    opti.subject_to(ca.sum1(As ** 2).T <= 1)
    opti.subject_to(opti.bounded(0.5, Ts, 2.0))
    # terminal conditions (km, m/s, rad)
    rN, vN = X[0:3, -1], X[3:6, -1]
    rn, vn = ca.norm_2(rN), ca.norm_2(vN)
    opti.subject_to((rn - am.R_d) / 1e3 == 0)
    opti.subject_to(vn - am.V_d == 0)
    opti.subject_to(ca.dot(rN, vN) / (rn * vn) - np.sin(am.gamma_d) == 0)
    opti.subject_to(ca.dot(rN, am.h_plane) / 1e3 == 0)
    opti.subject_to(ca.dot(vN, am.h_plane) == 0)
    # minimum time; the small control-effort term makes the control unique on the arcs where the
    # rate bound is active or the thrust direction barely moves (it changes the burn time by < 1 µs)
    opti.minimize(Ts + regularisation * ca.dot(ca.sum1(As ** 2).T, ca.DM(c)))
    return Transcription(opti, Xs, As, Ts, X, A, T)


def solve_optimal(sc: Scenario, guess=None, n_vr: int = 6, n_fast: int = 48, n_slow: int = 150,
                  t_fast_s: float = 12.0, substeps: int = 2, tol: float = 1e-10,
                  max_iter: int = 500, omega_max_dps: float = OMEGA_MAX_DPS,
                  alpha_max_dps2: float = ALPHA_MAX_DPS2, regularisation: float = 1e-6,
                  start: tuple[float, np.ndarray] | None = None,
                  raise_on_failure: bool = True) -> OptimalAscent:
    """Propellant-optimal ascent by direct multiple shooting (CasADi Opti + Ipopt).

    Mesh: ``n_vr`` fixed intervals over the vertical rise, then ``n_fast`` intervals over about
    ``t_fast_s`` (the pitch-over) and ``n_slow`` over the rest, all scaled with the free burn time;
    RK4 with ``substeps`` steps per interval.  ``guess``: (ClosedLoop, Flight) of a closed-loop
    nominal, used as the initial guess (states interpolated, controls zero); by default the
    scenario's own closed-loop nominal.  ``start = (t, x)`` optimises the rest of the ascent from
    the state x (r, v, m, u, ω_i) at t ≥ ``profile.vertical_rise_s`` instead of from the pad."""
    am = AscentModel.of(sc, omega_max_dps, alpha_max_dps2)
    if guess is None:
        cl = ClosedLoop(sc)
        guess = (cl, simulate.nominal(cl))
    cl, fl = guess
    if start is None:
        t_start, x_start = 0.0, am.x0
    else:
        t_start, x_start = float(start[0]), np.asarray(start[1], float)
        if t_start < am.t_vr:
            raise ValueError("start: must not be inside the vertical rise")
        n_vr = 0
    t_free = max(t_start, am.t_vr)
    T_guess = float(fl.t_meco) - t_free
    h_vr, c = _mesh(n_vr, n_fast, n_slow, t_fast_s, T_guess, am.t_vr)
    tr = transcribe(am, x_start, h_vr, c, substeps, regularisation)
    opti = tr.opti
    t_nodes0 = t_start + np.concatenate([[0.0], np.cumsum(np.concatenate([h_vr, T_guess * c]))])
    X0 = closed_loop_guess(cl, fl, t_nodes0)
    opti.set_initial(tr.Xs, (X0 / XSCALE).T)
    opti.set_initial(tr.As, 0.0)
    opti.set_initial(tr.Ts, T_guess / T_SCALE)
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "sb": "yes", "tol": tol, "constr_viol_tol": 1e-9,
                 "max_iter": max_iter, "mu_strategy": "adaptive"})
    t0 = time.perf_counter()
    sol, stats, error = solve_opti(opti)
    if sol is None:
        if raise_on_failure:
            raise OptimizationFailed("optimal ascent", stats.get("return_status", "unknown"), error)
        sol = opti.debug
    solve_s = time.perf_counter() - t0
    status = stats.get("return_status", "unknown")
    success = status in CONVERGED
    if not success and raise_on_failure:
        raise OptimizationFailed("optimal ascent", status)
    Xv = np.asarray(sol.value(tr.X)).T
    Av = np.atleast_2d(np.asarray(sol.value(tr.A))).reshape(NU, -1).T
    Tv = float(sol.value(tr.T))
    tn = t_start + np.concatenate([[0.0], np.cumsum(np.concatenate([h_vr, Tv * c]))])
    burn = float(tn[-1])
    return OptimalAscent(status, success, tn, Xv, np.vstack([np.zeros((n_vr, NU)), Av]), burn,
                         am.mdot_kgps * burn, solve_s, int(stats.get("iter_count", -1)), n_vr, am,
                         x_start.copy())


# -- independent re-simulation ------------------------------------------------------------------

def truth_rates(sc: Scenario, am: AscentModel):
    """RHS for the re-simulation through the truth model's rigid-body dynamics."""
    pp = plant.plant_params(sc)
    f_b = np.array([pp.thrust_n, 0.0, 0.0])
    zero3 = np.zeros(3)

    def rhs(_t, x, a):
        r, v, m, u, w = x[0:3], x[3:6], x[6], x[7:10], x[10:13]
        uh, e1, e2 = _frame(u, am.h_plane)
        T_i2b = np.vstack([uh, e1, e2])                    # body x along the thrust
        q = np.asarray(qt.dcm_to_q(T_i2b), float)
        rd, vd, _, _, md, _ = plant.rigid_body_rates(r, v, q, zero3, m, f_b, zero3, zero3, zero3, pp)
        return np.concatenate([rd, vd, [md], np.cross(w, u), a[0] * e1 + a[1] * e2])
    return rhs


def resimulate(sc: Scenario, opt: OptimalAscent, rtol: float = 1e-12, atol: float | None = None,
               samples_per_interval: int = 4) -> dict:
    """Fly the optimal control history from the pad with scipy's DOP853 through the truth dynamics.

    Returns the dense history (t, X) and the insertion quantities and errors at burnout."""
    am = opt.model
    rhs = truth_rates(sc, am)
    atol = atol if atol is not None else np.maximum(XSCALE * 1e-13, 1e-15)
    x = opt.x_start.copy()
    ts, Xs = [float(opt.t[0])], [x.copy()]
    for k in range(len(opt.t) - 1):
        a = opt.A[k]
        t_a, t_b = opt.t[k], opt.t[k + 1]
        te = np.linspace(t_a, t_b, samples_per_interval + 1)[1:]
        res = solve_ivp(rhs, (t_a, t_b), x, method="DOP853", rtol=rtol, atol=atol, args=(a,), t_eval=te)
        if res.status != 0:  # pragma: no cover
            raise RuntimeError(f"re-simulation failed in interval {k}: {res.message}")
        x = res.y[:, -1].copy()
        ts.extend(res.t)
        Xs.extend(res.y.T)
    ins = orbit.insertion_dict(x[0:3], x[3:6], sc.planet.radius_m)
    return {"t": np.array(ts), "X": np.array(Xs), "insertion": ins,
            "insertion_error": orbit.insertion_error(ins, sc.target),
            "propellant_kg": float(am.m0_kg - x[6]), "burn_time_s": float(opt.t[-1]), "x_final": x}

