"""Sizing with closed-loop design variables (ACS natural frequency and damping, fine-count duration):
the grades and the design values together, Ipopt with the exact gradients of 3σ² in the design from the
tangent of the budget's adjoint sweep (:mod:`symascent.lincov.design_sens`), quasi-Newton Hessian."""
from __future__ import annotations

import time

import casadi as ca
import numpy as np

from symascent.config.scenario import ConfigError
from symascent.design.budget_cache import Budget
from symascent.design.catalogue import Catalogue, item_arrays, item_matrix
from symascent.design.ipopt import NumpyCallback, solve_opti
from symascent.design.sizing import (
    InfeasibleRequirement,
    Model,
    SizingError,
    Solution,
    check_feasible,
    make_solution,
    solve,
)
from symascent.lincov.design_sens import DESIGN_VARIABLES, DesignSensitivity


class DesignModel:
    """3σ_j² = Σ_i g_i² A_ji(d) + b_j(d): A, b and their exact derivatives in d from the tangent of the
    budget's adjoint sweep (:mod:`symascent.lincov.design_sens`), one evaluation per design point (cached)."""

    def __init__(self, sc, catalogue: Catalogue, limits: dict, variables: dict):
        self.sc, self.catalogue = sc, catalogue
        self.req_names = list(limits)
        self.limits = np.array([limits[n] for n in self.req_names], float)
        self.var_names = list(variables)
        self.lo = np.array([variables[n][0] for n in self.var_names], float)
        self.hi = np.array([variables[n][1] for n in self.var_names], float)
        self.sens = DesignSensitivity(sc, design=tuple(self.var_names), outputs=self.req_names)
        d0 = self.sens.design0()
        for n, v, lo, hi in zip(self.var_names, d0, self.lo, self.hi):
            if not lo <= v <= hi:
                raise ConfigError(f"design_variables.{n}: the scenario's value {v:g} ({DESIGN_VARIABLES[n][0]}) "
                                  f"lies outside [min, max] = [{lo:g}, {hi:g}]")
        self.d0 = d0
        items = list(catalogue.items.values())
        self.items = items
        self.g_min, self.g_max, self.c0, self.k = item_arrays(items)
        self._cache: dict = {}
        self.eval_s: list = []

    def at(self, d) -> dict:
        d = np.asarray(d, float).ravel()
        key = d.tobytes()
        if key not in self._cache:
            sens = self.sens.evaluate(d)
            self.eval_s.append(sens.wall_s)
            M, free = item_matrix(sens.groups, self.catalogue)
            self._cache[key] = {"A": 9 * sens.V @ M, "b": 9 * sens.V @ free,
                                "dA": 9 * np.einsum("jgp,gi->jip", sens.dV, M),
                                "db": 9 * np.einsum("jgp,g->jp", sens.dV, free), "sens": sens}
        return self._cache[key]

    def fixed(self, d) -> Model:
        """The grades-only model at design d."""
        s = self.at(d)["sens"]
        return Model(Budget(s.names, s.groups, s.V, self.sc.meta.name), self.catalogue,
                     dict(zip(self.req_names, self.limits)))


def constraint_callback(dm: DesignModel, n: int) -> NumpyCallback:
    """r(x, u) = 3σ²(e^x, d(u)) / L² − 1 with d = lo + (hi − lo) u, and its exact Jacobian, as a CasADi
    Callback for Ipopt."""
    nd, m = len(dm.var_names), len(dm.limits)
    L2 = dm.limits ** 2
    span = dm.hi - dm.lo

    def parts(x, u):
        return dm.at(dm.lo + span * u), np.exp(2 * x)

    def value(x, u):
        e, g2 = parts(x, u)
        return [(e["A"] @ g2 + e["b"]) / L2 - 1]

    def jacobian(x, u):
        e, g2 = parts(x, u)
        jx = 2 * e["A"] * g2[None, :] / L2[:, None]
        ju = (np.einsum("jip,i->jp", e["dA"], g2) + e["db"]) * span[None, :] / L2[:, None]
        return [jx, ju]

    return NumpyCallback("sizing_constraints", [n, nd], [(m, 1)], value, jacobian)


def solve_design(dm: DesignModel) -> tuple[Solution, dict]:
    """Minimum-cost grades and closed-loop design values meeting every requirement: Ipopt over the
    log grades and the scaled design variables, with exact gradients (quasi-Newton Hessian)."""
    t0 = time.perf_counter()
    n, nd = len(dm.items), len(dm.var_names)
    lo, hi = np.log(dm.g_min), np.log(dm.g_max)
    C = float(dm.c0.sum())
    # start: the grades-only optimum at the scenario's design (or the best grades if that is infeasible)
    try:
        x0 = np.log(np.asarray(solve(dm.fixed(dm.d0)).g))
    except InfeasibleRequirement:
        x0 = lo.copy()
    u0 = (dm.d0 - dm.lo) / (dm.hi - dm.lo)
    con = constraint_callback(dm, n)
    opti = ca.Opti()
    x, u = opti.variable(n), opti.variable(nd)
    opti.minimize(ca.dot(ca.DM(dm.c0 / C), ca.exp(-ca.DM(dm.k) * x)))
    r = con(x, u)
    c = r <= 0
    opti.subject_to(c)
    opti.subject_to(opti.bounded(ca.DM(lo), x, ca.DM(hi)))
    opti.subject_to(opti.bounded(0, u, 1))
    opti.set_initial(x, x0)
    opti.set_initial(u, u0)
    opti.solver("ipopt", {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                          "ipopt.hessian_approximation": "limited-memory", "ipopt.tol": 1e-8,
                          "ipopt.constr_viol_tol": 1e-10, "ipopt.max_iter": 200})
    sol, stats, _ = solve_opti(opti)
    if sol is None:
        status = stats.get("return_status", "?")
        if status == "Infeasible_Problem_Detected":
            ds = dm.lo + (dm.hi - dm.lo) * np.clip(np.asarray(opti.debug.value(u), float).ravel(), 0, 1)
            check_feasible(dm.fixed(ds))
        raise SizingError(f"sizing: Ipopt did not converge (return status {status}, "
                          f"{stats.get('iter_count', '?')} iterations)")
    status = stats.get("return_status", "")
    xs = np.atleast_1d(np.asarray(sol.value(x), float)).ravel()
    us = np.atleast_1d(np.asarray(sol.value(u), float)).ravel()
    g = np.clip(np.exp(xs), dm.g_min, dm.g_max)
    dval = dm.lo + (dm.hi - dm.lo) * np.clip(us, 0, 1)
    mu = np.maximum(np.atleast_1d(np.asarray(sol.value(opti.dual(c)), float)).ravel(), 0.0)
    out = make_solution(dm.fixed(dval), g, mu, status, int(stats.get("iter_count", -1)), time.perf_counter() - t0)
    e = dm.at(dval)
    dvar3 = np.einsum("jip,i->jp", e["dA"], g ** 2) + e["db"]          # ∂(3σ_j²)/∂d_k at the optimum
    grad = dvar3 / (2 * np.maximum(out.achieved, 1e-300))[:, None]    # ∂(3σ_j)/∂d_k
    # envelope theorem: d cost*/d d_k = C Σ_j μ_j ∂r_j/∂d_k — what moving a design bound by one unit
    # would save or cost (zero for a design variable strictly inside its bounds)
    marginal = C * mu @ (dvar3 / (dm.limits ** 2)[:, None])
    info = {"values": {nm: float(v) for nm, v in zip(dm.var_names, dval)},
            "marginal_cost_per_unit": {nm: float(v) for nm, v in zip(dm.var_names, marginal)},
            "bounds": {nm: [float(a), float(b)] for nm, a, b in zip(dm.var_names, dm.lo, dm.hi)},
            "at_bound": {nm: bool(min(v - a, b - v) <= 1e-6 * (b - a)) for nm, v, a, b in
                         zip(dm.var_names, dval, dm.lo, dm.hi)},
            "d_three_sigma": {nm: {r: float(v) for r, v in zip(dm.req_names, grad[:, p])}
                              for p, nm in enumerate(dm.var_names)},
            "evaluations": len(dm.eval_s), "evaluation_s": float(np.sum(dm.eval_s)),
            "start": {nm: float(v) for nm, v in zip(dm.var_names, dm.d0)}}
    return out, info

