"""Nominal ascent trajectory optimisation (``symascent optimize-nominal``).

Three trajectories from the pad to the Table 6.1 insertion conditions are compared:

``optimal``
    The propellant-optimal ascent.  Direct multiple shooting (CasADi ``Opti`` + Ipopt) of the
    point-mass ascent with free final time and the thrust direction as a controlled state:

        ṙ = v,  v̇ = g(r) + (F/m) û,  ṁ = −β,  u̇ = ω × u,  ω̇ = α = a₁ e₁ + a₂ e₂,

    with û = u/|u|, e₁ = unit(u × h) (h: target-plane normal), e₂ = û × e₁, so the angular
    acceleration is perpendicular to the thrust axis and the control a = (a₁, a₂) is piecewise
    constant over each shooting interval.  Thrust and mass flow are constant (no throttle), so
    minimum propellant is minimum burn time.  The first ``profile.vertical_rise_s`` are flown
    vertically, fixed to the rotating planet (ω = ω_p, α = 0), exactly as the seed's vertical rise.
    The attitude motion is bounded by the ACS capability: |ω| ≤ ω_max at every node and |α| ≤ α_max
    on every interval (:data:`OMEGA_MAX_DPS`, :data:`ALPHA_MAX_DPS2`).  Terminal constraints:
    radius, speed and flight-path angle of Table 6.1 and r·h = v·h = 0 (the target plane; downrange
    is free).  The solution is re-simulated from the pad by an adaptive Dormand–Prince integrator
    (scipy DOP853) through the truth model's own rigid-body translational dynamics
    (:func:`symascent.plant.models.rigid_body_rates`) under the same control history, and the
    insertion errors reported are those of the re-simulation.

``closed_loop_optimised``
    The seed's closed loop (vertical rise, trapezoidal pitch-over, PEG, fine count) with the
    open-loop parameters chosen to minimise the closed-loop propellant: pitch-over angle, azimuth
    of the pitch plane and slew ramp time are continuous variables, optimised by Ipopt with exact
    gradients from forward-mode AD through the whole closed-loop flight (:class:`ProfileLoop`); the
    PEG engage time (a whole number of steps, so a discrete variable) is chosen by a 1-D scan.  The
    true body rate and angular acceleration of the closed-loop flight are held within the same ACS
    limits.  The optimised profile is then flown by the standard closed-loop simulator.

``seed_profile``
    The closed loop with the scenario's own profile (the baseline reference).

ACS limits (chosen, documented in :data:`OMEGA_MAX_DPS`): the seed's nominal pitch-over commands a
7.3 deg/s, 3.65 deg/s² trapezoid, and the attitude control delivers a true peak body rate of
7.90 deg/s and a true peak angular acceleration of 4.64 deg/s² (PD tracking overshoot).  The ACS
capability is taken as these delivered peaks rounded up: **8 deg/s and 5 deg/s²**.  With these the
seed's own profile is admissible, and the optimal ascent, whose thrust direction obeys the same
bounds, is a lower bound for any closed-loop ascent that stays within them.

Non-convergence raises :class:`OptimizationFailed` with Ipopt's return status.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property
from types import SimpleNamespace

import casadi as ca
import numpy as np

from . import orbit
from . import quaternion as qt
from . import smath as sm
from .closedloop import STATE, ClosedLoop
from .config import Scenario
from .plant import models as plant
from .scenario import DEG, geometry, plane_normal

#: ACS capability: peak body rate (deg/s).  The seed's nominal pitch-over delivers 7.90 deg/s.
OMEGA_MAX_DPS = 8.0
#: ACS capability: peak body angular acceleration (deg/s²).  The seed's nominal delivers 4.64 deg/s².
ALPHA_MAX_DPS2 = 5.0

#: Ipopt return statuses accepted as converged
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


class OptimizationFailed(RuntimeError):
    """An optimisation did not converge; ``status`` is Ipopt's return status."""

    def __init__(self, what: str, status: str, detail: str = ""):
        self.what = what
        self.status = status
        super().__init__(f"{what}: Ipopt did not converge (status {status})" + (f": {detail}" if detail else ""))


# ================================================================================================
# 1. optimal ascent (direct multiple shooting)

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
    f = lambda x_: ascent_rates(x_, a, am)
    hs = h / substeps
    xk = x
    for _ in range(substeps):
        k1 = f(xk)
        k2 = f(xk + 0.5 * hs * k1)
        k3 = f(xk + 0.5 * hs * k2)
        k4 = f(xk + hs * k3)
        xk = xk + hs / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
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


def _mesh(n_vr: int, n_fast: int, n_slow: int, t_fast: float, T_guess: float, t_vr: float):
    """Fixed vertical-rise intervals and the fractions of the free burn time T of the others."""
    h_vr = np.full(n_vr, t_vr / n_vr)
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


def solve_optimal(sc: Scenario, guess=None, n_vr: int = 6, n_fast: int = 48, n_slow: int = 150,
                  t_fast_s: float = 12.0, substeps: int = 2, tol: float = 1e-10,
                  max_iter: int = 500, omega_max_dps: float = OMEGA_MAX_DPS,
                  alpha_max_dps2: float = ALPHA_MAX_DPS2, regularisation: float = 1e-6,
                  raise_on_failure: bool = True) -> OptimalAscent:
    """Propellant-optimal ascent by direct multiple shooting (CasADi Opti + Ipopt).

    ``guess``: (ClosedLoop, Flight) of a closed-loop nominal, used as the initial guess (states
    interpolated, controls zero); by default the scenario's own closed-loop nominal is flown."""
    from . import simulate
    am = AscentModel.of(sc, omega_max_dps, alpha_max_dps2)
    if guess is None:
        cl = ClosedLoop(sc)
        guess = (cl, simulate.nominal(cl))
    cl, fl = guess
    T_guess = float(fl.t_meco) - am.t_vr
    h_vr, c = _mesh(n_vr, n_fast, n_slow, t_fast_s, T_guess, am.t_vr)
    N = n_vr + len(c)
    F = _rk4_function(am, substeps)

    opti = ca.Opti()
    Xs = opti.variable(NX, N + 1)
    As = opti.variable(NU, len(c))
    Ts = opti.variable()
    T_SCALE = 300.0
    X = ca.diag(XSCALE) @ Xs
    T = T_SCALE * Ts
    A = am.alpha_max * As
    H = ca.horzcat(ca.DM(h_vr).T, T * ca.DM(c).T)
    Aall = ca.horzcat(ca.DM.zeros(NU, n_vr), A)
    Fm = F.map(N)
    Xn = Fm(X[:, :-1], Aall, H)
    opti.subject_to(ca.vec((Xn - X[:, 1:]) / XSCALE) == 0)
    opti.subject_to(Xs[:, 0] == am.x0 / XSCALE)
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

    t_nodes0 = np.concatenate([[0.0], np.cumsum(np.concatenate([h_vr, T_guess * c]))])
    X0 = closed_loop_guess(cl, fl, t_nodes0)
    opti.set_initial(Xs, (X0 / XSCALE).T)
    opti.set_initial(As, 0.0)
    opti.set_initial(Ts, T_guess / T_SCALE)
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "sb": "yes", "tol": tol, "constr_viol_tol": 1e-9,
                 "max_iter": max_iter, "mu_strategy": "adaptive"})
    t0 = time.perf_counter()
    try:
        sol = opti.solve()
        stats = opti.stats()
    except RuntimeError as exc:
        stats = opti.stats()
        status = stats.get("return_status", "unknown")
        if raise_on_failure:
            raise OptimizationFailed("optimal ascent", status, str(exc).splitlines()[-1]) from None
        sol = opti.debug
    solve_s = time.perf_counter() - t0
    status = stats.get("return_status", "unknown")
    success = status in CONVERGED
    if not success and raise_on_failure:
        raise OptimizationFailed("optimal ascent", status)
    Xv = np.asarray(sol.value(X)).T
    Av = np.atleast_2d(np.asarray(sol.value(A))).reshape(NU, -1).T
    Tv = float(sol.value(T))
    tn = np.concatenate([[0.0], np.cumsum(np.concatenate([h_vr, Tv * c]))])
    burn = am.t_vr + Tv
    return OptimalAscent(status, success, tn, Xv, np.vstack([np.zeros((n_vr, NU)), Av]), burn,
                         am.mdot_kgps * burn, solve_s, int(stats.get("iter_count", -1)), n_vr, am)


# -- independent re-simulation ------------------------------------------------------------------

def _truth_rates(sc: Scenario, am: AscentModel):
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
    from scipy.integrate import solve_ivp
    am = opt.model
    rhs = _truth_rates(sc, am)
    atol = atol if atol is not None else np.maximum(XSCALE * 1e-13, 1e-15)
    x = am.x0.copy()
    ts, Xs = [0.0], [x.copy()]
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
            "propellant_kg": float(am.m0_kg - x[6]), "burn_time_s": float(opt.t[-1])}


# ================================================================================================
# 2. the closed loop with the open-loop profile as an input, and its forward sensitivities

#: the continuous profile parameters, in the order of the vector p
PROFILE_KEYS = ("profile.pitch_angle_deg", "profile.azimuth_deg", "profile.slew_ramp_s")


def pad_T_g2b(az):
    """Pad attitude (body x up, body z toward the azimuth), :func:`symascent.scenario.T_g2b_pad`,
    for a numeric or symbolic azimuth."""
    ca_, sa = sm.cos(az), sm.sin(az)
    return sm.mat([[0.0, 0.0, -1.0], [-sa, ca_, 0.0], [ca_, sa, 0.0]])


def vertical_rise_command(t, az, fp):
    """:func:`symascent.fsw.guidance.vertical_rise_command` with the azimuth as an input."""
    from .fsw import guidance
    w = float(np.linalg.norm(fp.omega_p_i))
    T = sm.mtimes(sm.mtimes(pad_T_g2b(az), fp.pad_T_p2g), guidance.T_i2p(fp.xi0 + w * t))
    return qt.dcm_to_q(T), fp.omega_p_i + 0 * t


def pitchover_command(t, p, fp):
    """:func:`symascent.fsw.guidance.pitchover_command` with p = (θ_PO, azimuth, ramp, duration)."""
    from .fsw import guidance
    th_po, az, ramp, dur = p[0], p[1], p[2], p[3]
    q0, _ = vertical_rise_command(fp.t_vr_s, az, fp)
    prof = SimpleNamespace(t_vr_s=fp.t_vr_s, t_peg_s=fp.t_vr_s + dur, slew_ramp_s=ramp, pitch_rad=th_po)
    th, w = guidance.slew_profile(t - fp.t_vr_s, prof)
    q = qt.qmul(qt.qrot_axis(fp.slew_axis_b, th), q0)
    e_i = sm.mtimes(sm.T(qt.qdcm(q0)), fp.slew_axis_b)
    return q, w * e_i


@dataclass(frozen=True, eq=False)
class _ProfileModel(ClosedLoop):
    """The closed loop whose open-loop guidance reads the profile from the symbol ``p``."""
    p: object = None

    def command(self, z, t, mode):
        if mode == "vr":
            return vertical_rise_command(t, self.p[1], self.fp)
        if mode == "po":
            return pitchover_command(t, self.p, self.fp)
        return super().command(z, t, mode)


def profile_vector(sc: Scenario) -> np.ndarray:
    """(θ_PO rad, azimuth rad, slew ramp s) of a scenario."""
    p = sc.profile
    return np.array([p.pitch_angle_deg * DEG, p.azimuth_deg * DEG, p.slew_ramp_s])


def with_profile(sc: Scenario, p3, t_peg: float) -> Scenario:
    """The scenario flying the profile p3 = (θ_PO rad, azimuth rad, ramp s) with PEG engaged at t_peg."""
    return sc.replace(**{"profile.pitch_angle_deg": float(p3[0] / DEG),
                         "profile.azimuth_deg": float((p3[1] / DEG) % 360.0),
                         "profile.slew_ramp_s": float(p3[2]), "profile.peg_start_s": float(t_peg)})


@dataclass
class ProfileRun:
    """One closed-loop nominal flown with a profile, with sensitivities if requested."""
    p3: np.ndarray
    t_peg: float
    flight: object
    t_meco: float
    propellant_kg: float
    dt_meco_dp: np.ndarray | None      # (3,)
    S: list | None                      # S[j] = ∂z[j]/∂p3 (n × 3), for every recorded state


class ProfileLoop:
    """Closed-loop nominal as a function of the open-loop profile, with exact forward-mode AD.

    The vertical-rise and pitch-over steps and the initial state take p = (θ_PO, azimuth, ramp,
    duration) as an input; every op of the flight has a kernel that maps (z, ∂z/∂p₃) to
    (z⁺, ∂z⁺/∂p₃) with ∂z⁺/∂p₃ = (∂Φ/∂z) ∂z/∂p₃ + ∂Φ/∂p₃ (CasADi ``jtimes``, forward mode with three
    directions), compiled and cached like the other kernels.  Flying these along the ordinary
    schedule (:func:`symascent.simulate.fly`) gives the derivative of every state of the flight,
    hence of the burn time t_MECO = t_call + t_go,call of the last PEG call, with respect to the
    pitch-over angle, azimuth and ramp.  (The duration, tied to the PEG engage step, is discrete and
    not differentiated.)"""

    def __init__(self, sc: Scenario, compiled: bool = True):
        self.scenario = sc
        self.compiled = compiled
        self.p3 = ca.SX.sym("p3", 3)
        self.dur = ca.SX.sym("dur")
        self.model = _ProfileModel(sc, ca.vertcat(self.p3, self.dur))
        self.base = ClosedLoop(sc)

    # -- symbolic pieces ------------------------------------------------------------------------
    def initial_expr(self, p3):
        """Initial state (zero dispersions) with the pad attitude of the azimuth p3[1]."""
        g = geometry(self.scenario)
        z = STATE.unpack(np.asarray(self.base.initial(np.zeros(self.base.initial.size1_in(0)))).ravel())
        q0 = qt.dcm_to_q(sm.mtimes(sm.mtimes(pad_T_g2b(p3[1]), g.T_p2g), _T_i2p_np(g.xi0)))
        z = {k: ca.DM(v) for k, v in z.items()}
        z.update(q_ib=q0, omega_b=sm.mtimes(qt.qdcm(q0), ca.DM(g.omega_p_i)), qh_ib=q0, qhold_ib=q0)
        return STATE.pack(z)

    @cached_property
    def _functions(self) -> dict:
        """Value and value+sensitivity Functions of every op (uncompiled)."""
        M = self.model
        z, w, t, h, d = (ca.SX.sym("z", STATE.n), ca.SX.sym("w", M._sym["w"].numel()), ca.SX.sym("t"),
                         ca.SX.sym("h"), ca.SX.sym("d", 2))
        S = ca.SX.sym("S", STATE.n, 3)
        p3, dur = self.p3, self.dur
        out = {}
        for mode in ("vr", "po", "peg", "fc"):
            zn = M.step_expr(z, w, t, h, d, mode)
            if mode in ("vr", "po"):
                Sn = ca.jtimes(zn, z, S) + ca.jacobian(zn, p3)
                out["step_" + mode] = ca.Function(f"prof_step_{mode}", [z, w, t, h, d, p3, dur], [zn])
                out["sens_" + mode] = ca.Function(f"prof_sens_{mode}", [z, w, t, h, d, p3, dur, S],
                                                  [zn, ca.densify(Sn)])
            else:
                out["sens_" + mode] = ca.Function(f"prof_sens_{mode}", [z, w, t, h, d, S],
                                                  [zn, ca.densify(ca.jtimes(zn, z, S))])
        for ev, expr in (("peg_init", M.peg_init_expr), ("peg_update", M.peg_update_expr),
                         ("fc_event", M.fc_event_expr)):
            zn = expr(z, t)
            out["sens_" + ev] = ca.Function(f"prof_sens_{ev}", [z, t, S], [zn, ca.densify(ca.jtimes(zn, z, S))])
        z0 = self.initial_expr(p3)
        out["initial"] = ca.Function("prof_initial", [p3], [ca.densify(z0), ca.densify(ca.jacobian(z0, p3))])
        return out

    @cached_property
    def kernels(self) -> dict:
        """Numeric callables of :attr:`_functions` (compiled C when available, cached on disk)."""
        from .compile import maybe_compile, numpy_call
        fs = self._functions
        if self.compiled:
            fs = {k: maybe_compile(f) for k, f in fs.items()}
        return {k: numpy_call(f) for k, f in fs.items()}

    @cached_property
    def _values(self) -> dict:
        """Value-only numeric callables of every op (compiled, zero-copy evaluation)."""
        from .compile import maybe_compile, numpy_call
        fs = {"step_vr": self._functions["step_vr"], "step_po": self._functions["step_po"]}
        fs.update({"step_" + m: self.base.step_function(m) for m in ("peg", "fc")})
        fs.update({k: self.base.events[k] for k in ("peg_init", "peg_update", "fc_event")})
        if self.compiled:
            fs = {k: maybe_compile(f) for k, f in fs.items()}
        return {k: numpy_call(f) for k, f in fs.items()}

    # -- flying ---------------------------------------------------------------------------------
    def run(self, p3, t_peg: float, sens: bool = True) -> ProfileRun:
        """Fly the closed-loop nominal with profile p3 = (θ_PO rad, azimuth rad, ramp s), PEG at t_peg."""
        from . import simulate
        K = self.kernels
        p3 = np.asarray(p3, float)
        dur = float(t_peg) - self.scenario.profile.vertical_rise_s
        sc = self.scenario.replace(**{"profile.peg_start_s": float(t_peg)})
        cl = ClosedLoop(sc)
        z0, S0 = K["initial"](p3)
        z0 = z0.ravel()
        if sens:
            S = [S0]
            cur = {"S": S0}

            def prof(mode):
                f = K["sens_" + mode]

                def call(z, w, t, h, d):
                    zn, Sn = f(z, w, t, h, d, p3, dur, cur["S"].ravel(order="F"))
                    cur["S"] = Sn
                    S.append(Sn)
                    return zn.ravel()
                return call

            def plain(name, step):
                f = K["sens_" + name]
                if step:
                    def call(z, w, t, h, d):
                        zn, Sn = f(z, w, t, h, d, cur["S"].ravel(order="F"))
                        cur["S"] = Sn
                        S.append(Sn)
                        return zn.ravel()
                else:
                    def call(z, t):
                        zn, Sn = f(z, t, cur["S"].ravel(order="F"))
                        cur["S"] = Sn
                        S.append(Sn)
                        return zn.ravel()
                return call

            funcs = {"step_vr": prof("vr"), "step_po": prof("po"),
                     "step_peg": plain("peg", True), "step_fc": plain("fc", True),
                     "peg_init": plain("peg_init", False), "peg_update": plain("peg_update", False),
                     "fc_event": plain("fc_event", False)}
        else:
            S = None
            V = self._values
            funcs = {k: (lambda f_: lambda z, t: f_(z, t)[0].ravel())(V[k])
                     for k in ("peg_init", "peg_update", "fc_event")}
            funcs.update({"step_" + m: (lambda f_: lambda z, w, t, h, d: f_(z, w, t, h, d)[0].ravel())(V["step_" + m])
                          for m in ("peg", "fc")})
            funcs.update({"step_" + m: (lambda f_: lambda z, w, t, h, d: f_(z, w, t, h, d, p3, dur)[0].ravel())(V["step_" + m])
                          for m in ("vr", "po")})
        fl = simulate.fly(cl, z0, funcs=funcs)
        grad = None
        if sens:
            j = max(i for i, op in enumerate(fl.ops) if op.kind in ("peg_init", "peg_update"))
            grad = S[j + 1][STATE.slice("tgo_call")][0].copy()
        t_meco = float(fl.t_meco)
        mdot = self.base.pp.mdot_kgps
        return ProfileRun(p3, float(t_peg), fl, t_meco, mdot * t_meco, grad, S)


def _T_i2p_np(xi):
    from .scenario import T_i2p
    return T_i2p(xi)


# -- ACS-limit constraints along a closed-loop flight ------------------------------------------

def _limit_rows(run: ProfileRun, dt: float, t_end: float):
    """Indices (j, j+1) of the full steps starting before t_end."""
    ops = run.flight.ops
    return [j for j, op in enumerate(ops) if op.kind == "step" and op.t < t_end - 1e-9
            and abs(op.h - dt) < 1e-9]


def acs_usage(run: ProfileRun, dt: float, t_end: float | None = None, grad: bool = True):
    """True body rate |ω_b| at step starts and angular acceleration |Δω_b|/h over full steps.

    Returns (rate², accel², d rate²/dp₃, d accel²/dp₃) for the steps starting before t_end (all
    steps if None); gradients from the forward sensitivities of the run."""
    t_end = run.flight.t_meco if t_end is None else t_end
    rows = _limit_rows(run, dt, t_end)
    sl = STATE.slice("omega_b")
    Z = run.flight.z
    w0 = Z[rows][:, sl]
    w1 = Z[[j + 1 for j in rows]][:, sl]
    rate2 = np.sum(w0 ** 2, axis=1)
    dw = (w1 - w0) / dt
    acc2 = np.sum(dw ** 2, axis=1)
    if not grad:
        return rate2, acc2, None, None
    S0 = np.array([run.S[j][sl] for j in rows])            # (k, 3, 3)
    S1 = np.array([run.S[j + 1][sl] for j in rows])
    drate2 = 2 * np.einsum("ki,kij->kj", w0, S0)
    dacc2 = 2 * np.einsum("ki,kij->kj", dw, (S1 - S0) / dt)
    return rate2, acc2, drate2, dacc2


def peak_acs_usage(cl: ClosedLoop, fl) -> dict:
    """Peak true body rate (deg/s) and angular acceleration (deg/s², over full steps) of a flight."""
    run = ProfileRun(np.zeros(3), 0.0, fl, fl.t_meco, 0.0, None, None)
    r2, a2, _, _ = acs_usage(run, cl.dt, grad=False)
    return {"rate_dps": float(np.sqrt(r2.max()) / DEG), "accel_dps2": float(np.sqrt(a2.max()) / DEG)}


# -- Ipopt on the closed loop ------------------------------------------------------------------

class _ProfileProblem:
    """Objective (propellant − reference, kg) and ACS constraints of one engage time, cached by x.

    The Ipopt variables are the free components of p₃, scaled: x = (p₃ − offset)[free] / SCALE[free]
    with θ_PO in units of 10°, the azimuth in degrees from the scenario's, the ramp in seconds."""

    SCALE = np.array([10 * DEG, 1 * DEG, 1.0])

    def __init__(self, loop: ProfileLoop, t_peg: float, p3_fixed, free, prop_ref: float,
                 omega_max: float, alpha_max: float, window_s: float):
        self.loop, self.t_peg, self.prop_ref = loop, t_peg, prop_ref
        self.free = list(free)
        self.base = np.asarray(p3_fixed, float).copy()
        self.offset = np.array([0.0, loop.scenario.profile.azimuth_deg * DEG, 0.0])
        self.wmax2, self.amax2 = omega_max ** 2, alpha_max ** 2
        self.t_end = t_peg + window_s
        self.dt = loop.scenario.sim.dt_s
        self._val: dict = {}
        self._jac: dict = {}
        self.n_runs = self.n_sens = 0
        self.nx = len(self.free)
        # the number of constrained steps is fixed by the schedule up to t_end
        self.ng = 2 * len(_limit_rows(loop.run(self.base, t_peg, sens=False), self.dt, self.t_end))

    def p3(self, x):
        p = self.base.copy()
        p[self.free] = self.SCALE[self.free] * np.asarray(x, float).ravel() + self.offset[self.free]
        return p

    def x_of(self, p3):
        p3 = np.asarray(p3, float)
        return (p3[self.free] - self.offset[self.free]) / self.SCALE[self.free]

    def _store(self, k, run, r2, a2):
        self._val[k] = np.concatenate([[run.propellant_kg - self.prop_ref], r2 / self.wmax2, a2 / self.amax2])

    def value(self, x) -> np.ndarray:
        k = np.asarray(x, float).ravel().tobytes()
        if k not in self._val:
            run = self.loop.run(self.p3(x), self.t_peg, sens=False)
            self.n_runs += 1
            r2, a2, _, _ = acs_usage(run, self.dt, self.t_end, grad=False)
            self._store(k, run, r2, a2)
        return self._val[k]

    def jacobian(self, x) -> np.ndarray:
        k = np.asarray(x, float).ravel().tobytes()
        if k not in self._jac:
            run = self.loop.run(self.p3(x), self.t_peg, sens=True)
            self.n_sens += 1
            r2, a2, dr2, da2 = acs_usage(run, self.dt, self.t_end)
            mdot = self.loop.base.pp.mdot_kgps
            J = np.vstack([mdot * run.dt_meco_dp[None, :], dr2 / self.wmax2, da2 / self.amax2])
            self._jac[k] = (J * self.SCALE[None, :])[:, self.free]
            self._store(k, run, r2, a2)
        return self._jac[k]


class _Fun(ca.Callback):
    def __init__(self, name, prob: _ProfileProblem, opts=None):
        ca.Callback.__init__(self)
        self.prob, self.ny = prob, 1 + prob.ng
        self.construct(name, opts or {})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.prob.nx, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.ny, 1)

    def eval(self, arg):
        return [ca.DM(self.prob.value(np.asarray(arg[0]).ravel()))]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac = _Jac(name, self.prob, opts)
        return self._jac


class _Jac(ca.Callback):
    def __init__(self, name, prob: _ProfileProblem, opts=None):
        ca.Callback.__init__(self)
        self.prob, self.ny = prob, 1 + prob.ng
        self.construct(name, opts or {})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.prob.nx, 1) if i == 0 else ca.Sparsity.dense(self.ny, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.ny, self.prob.nx)

    def eval(self, arg):
        return [ca.DM(self.prob.jacobian(np.asarray(arg[0]).ravel()))]


@dataclass
class ProfileSolution:
    status: str
    success: bool
    t_peg: float
    p3: np.ndarray
    propellant_kg: float
    iterations: int
    solve_s: float
    n_runs: int
    n_sens: int


def optimise_profile_at(loop: ProfileLoop, t_peg: float, p3_start, prop_ref: float, free=(0, 1),
                        omega_max: float = OMEGA_MAX_DPS * DEG, alpha_max: float = ALPHA_MAX_DPS2 * DEG,
                        window_s: float = 8.0, tol: float = 1e-7, max_iter: int = 60,
                        raise_on_failure: bool = True) -> ProfileSolution:
    """Minimum closed-loop propellant over the ``free`` components of p₃ = (θ_PO, azimuth, ramp)
    for one PEG engage time (Ipopt, limited-memory Hessian, exact AD gradients), subject to the ACS
    limits on the true body rate and angular acceleration of every full step up to ``window_s``
    after engagement.  The other components stay at their values in ``p3_start``."""
    t0 = time.perf_counter()
    prob = _ProfileProblem(loop, t_peg, p3_start, free, prop_ref, omega_max, alpha_max, window_s)
    F = _Fun("closed_loop_profile", prob)
    x = ca.MX.sym("x", prob.nx)
    y = F(x)
    dur = t_peg - loop.scenario.profile.vertical_rise_s
    lo = np.array([20 * DEG, prob.offset[1] - 10 * DEG, 0.1])
    hi = np.array([89 * DEG, prob.offset[1] + 10 * DEG, 0.5 * dur])
    lbx, ubx = prob.x_of(lo), prob.x_of(hi)
    solver = ca.nlpsol("profile", "ipopt", {"x": x, "f": y[0], "g": y[1:]},
                       {"print_time": False,
                        "ipopt": {"print_level": 0, "sb": "yes", "hessian_approximation": "limited-memory",
                                  "tol": tol, "acceptable_tol": 1e-5, "acceptable_iter": 5,
                                  "max_iter": max_iter}})
    x0 = np.clip(prob.x_of(p3_start), lbx, ubx)
    res = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=-np.inf, ubg=1.0)
    st = solver.stats()
    status = st.get("return_status", "unknown")
    success = status in CONVERGED
    if not success and raise_on_failure:
        raise OptimizationFailed(f"closed-loop profile (PEG at {t_peg:g} s)", status)
    xs = np.asarray(res["x"]).ravel()
    return ProfileSolution(status, success, float(t_peg), prob.p3(xs), float(res["f"]) + prop_ref,
                           int(st.get("iter_count", -1)), time.perf_counter() - t0, prob.n_runs, prob.n_sens)
