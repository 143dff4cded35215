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
bounds, is a lower bound (to within its transcription error, about 0.02 kg) for any closed-loop
ascent that stays within them.  Each closed-loop entry reports ``within_acs_limits``; a scenario
whose own profile exceeds the limits can need more propellant once the limits are enforced.

Results (baseline; ``symascent optimize-nominal``):

=========================  ================  ============  =====================
ascent                     propellant (kg)   burn (s)      solve (s, warm cache)
=========================  ================  ============  =====================
optimal                    2654.822          325.436       ≈ 4 (39 Ipopt iter.)
closed loop, optimised     2655.792          325.555       ≈ 27 (scan of 4)
closed loop, seed profile  2655.999          325.581       0.5 (one flight)
=========================  ================  ============  =====================

The gap of the seed's closed loop to the optimum is 1.18 kg (0.044 %).  PEG accounts for almost
none of it: the optimal ascent flown from the seed run's own state at PEG engagement (13 s) uses
only 0.007 kg less than PEG does from there.  The gap is spent before PEG: the optimal pitch-over
is bang–coast–bang at the full 5 deg/s² and 8 deg/s and reaches the PEG attitude at ≈ 11.9 s,
about 1 s before the seed's (and every second spent at a steep attitude costs ≈ 0.9 kg).  The
closed loop cannot follow that: the commanded trapezoid has no acceleration feed-forward, so the
PD attitude loop overshoots the commanded rate by ≈ 8 % and the commanded acceleration by ≈ 27 %,
and any mismatch δ between the pitch-over end attitude and PEG's first command gives an
engagement transient of ω_n² δ ≈ 10 deg/s² per degree.  Within the limits the best profile
(PEG at 12.8 s, θ_PO = 58.28°, azimuth 292.83°, ramp 1.87 s; truth peaks exactly 8 deg/s and
5 deg/s²) saves 0.21 kg; PEG at 12.7 s cannot meet the limits at all.

Non-convergence raises :class:`OptimizationFailed` with Ipopt's return status (and so do a
re-simulation that misses the targets and an optimised closed loop outside the insertion
tolerances).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property
from types import SimpleNamespace

import casadi as ca
import numpy as np

from symascent.math import orbit
from symascent.math import quaternion as qt
from symascent.math import smath as sm
from symascent.closedloop.assembly import STATE, ClosedLoop
from symascent.config.scenario import Scenario
from symascent.truth import models as plant
from symascent.config.units import DEG
from symascent.config.geometry import T_i2p, geometry, plane_normal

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
    from symascent.closedloop import flight as simulate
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

    t_nodes0 = t_start + np.concatenate([[0.0], np.cumsum(np.concatenate([h_vr, T_guess * c]))])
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
    tn = t_start + np.concatenate([[0.0], np.cumsum(np.concatenate([h_vr, Tv * c]))])
    burn = float(tn[-1])
    return OptimalAscent(status, success, tn, Xv, np.vstack([np.zeros((n_vr, NU)), Av]), burn,
                         am.mdot_kgps * burn, solve_s, int(stats.get("iter_count", -1)), n_vr, am,
                         x_start.copy())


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


# ================================================================================================
# 2. the closed loop with the open-loop profile as an input, and its forward sensitivities

def pad_T_g2b(az):
    """Pad attitude (body x up, body z toward the azimuth), :func:`symascent.scenario.T_g2b_pad`,
    for a numeric or symbolic azimuth."""
    ca_, sa = sm.cos(az), sm.sin(az)
    return sm.mat([[0.0, 0.0, -1.0], [-sa, ca_, 0.0], [ca_, sa, 0.0]])


def vertical_rise_command(t, az, fp):
    """:func:`symascent.fsw.guidance.vertical_rise_command` with the azimuth as an input."""
    from symascent.fsw import guidance
    w = float(np.linalg.norm(fp.omega_p_i))
    T = sm.mtimes(sm.mtimes(pad_T_g2b(az), fp.pad_T_p2g), guidance.T_i2p(fp.xi0 + w * t))
    return qt.dcm_to_q(T), fp.omega_p_i + 0 * t


def pitchover_command(t, p, fp):
    """:func:`symascent.fsw.guidance.pitchover_command` with p = (θ_PO, azimuth, ramp, duration)."""
    from symascent.fsw import guidance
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
    pitch-over angle, azimuth and ramp.  The sensitivities are those of the flight's op sequence:
    the event times (fine count, MECO) are held, which is exact for t_MECO itself and for every
    state before the fine-count event.  The duration, tied to the PEG engage step, is discrete and
    not differentiated.

    Measured (baseline, 6344 ops with PEG at 10 Hz, compiled kernels): a value-only flight takes
    0.05–0.1 s, a flight with the three-direction sensitivities 0.1–0.2 s; building and compiling
    the kernels the first time about 20–30 s (cached on disk afterwards)."""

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
        q0 = qt.dcm_to_q(sm.mtimes(sm.mtimes(pad_T_g2b(p3[1]), g.T_p2g), T_i2p(g.xi0)))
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
        from symascent.io.compile import maybe_compile, numpy_call
        fs = self._functions
        if self.compiled:
            fs = {k: maybe_compile(f) for k, f in fs.items()}
        return {k: numpy_call(f) for k, f in fs.items()}

    @cached_property
    def _values(self) -> dict:
        """Value-only numeric callables of every op (compiled, zero-copy evaluation)."""
        from symascent.io.compile import maybe_compile, numpy_call
        fs = {"step_vr": self._functions["step_vr"], "step_po": self._functions["step_po"]}
        fs.update({"step_" + m: self.base.step_function(m) for m in ("peg", "fc")})
        fs.update({k: self.base.events[k] for k in ("peg_init", "peg_update", "fc_event")})
        if self.compiled:
            fs = {k: maybe_compile(f) for k, f in fs.items()}
        return {k: numpy_call(f) for k, f in fs.items()}

    # -- flying ---------------------------------------------------------------------------------
    def run(self, p3, t_peg: float, sens: bool = True) -> ProfileRun:
        """Fly the closed-loop nominal with profile p3 = (θ_PO rad, azimuth rad, ramp s), PEG at t_peg."""
        from symascent.closedloop import flight as simulate
        K = self.kernels
        p3 = np.asarray(p3, float)
        dur = float(t_peg) - self.scenario.profile.vertical_rise_s
        cl = ClosedLoop(with_profile(self.scenario, p3, t_peg))     # its schedule (and metadata)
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


# -- ACS-limit constraints along a closed-loop flight ------------------------------------------

def _limit_rows(run: ProfileRun, dt: float, t_end: float):
    """Indices j of the ops that are full steps (h = dt) starting before t_end."""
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


@dataclass
class ClosedLoopOptimum:
    best: ProfileSolution
    scan: list                  # every ProfileSolution tried, in order
    prop_ref: float
    solve_s: float


def optimise_closed_loop(sc: Scenario, loop: ProfileLoop | None = None, prop_ref: float | None = None,
                         t_peg_range: tuple[float, float] = (8.0, 20.0), max_points: int = 12,
                         **kw) -> ClosedLoopOptimum:
    """Best closed-loop profile: Ipopt over (θ_PO, azimuth, ramp) at each PEG engage time of a
    hill-climbing scan over whole steps from ``profile.peg_start_s``.

    The scan moves one step (``sim.dt_s``) at a time toward lower propellant, warm-starting each
    solve from the previous optimum, and stops at the first engage time that is no better, whose
    solve does not converge, or where the limits cannot be met (reported in ``scan``).  The solve at
    the scenario's own engage time must converge, otherwise :class:`OptimizationFailed` is raised."""
    t0 = time.perf_counter()
    loop = loop or ProfileLoop(sc)
    p_seed = profile_vector(sc)
    t_seed = sc.profile.peg_start_s
    if prop_ref is None:
        prop_ref = loop.run(p_seed, t_seed, sens=False).propellant_kg
    dt = sc.sim.dt_s
    kw.setdefault("free", (0, 1, 2))
    first = optimise_profile_at(loop, t_seed, p_seed, prop_ref, raise_on_failure=True, **kw)
    scan = [first]
    best = first
    for direction in (-1, 1):
        k = 1
        cur = first
        moved = False
        while len(scan) < max_points:
            tp = round(round((t_seed + direction * k * dt) / dt) * dt, 9)
            dur = tp - sc.profile.vertical_rise_s
            if not (t_peg_range[0] <= tp <= t_peg_range[1]) or dur < 4 * dt:
                break
            s = optimise_profile_at(loop, tp, cur.p3, prop_ref, raise_on_failure=False,
                                    **{"max_iter": 40, **kw})
            scan.append(s)
            if not s.success or s.propellant_kg >= cur.propellant_kg - 1e-6:
                break
            cur = s
            moved = True
            k += 1
        if cur.propellant_kg < best.propellant_kg:
            best = cur
        if moved:
            break
    return ClosedLoopOptimum(best, scan, prop_ref, time.perf_counter() - t0)


# ================================================================================================
# 3. histories, figures, report

#: insertion tolerances of the closed-loop nominal (magnitudes of the seed's Table 6.1 errors)
CLOSED_LOOP_TOLERANCES = {"altitude_m": 0.3, "speed_mps": 0.03, "fpa_deg": 0.007,
                          "inclination_deg": 1e-4, "raan_deg": 1e-4}
#: required accuracy of the re-simulated optimal ascent
RESIM_TOLERANCES = {"altitude_m": 1.0, "speed_mps": 0.05, "fpa_deg": 0.01,
                    "inclination_deg": 1e-3, "raan_deg": 1e-3}


def _downrange_km(r, t, r_site0, omega_p_i, radius_m):
    """Great-circle distance (km) from the launch site, which turns with the planet."""
    w = float(np.linalg.norm(omega_p_i))
    k = omega_p_i / w if w > 0 else np.array([0.0, 0.0, 1.0])
    c, s = np.cos(w * t)[:, None], np.sin(w * t)[:, None]
    site = r_site0 * c + np.cross(k, r_site0)[None, :] * s + (1 - c) * k * (k @ r_site0)
    cr = np.linalg.norm(np.cross(site, r), axis=1)
    dt_ = np.einsum("ij,ij->i", site, r)
    return radius_m * np.arctan2(cr, dt_) / 1e3


def history(sc: Scenario, t, r, u, m) -> dict:
    """Plotting histories: altitude, downrange, pitch (thrust axis from the local vertical), mass."""
    g = geometry(sc)
    rn = np.linalg.norm(r, axis=1)
    un = u / np.linalg.norm(u, axis=1)[:, None]
    pitch = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", un, r) / rn, -1.0, 1.0)))
    return {"t_s": np.asarray(t, float), "alt_km": (rn - sc.planet.radius_m) / 1e3,
            "downrange_km": _downrange_km(r, np.asarray(t, float), g.r0_i, g.omega_p_i, sc.planet.radius_m),
            "pitch_deg": pitch, "m_kg": np.asarray(m, float)}


def flight_history(cl: ClosedLoop, fl) -> dict:
    idx = fl.step_index()
    Z = STATE.unpack(fl.z[idx])
    u = np.array([np.asarray(qt.qdcm(q), float)[0] for q in Z["q_ib"]])
    return history(cl.scenario, fl.times[idx], Z["r_i"], u, Z["m"][:, 0])


def optimal_history(sc: Scenario, rs: dict) -> dict:
    X = rs["X"]
    return history(sc, rs["t"], X[:, 0:3], X[:, 7:10], X[:, 6])


STYLE = {"optimal": dict(color="k", lw=1.6, label="optimal (re-simulated)"),
         "closed_loop_optimised": dict(color="tab:green", lw=1.4, ls="--", label="closed loop, optimised profile"),
         "seed_profile": dict(color="tab:red", lw=1.2, ls=":", label="closed loop, seed profile")}


def figures(histories: dict, outdir, title: str = "") -> list:
    """Altitude vs downrange, pitch history and mass of the three ascents (PNG files)."""
    from pathlib import Path
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    paths = []

    def save(fig, name):
        FigureCanvasAgg(fig)
        p = outdir / name
        fig.savefig(p, dpi=110)
        paths.append(p)

    # altitude vs downrange (with the first 20 s enlarged)
    fig = Figure(figsize=(9.0, 5.5), layout="constrained")
    ax = fig.add_subplot()
    ins = ax.inset_axes([0.56, 0.08, 0.41, 0.42])
    for k, H in histories.items():
        ax.plot(H["downrange_km"], H["alt_km"], **STYLE[k])
        e = H["t_s"] <= 20.0
        ins.plot(H["downrange_km"][e], H["alt_km"][e], **{**STYLE[k], "label": None})
    ax.set_xlabel("downrange from launch site (km)")
    ax.set_ylabel("altitude (km)")
    ax.grid(True, lw=0.4, alpha=0.6)
    ax.legend(loc="upper left", fontsize=8)
    ins.set_title("first 20 s", fontsize=8)
    ins.tick_params(labelsize=7)
    ins.grid(True, lw=0.4, alpha=0.6)
    fig.suptitle(f"Altitude versus downrange{title}", fontsize=11)
    save(fig, "optimize_altitude_downrange.png")

    # pitch: thrust axis from the local vertical
    fig = Figure(figsize=(11.0, 4.8), layout="constrained")
    gs = fig.add_gridspec(1, 2, width_ratios=[1.0, 2.2])
    a1, a2 = fig.add_subplot(gs[0]), fig.add_subplot(gs[1])
    for k, H in histories.items():
        e = H["t_s"] <= 20.0
        a1.plot(H["t_s"][e], H["pitch_deg"][e], **STYLE[k])
        a2.plot(H["t_s"], H["pitch_deg"], **STYLE[k])
    for a in (a1, a2):
        a.grid(True, lw=0.4, alpha=0.6)
        a.set_xlabel("time since lift-off (s)")
    a1.set_ylabel("thrust axis from local vertical (deg)")
    a1.set_title("vertical rise and pitch-over", fontsize=9)
    a2.legend(loc="lower right", fontsize=8)
    fig.suptitle(f"Pitch history{title}", fontsize=11)
    save(fig, "optimize_pitch.png")

    # mass: the histories differ only in where they end, so the propellant is shown beside them
    fig = Figure(figsize=(11.0, 4.8), layout="constrained")
    gs = fig.add_gridspec(1, 2, width_ratios=[2.0, 1.0])
    ax, bx = fig.add_subplot(gs[0]), fig.add_subplot(gs[1])
    names, used = [], []
    for k, H in histories.items():
        ax.plot(H["t_s"], H["m_kg"], **STYLE[k])
        names.append(STYLE[k]["label"].replace(", ", "\n").replace(" (", "\n("))
        used.append(H["m_kg"][0] - H["m_kg"][-1])
    ax.set_xlabel("time since lift-off (s)")
    ax.set_ylabel("wet mass (kg)")
    ax.grid(True, lw=0.4, alpha=0.6)
    ax.legend(loc="upper right", fontsize=8)
    xs = np.arange(len(used))
    bx.bar(xs, used, color=[STYLE[k]["color"] for k in histories], width=0.6)
    for x_, u_ in zip(xs, used):
        bx.text(x_, u_, f"{u_:.2f}", ha="center", va="bottom", fontsize=8)
    lo, hi = min(used), max(used)
    bx.set_ylim(lo - 0.6 * (hi - lo) - 0.05, hi + 0.4 * (hi - lo) + 0.05)
    bx.set_xticks(xs, names, fontsize=7)
    bx.set_ylabel("propellant used (kg)")
    bx.grid(True, axis="y", lw=0.4, alpha=0.6)
    fig.suptitle(f"Wet mass and propellant{title}", fontsize=11)
    save(fig, "optimize_mass.png")
    return paths


def _closed_loop_entry(cl: ClosedLoop, fl, status: str, solve_s: float) -> dict:
    from symascent.closedloop import flight as simulate
    s = simulate.summary(cl, fl)
    p = cl.scenario.profile
    dur = p.peg_start_s - p.vertical_rise_s
    w_pk = p.pitch_angle_deg / (dur - p.slew_ramp_s)
    pk = peak_acs_usage(cl, fl)
    return {"status": status, "propellant_kg": s["propellant_kg"], "burn_time_s": s["burn_time_s"],
            "insertion_error": s["insertion_error"], "solve_s": solve_s,
            "profile": {"pitch_angle_deg": p.pitch_angle_deg, "azimuth_deg": p.azimuth_deg,
                        "slew_ramp_s": p.slew_ramp_s, "peg_start_s": p.peg_start_s,
                        "commanded_peak_rate_dps": w_pk, "commanded_accel_dps2": w_pk / p.slew_ramp_s},
            "acs_peak": pk,
            "within_acs_limits": bool(pk["rate_dps"] <= OMEGA_MAX_DPS * (1 + 1e-5)
                                      and pk["accel_dps2"] <= ALPHA_MAX_DPS2 * (1 + 1e-5))}


def _within(err: dict, tol: dict) -> dict:
    """The entries of err beyond tol (empty if all within)."""
    return {k: err[k] for k in tol if not abs(err[k]) <= tol[k]}


def optimize_nominal(sc: Scenario, out=None, plots: bool = True, say=lambda msg: None,
                     max_scan_points: int = 12) -> dict:
    """The three ascents, the gap analysis and (optionally) results and figures in ``out``.

    ``max_scan_points`` bounds the engage-time scan of the closed-loop profile (1: the scenario's
    own engage time only)."""
    from symascent.closedloop import flight as simulate
    t_wall = time.perf_counter()
    lim = {"omega_max_dps": OMEGA_MAX_DPS, "alpha_max_dps2": ALPHA_MAX_DPS2}

    # seed profile, closed loop
    t0 = time.perf_counter()
    cl_seed = ClosedLoop(sc)
    fl_seed = simulate.nominal(cl_seed)
    seed = _closed_loop_entry(cl_seed, fl_seed, "simulated", time.perf_counter() - t0)
    say(f"seed profile: propellant {seed['propellant_kg']:.3f} kg, burn {seed['burn_time_s']:.3f} s")

    # optimal ascent and its independent re-simulation
    opt = solve_optimal(sc, guess=(cl_seed, fl_seed))
    rs = resimulate(sc, opt)
    miss = _within(rs["insertion_error"], RESIM_TOLERANCES)
    if miss:
        raise OptimizationFailed("optimal ascent", "Resimulation_Missed_Targets",
                                 f"re-simulated insertion errors {miss} beyond {RESIM_TOLERANCES}")
    Xr = rs["X"][:: 4][: len(opt.t)]
    optimal = {"status": opt.status, "propellant_kg": opt.propellant_kg, "burn_time_s": opt.burn_time_s,
               "insertion_error": rs["insertion_error"], "solve_s": opt.solve_s,
               "iterations": opt.iterations,
               "resimulation": {"max_position_diff_m": float(np.abs(Xr[:, 0:3] - opt.X[:, 0:3]).max()),
                                "max_velocity_diff_mps": float(np.abs(Xr[:, 3:6] - opt.X[:, 3:6]).max())},
               "peak_rate_dps": float(np.linalg.norm(opt.X[:, 10:13], axis=1).max() / DEG),
               "peak_accel_dps2": float(np.linalg.norm(opt.A, axis=1).max() / DEG)}
    say(f"optimal: {opt.status} in {opt.solve_s:.2f} s ({opt.iterations} iterations), propellant "
        f"{opt.propellant_kg:.3f} kg, burn {opt.burn_time_s:.3f} s")

    # PEG's share of the gap: optimal ascent from the seed run's state at PEG engagement
    t_e = sc.profile.peg_start_s
    x_e = closed_loop_guess(cl_seed, fl_seed, np.array([t_e]))[0]
    opt_e = solve_optimal(sc, guess=(cl_seed, fl_seed), start=(t_e, x_e))

    # optimised open-loop profile for the closed loop
    loop = ProfileLoop(sc)
    res = optimise_closed_loop(sc, loop, prop_ref=seed["propellant_kg"], max_points=max_scan_points)
    b = res.best
    sc_opt = with_profile(sc, b.p3, b.t_peg)
    cl_opt = ClosedLoop(sc_opt)
    fl_opt = simulate.nominal(cl_opt)
    clo = _closed_loop_entry(cl_opt, fl_opt, b.status, res.solve_s)
    clo["scan"] = [{"peg_start_s": s.t_peg, "status": s.status, "propellant_kg": s.propellant_kg,
                    "iterations": s.iterations, "solve_s": s.solve_s,
                    "pitch_angle_deg": float(s.p3[0] / DEG), "azimuth_deg": float(s.p3[1] / DEG),
                    "slew_ramp_s": float(s.p3[2])} for s in res.scan]
    miss = _within(clo["insertion_error"], CLOSED_LOOP_TOLERANCES)
    if miss:
        raise OptimizationFailed("closed-loop profile", "Insertion_Tolerance_Violated",
                                 f"insertion errors {miss} beyond {CLOSED_LOOP_TOLERANCES}")
    say(f"closed loop optimised: PEG at {b.t_peg:g} s, pitch {clo['profile']['pitch_angle_deg']:.3f} deg, "
        f"azimuth {clo['profile']['azimuth_deg']:.3f} deg, ramp {b.p3[2]:.3f} s: propellant "
        f"{clo['propellant_kg']:.3f} kg ({res.solve_s:.1f} s)")

    gap = {"seed_minus_optimal_kg": seed["propellant_kg"] - opt.propellant_kg,
           "optimised_minus_optimal_kg": clo["propellant_kg"] - opt.propellant_kg,
           "saved_by_profile_kg": seed["propellant_kg"] - clo["propellant_kg"],
           "peg_phase_loss_kg": seed["propellant_kg"] - opt_e.propellant_kg,
           "pre_peg_loss_kg": opt_e.propellant_kg - opt.propellant_kg,
           "optimal_from_seed_engagement_kg": opt_e.propellant_kg,
           "optimal_from_seed_engagement_status": opt_e.status}
    say(f"gap seed - optimal {gap['seed_minus_optimal_kg']:.3f} kg: PEG phase {gap['peg_phase_loss_kg']:.4f} kg, "
        f"open-loop phase {gap['pre_peg_loss_kg']:.3f} kg; profile optimisation saves "
        f"{gap['saved_by_profile_kg']:.3f} kg")

    out_d = {"wall_s": 0.0, "optimal": optimal, "closed_loop_optimised": clo, "seed_profile": seed,
             "limits": lim, "gap": gap}
    if out is not None:
        from pathlib import Path
        from symascent.io import results
        arrays = {"optimal_t_s": opt.t, "optimal_x": opt.X, "optimal_alpha_radps2": opt.A,
                  "optimal_resim_t_s": rs["t"], "optimal_resim_x": rs["X"]}
        for key, (c_, f_) in (("seed", (cl_seed, fl_seed)), ("closed_loop_optimised", (cl_opt, fl_opt))):
            idx = f_.step_index()
            arrays[f"{key}_t_s"] = f_.times[idx]
            arrays[f"{key}_z"] = f_.z[idx]
        meta = results.metadata(sc, "optimize_nominal", summary=out_d,
                                x_layout=["r_i"] * 3 + ["v_i"] * 3 + ["m"] + ["u_i"] * 3 + ["omega_i"] * 3)
        paths = results.save(out, "optimize_nominal", arrays, meta)
        say(f"results: {paths[0]} {paths[1]}")
        if plots:
            H = {"optimal": optimal_history(sc, rs), "closed_loop_optimised": flight_history(cl_opt, fl_opt),
                 "seed_profile": flight_history(cl_seed, fl_seed)}
            figs = figures(H, Path(out) / "figures", f" ({sc.meta.name})")
            say(f"figures: {len(figs)} in {Path(out) / 'figures'}")
    out_d["wall_s"] = time.perf_counter() - t_wall
    return out_d


def cmd_optimize_nominal(args, sc: Scenario) -> dict:
    """``symascent optimize-nominal``: the --json dict (raises :class:`OptimizationFailed`)."""
    quiet = getattr(args, "quiet", False) or getattr(args, "json", False)
    say = (lambda msg: None) if quiet else print
    return optimize_nominal(sc, out=getattr(args, "out", None), plots=not getattr(args, "no_plots", False),
                            say=say)
