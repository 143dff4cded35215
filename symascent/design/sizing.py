"""Hardware sizing (issue 5): the cheapest hardware grades that meet 3σ requirements.

A catalogue item (``symascent/catalogue/hardware.toml``) scales the baseline 3σ of every error
source in its budget groups by a grade multiplier g ∈ [g_min, g_max] (g = 1 baseline hardware, g < 1
better) at a cost c₀ g^(−k).  LinCov is exactly linear in the error variances and the closed-loop
map contains no error level, so with the exact error budget V[output, group] of
:func:`symascent.lincov.budget.variance_contributions` (1σ², computed once) every output's 3σ² at any grades
is a posynomial of the grades,

    3σ_j(g)² = Σ_items g_i² A_ji + b_j,   A_ji = 9 Σ_{groups of item i} V[j, group],
                                           b_j  = 9 Σ_{groups of no item} V[j, group].

Sizing solves   min Σ_i c₀_i g_i^(−k_i)   s.t.  3σ_j(g)² / L_j² − 1 ≤ 0,  g_min ≤ g ≤ g_max
in log grades x = ln g with CasADi's Ipopt.  In x the objective and every constraint are sums of
exponentials, i.e. a geometric program in convex form: the KKT point Ipopt finds is the global
minimum.  Feasibility is decided exactly before solving: every 3σ increases with every grade, so the
requirements can be met iff each is met with every item at g_min.

Duals.  With μ_j ≥ 0 the multiplier of constraint j (Lagrangian cost/C + Σ μ_j r_j, C the baseline
catalogue cost used to normalise the objective), the envelope theorem gives
d cost*/d L_j = −2 C μ_j (3σ_j/L_j)² / L_j.  We report ``dual`` = −d cost*/d L_j ≥ 0: the cost
saved per unit of relaxation of the limit (cost units per output unit), equivalently the marginal
cost of tightening it.  It is zero for inactive requirements.

This module is the grades-only problem (the model, its Ipopt solve, the feasibility check, the
brute-force grid and the Pareto front).  The rest of the sizing: :mod:`symascent.design.catalogue`,
:mod:`~symascent.design.requirements`, :mod:`~symascent.design.budget_cache` (the budget),
:mod:`~symascent.design.sizing_design` (grades with closed-loop design variables),
:mod:`~symascent.design.verification` (fresh LinCov, Monte Carlo) and :mod:`~symascent.design.sizing_result`
(the whole pipeline and its typed result).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from symascent.config.scenario import ConfigError
from symascent.design.budget_cache import Budget
from symascent.design.catalogue import Catalogue, item_arrays, item_matrix
from symascent.design.ipopt import CONVERGED, solve_opti

ACTIVE_RTOL = 1e-6          # a requirement is active when its slack is below this fraction of the limit


class SizingError(RuntimeError):
    """Ipopt did not converge (the message carries its return status)."""


class InfeasibleRequirement(ConfigError):
    """A requirement tighter than the best grades allow (exit status 2 in the CLI)."""

    def __init__(self, message: str, name: str, limit: float, best: float):
        super().__init__(message)
        self.name, self.limit, self.best = name, limit, best




class Model:
    """3σ of each requirement as a function of the grades: 3σ² = (g²) Aᵀ + b."""

    def __init__(self, budget: Budget, catalogue: Catalogue, limits: dict):
        self.budget, self.catalogue = budget, catalogue
        self.req_names = list(limits)
        self.limits = np.array([limits[n] for n in self.req_names], float)
        rows = [budget.row(n) for n in self.req_names]
        items = list(catalogue.items.values())
        self.items = items
        unknown = [g for it in items for g in it.groups if g not in budget.groups]
        if unknown:
            raise ConfigError(f"catalogue: group(s) {', '.join(unknown)} not in the error budget "
                              f"(budget groups: {', '.join(budget.groups)})")
        self.M, self.free = item_matrix(budget.groups, catalogue)
        Vr = budget.V[rows]
        self.A = 9 * Vr @ self.M
        self.b = 9 * Vr @ self.free
        self.g_min, self.g_max, self.c0, self.k = item_arrays(items)

    @property
    def item_names(self) -> list[str]:
        return [it.name for it in self.items]

    def var3(self, g) -> np.ndarray:
        g = np.asarray(g, float)
        return (g ** 2) @ self.A.T + self.b

    def three_sigma(self, g) -> np.ndarray:
        return np.sqrt(np.maximum(self.var3(g), 0))

    def cost(self, g) -> np.ndarray:
        return (self.c0 * np.asarray(g, float) ** (-self.k)).sum(axis=-1)

    def best(self) -> np.ndarray:
        """3σ of every requirement with every item at its best grade (the lowest achievable)."""
        return self.three_sigma(self.g_min)

    def with_limits(self, limits: dict) -> "Model":
        return Model(self.budget, self.catalogue, limits)


@dataclass
class Solution:
    status: str
    grades: dict
    g: np.ndarray
    cost: float
    item_costs: dict
    names: list
    limits: np.ndarray
    achieved: np.ndarray
    active: np.ndarray
    duals: np.ndarray            # −d cost*/d limit ≥ 0, cost units per output unit
    multipliers: np.ndarray      # raw Ipopt multipliers of the normalised constraints
    iterations: int
    solve_s: float
    design: dict = field(default_factory=dict)   # closed-loop design variables: values, bounds, gradients

    def requirements(self) -> list[dict]:
        return [{"name": n, "limit": float(L), "achieved": float(a), "active": bool(act), "dual": float(d)}
                for n, L, a, act, d in zip(self.names, self.limits, self.achieved, self.active, self.duals)]


def check_feasible(model: Model) -> None:
    """Raise :class:`InfeasibleRequirement` naming every requirement the best grades cannot meet."""
    best = model.best()
    bad = [j for j in range(len(best)) if best[j] > model.limits[j] * (1 + 1e-12)]
    if bad:
        j = bad[0]
        parts = [f"{model.req_names[i]} = {model.limits[i]:.6g} (best achievable {best[i]:.6g})" for i in bad]
        msg = (f"requirements: {model.req_names[j]} = {model.limits[j]:.6g} cannot be met: the best achievable 3σ, "
               f"with every catalogue item at its best grade g_min, is {best[j]:.6g}")
        if len(bad) > 1:
            msg += "; also infeasible: " + ", ".join(parts[1:])
        raise InfeasibleRequirement(msg, model.req_names[j], float(model.limits[j]), float(best[j]))


def solve(model: Model, x0=None) -> Solution:
    """Minimum-cost grades meeting every requirement (Ipopt on the log grades)."""
    check_feasible(model)
    t0 = time.perf_counter()
    n = len(model.items)
    lo, hi = np.log(model.g_min), np.log(model.g_max)
    C = float(model.c0.sum())
    # constraints whose 3σ no item changes are constants (and, after the feasibility check, met)
    live = np.where(np.any(model.A > 0, axis=1))[0]
    opti = ca.Opti()
    x = opti.variable(n)
    opti.minimize(ca.dot(ca.DM(model.c0 / C), ca.exp(-ca.DM(model.k) * x)))
    con = None
    if len(live):
        L2 = model.limits[live] ** 2
        r = ca.mtimes(ca.DM(model.A[live] / L2[:, None]), ca.exp(2 * x)) + ca.DM(model.b[live] / L2) - 1
        con = r <= 0
        opti.subject_to(con)
    opti.subject_to(opti.bounded(ca.DM(lo), x, ca.DM(hi)))
    opti.set_initial(x, np.clip(np.zeros(n) if x0 is None else np.log(np.asarray(x0, float)), lo, hi))
    opti.solver("ipopt", {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                          "ipopt.tol": 1e-11, "ipopt.constr_viol_tol": 1e-11, "ipopt.max_iter": 500})
    sol, stats, _ = solve_opti(opti)
    if sol is None:
        raise SizingError(f"sizing: Ipopt did not converge (return status {stats.get('return_status', '?')}, "
                          f"{stats.get('iter_count', '?')} iterations)")
    status = stats.get("return_status", "")
    if status not in CONVERGED:
        raise SizingError(f"sizing: Ipopt did not converge (return status {status})")
    xs = np.atleast_1d(np.asarray(sol.value(x), float)).ravel()
    g = np.clip(np.exp(xs), model.g_min, model.g_max)
    mu = np.zeros(len(model.limits))
    if con is not None:
        mu[live] = np.maximum(np.atleast_1d(np.asarray(sol.value(opti.dual(con)), float)).ravel(), 0.0)
    return make_solution(model, g, mu, status, int(stats.get("iter_count", -1)), time.perf_counter() - t0)


def make_solution(model: Model, g, mu, status: str, iterations: int, solve_s: float) -> Solution:
    """Grades g and the multipliers μ of the normalised constraints → the reported solution: achieved
    3σ, activity and the duals −d cost*/d limit = 2 C μ (3σ/L)² / L (envelope theorem)."""
    C = float(model.c0.sum())
    ach = model.three_sigma(g)
    duals = 2 * C * mu * (ach / model.limits) ** 2 / model.limits
    active = (model.limits - ach) <= ACTIVE_RTOL * model.limits
    ic = {it.name: float(it.cost(gi)) for it, gi in zip(model.items, g)}
    return Solution(status, {nm: float(gi) for nm, gi in zip(model.item_names, g)}, g, float(model.cost(g)), ic,
                    list(model.req_names), model.limits.copy(), ach, active, duals, mu, iterations, solve_s)



def pairwise_grid_check(model: Model, sol: Solution, n: int = 25) -> dict:
    """Brute force: for every pair of items, an n×n grid in log grade over [g_min, g_max] with the other
    items at the optimum.  Returns the cheapest feasible grid point found relative to the optimum
    (``best_rel_gain`` > 0 means a grid point beats the reported optimum by that fraction)."""
    names = model.item_names
    worst = {"best_rel_gain": -np.inf, "pair": None, "grades": None}
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            ga = np.exp(np.linspace(np.log(model.g_min[a]), np.log(model.g_max[a]), n))
            gb = np.exp(np.linspace(np.log(model.g_min[b]), np.log(model.g_max[b]), n))
            G = np.tile(sol.g, (n * n, 1))
            A_, B_ = np.meshgrid(ga, gb, indexing="ij")
            G[:, a], G[:, b] = A_.ravel(), B_.ravel()
            feas = np.all(model.three_sigma(G) <= model.limits, axis=1)
            if not feas.any():
                continue
            c = model.cost(G)[feas]
            gain = (sol.cost - c.min()) / sol.cost
            if gain > worst["best_rel_gain"]:
                worst = {"best_rel_gain": float(gain), "pair": (names[a], names[b]),
                         "grades": G[feas][np.argmin(c)].tolist()}
    return worst


def pareto_front(model: Model, name: str, limits=None, n: int = 25) -> dict:
    """Minimum cost as one requirement ``name`` is tightened over ``limits`` (default: n values from just
    above its best achievable 3σ up to its current limit), the others held at their limits."""
    j = model.req_names.index(name)
    others = dict(zip(model.req_names, model.limits))
    # the best achievable value of this requirement alone (the others still hold)
    best_j = float(model.best()[j])
    if limits is None:
        top = float(model.limits[j])
        limits = np.exp(np.linspace(np.log(best_j * 1.01), np.log(max(top, best_j * 1.05)), n))
    limits = np.sort(np.asarray(limits, float))[::-1]
    cost, grades, duals, feas = [], [], [], []
    x0 = None
    for L in limits:
        m = model.with_limits({**others, name: float(L)})
        try:
            s = solve(m, x0)
        except InfeasibleRequirement:
            cost.append(np.nan)
            grades.append([np.nan] * len(model.items))
            duals.append(np.nan)
            feas.append(False)
            continue
        x0 = s.g
        cost.append(s.cost)
        grades.append(s.g.tolist())
        duals.append(float(s.duals[j]))
        feas.append(True)
    order = np.argsort(limits)
    return {"name": name, "limits": limits[order].tolist(), "cost": np.array(cost)[order].tolist(),
            "grades": np.array(grades)[order].tolist(), "duals": np.array(duals)[order].tolist(),
            "feasible": np.array(feas)[order].tolist(), "items": model.item_names, "best_achievable": best_j,
            "units": model.catalogue.units}
