"""The closed-loop profile optimisation: the seed's closed loop with the open-loop parameters chosen to
minimise the closed-loop propellant.  Pitch-over angle, azimuth of the pitch plane and slew ramp time are
continuous variables, optimised by Ipopt with exact gradients from forward-mode AD through the whole
closed-loop flight (:class:`~symascent.design.profile_loop.ProfileLoop`); the PEG engage time (a whole
number of steps, so a discrete variable) is chosen by a 1-D scan.  The true body rate and angular
acceleration of the closed-loop flight are held within the ACS limits of
:mod:`symascent.design.acs_limits`."""
from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from symascent.config.scenario import Scenario
from symascent.config.units import DEG
from symascent.design.acs_limits import ALPHA_MAX_DPS2, OMEGA_MAX_DPS, acs_usage, limit_rows
from symascent.design.ipopt import CONVERGED, NumpyCallback, OptimizationFailed
from symascent.design.profile_loop import ProfileLoop, profile_vector


class ProfileProblem:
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
        self.ng = 2 * len(limit_rows(loop.run(self.base, t_peg, sens=False), self.dt, self.t_end))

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
    prob = ProfileProblem(loop, t_peg, p3_start, free, prop_ref, omega_max, alpha_max, window_s)
    F = NumpyCallback("closed_loop_profile", [prob.nx], [(1 + prob.ng, 1)], lambda x_: [prob.value(x_)],
                      lambda x_: [prob.jacobian(x_)])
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

