"""Sizing with aiding (issue 12, item 6): which aiding sensors to install, and every grade.

The discrete choice is enumerated: every subset of the candidate sensors (``aiding`` in the requirements
file, at most the catalogue's three ``[aiding.<sensor>]`` tables: ≤ 8 subsets) is one continuous Ipopt solve
over the log grades of the catalogue items and of the installed sensors; a sensor not installed costs
nothing and is switched off.  The empty subset is the unaided problem, solved exactly as
:func:`symascent.design.sizing.solve` does (a geometric program: global).  With a sensor installed 3σ² is
no longer linear in the error variances (the gains follow the filter's assumed levels, which follow the
grades), so the constraints are evaluated by :class:`symascent.lincov.aided_sens.AidedSensitivity` with
their exact gradient through LinCov (quasi-Newton Hessian; a local optimum, started from the unaided one).

The level parts: every level X (truth S0, Q; filter P̂(t0), q̂, R) is X_rest + Σ_i g_i² X_i, with X_i the
difference between the configuration's levels and those of the same scenario with item i's 3σ set to zero
(:func:`level_parts`, exact: the sources of different items are independent).
"""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from symascent import lincov
from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import ClosedLoop
from symascent.config.scenario import ConfigError
from symascent.design.catalogue import AIDING_SENSORS, Catalogue, item_arrays
from symascent.design.ipopt import CONVERGED, NumpyCallback, solve_opti
from symascent.design.sizing import InfeasibleRequirement, Model, SizingError, Solution, make_solution, solve
from symascent.design.verification import sized_scenario
from symascent.lincov.aided_sens import AidedSensitivity, levels


def configuration(sc, catalogue: Catalogue, sensors) -> tuple:
    """(scenario, catalogue) of one configuration: the aiding sensors ``sensors`` switched on (graded
    items of the catalogue), every other aiding sensor off."""
    cat = catalogue.with_sensors(tuple(sensors))
    over = {f"sensors.{s}.enabled": s in sensors for s in AIDING_SENSORS}
    return sc.replace(**over), cat


def level_parts(sc, catalogue: Catalogue) -> tuple:
    """(rest, parts): the levels of scenario ``sc`` split as rest + Σ_i parts[i] over the catalogue's items
    (part i: what item i's groups contribute at g = 1)."""
    full = levels(ClosedLoop(sc))
    parts = []
    names = list(catalogue.items)
    for n in names:
        off = sized_scenario(sc, catalogue, {m: (0.0 if m == n else 1.0) for m in names})
        parts.append(full.plus(levels(ClosedLoop(off)), -1.0))
    rest = full
    for p in parts:
        rest = rest.plus(p, -1.0)
    return rest, parts


class AidedModel:
    """3σ of each requirement of one aided configuration as a function of the grades, with its exact
    gradient (one LinCov of the configuration at g = 1, then one sensitivity evaluation per grade point,
    cached).  Duck-types :class:`symascent.design.sizing.Model` for :func:`~symascent.design.sizing.make_solution`."""

    def __init__(self, sc, catalogue: Catalogue, limits: dict, sensors):
        t0 = time.perf_counter()
        if not sensors:
            raise ConfigError("aiding: an aided configuration needs at least one sensor (the empty subset is "
                              "the unaided sizing)")
        self.sensors = tuple(sensors)
        self.sc, self.catalogue = configuration(sc, catalogue, self.sensors)
        self.req_names = list(limits)
        self.limits = np.array([limits[n] for n in self.req_names], float)
        self.items = list(self.catalogue.items.values())
        self.g_min, self.g_max, self.c0, self.k = item_arrays(self.items)
        cl = ClosedLoop(self.sc)
        res = lincov.run(cl, simulate.nominal(cl))
        rest, parts = level_parts(self.sc, self.catalogue)
        self.sens = AidedSensitivity(res, rest, parts, self.req_names)
        self._cache: dict = {}
        self.eval_s: list = []
        self.setup_s = time.perf_counter() - t0

    @property
    def item_names(self) -> list[str]:
        return [it.name for it in self.items]

    def at(self, g):
        """The sensitivity evaluation at grades g (V and ∂V/∂s, s = g²)."""
        g = np.asarray(g, float).ravel()
        key = g.tobytes()
        if key not in self._cache:
            ev = self.sens.evaluate(g ** 2)
            self.eval_s.append(ev.wall_s)
            self._cache[key] = ev
        return self._cache[key]

    def three_sigma(self, g) -> np.ndarray:
        return 3 * np.sqrt(np.maximum(self.at(g).V, 0))

    def cost(self, g) -> float:
        return float((self.c0 * np.asarray(g, float) ** (-self.k)).sum())

    def best(self) -> np.ndarray:
        """3σ with every item at g_min (not a proof of infeasibility with aiding: 3σ need not be monotone)."""
        return self.three_sigma(self.g_min)


def constraint_callback(am: AidedModel) -> NumpyCallback:
    """r(x) = 9 V(e^{2x}) / L² − 1 and its exact Jacobian 9 (∂V/∂s) 2 e^{2x} / L²."""
    L2 = am.limits ** 2
    n, m = len(am.items), len(am.limits)

    def value(x):
        return [9 * am.at(np.exp(x)).V / L2 - 1]

    def jacobian(x):
        s = np.exp(2 * x)
        return [9 * am.at(np.exp(x)).dV * (2 * s)[None, :] / L2[:, None]]

    return NumpyCallback("aided_sizing_constraints", [n], [(m, 1)], value, jacobian)


def solve_aided(am: AidedModel, g0=None, max_iter: int = 100) -> Solution:
    """Minimum-cost grades of one aided configuration (Ipopt over the log grades, exact constraint
    Jacobian, limited-memory Hessian).  Raises :class:`~symascent.design.sizing.InfeasibleRequirement`
    when a requirement is not met even with every item at g_min."""
    t0 = time.perf_counter()
    best = am.best()
    bad = [j for j in range(len(best)) if best[j] > am.limits[j] * (1 + 1e-12)]
    if bad:
        j = bad[0]
        raise InfeasibleRequirement(f"requirements: {am.req_names[j]} = {am.limits[j]:.6g} cannot be met with "
                                    f"{'+'.join(am.sensors)} even with every item at g_min ({best[j]:.6g})",
                                    am.req_names[j], float(am.limits[j]), float(best[j]))
    n = len(am.items)
    lo, hi = np.log(am.g_min), np.log(am.g_max)
    C = float(am.c0.sum())
    con = constraint_callback(am)
    opti = ca.Opti()
    x = opti.variable(n)
    opti.minimize(ca.dot(ca.DM(am.c0 / C), ca.exp(-ca.DM(am.k) * x)))
    c = con(x) <= 0
    opti.subject_to(c)
    opti.subject_to(opti.bounded(ca.DM(lo), x, ca.DM(hi)))
    opti.set_initial(x, np.clip(np.zeros(n) if g0 is None else np.log(np.asarray(g0, float)), lo, hi))
    opti.solver("ipopt", {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                          "ipopt.hessian_approximation": "limited-memory", "ipopt.tol": 1e-8,
                          "ipopt.constr_viol_tol": 1e-9, "ipopt.max_iter": max_iter})
    sol, stats, _ = solve_opti(opti)
    status = stats.get("return_status", "?")
    if sol is None or status not in CONVERGED:
        raise SizingError(f"sizing ({'+'.join(am.sensors)}): Ipopt did not converge (return status {status}, "
                          f"{stats.get('iter_count', '?')} iterations)")
    g = np.clip(np.exp(np.atleast_1d(np.asarray(sol.value(x), float)).ravel()), am.g_min, am.g_max)
    mu = np.maximum(np.atleast_1d(np.asarray(sol.value(opti.dual(c)), float)).ravel(), 0.0)
    out = make_solution(am, g, mu, status, int(stats.get("iter_count", -1)), time.perf_counter() - t0)
    out.design = {"evaluations": len(am.eval_s), "evaluation_s": float(np.sum(am.eval_s)), "setup_s": am.setup_s}
    return out


@dataclass
class SubsetResult:
    """One configuration's optimum (``solution`` None: infeasible, with the reason)."""
    sensors: tuple
    solution: Solution | None
    wall_s: float
    reason: str = ""
    info: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        s = self.solution
        base = {"sensors": list(self.sensors), "wall_s": self.wall_s, "feasible": s is not None, "reason": self.reason}
        if s is None:
            return base | self.info
        return base | self.info | {"status": s.status, "cost": s.cost, "grades": s.grades, "item_costs": s.item_costs,
                       "active": [n for n, a in zip(s.names, s.active) if a], "requirements": s.requirements(),
                       "iterations": s.iterations, "evaluations": (s.design or {}).get("evaluations", 0)}


def subsets(candidates) -> list[tuple]:
    """Every subset of the candidate sensors, smallest first (the empty one is the unaided sizing)."""
    cands = [s for s in AIDING_SENSORS if s in candidates]
    return [c for r in range(len(cands) + 1) for c in itertools.combinations(cands, r)]


def size_subsets(sc, catalogue: Catalogue, limits: dict, candidates, unaided: Solution | None = None,
                 progress=None, verify: bool = True) -> list[SubsetResult]:
    """Each subset's optimum.  ``unaided``: the empty subset's solution if already solved (its grades
    start the aided solves).  ``verify``: a fresh LinCov of each optimum (its scenario with the grades applied
    and its sensors on) checks the requirements (``info["lincov_max_rel_violation"]``)."""
    from symascent.design.budget_cache import compute_budget
    from symascent.design.verification import verify_lincov
    say = progress or (lambda *a: None)
    out = []
    for sub in subsets(candidates):
        t0 = time.perf_counter()
        try:
            if not sub:
                if unaided is None:
                    base_sc, base_cat = configuration(sc, catalogue, ())
                    unaided = solve(Model(compute_budget(base_sc), base_cat, limits))
                sol = unaided
                info = {}
            else:
                am = AidedModel(sc, catalogue, limits, sub)
                sol, info = solve_from_starts(am, start_points(am, unaided, out))
            wall = time.perf_counter() - t0
            if verify:
                sub_sc, sub_cat = configuration(sc, catalogue, sub)
                lc = verify_lincov(sized_scenario(sub_sc, sub_cat, sol.grades), limits)
                info |= {"lincov_max_rel_violation": lc.max_rel_violation, "lincov_all_met": lc.all_met,
                         "lincov_s": lc.wall_s}
            out.append(SubsetResult(sub, sol, wall, "", info))
            say(f"aiding {'+'.join(sub) or 'none'}: cost {sol.cost:.2f} {catalogue.units} ({sol.status}, "
                f"{sol.iterations} iterations, {wall:.1f} s)"
                + (f"; fresh LinCov: max relative violation {info['lincov_max_rel_violation']:+.2e}" if info else ""))
        except InfeasibleRequirement as exc:
            out.append(SubsetResult(sub, None, time.perf_counter() - t0, str(exc),
                                    {"requirement": exc.name, "limit": exc.limit, "best": exc.best}))
            say(f"aiding {'+'.join(sub) or 'none'}: infeasible ({exc})")
    return out


def start_points(am: AidedModel, unaided: Solution | None, solved: list) -> dict:
    """Ipopt starts of one aided configuration (the problem is not convex): the unaided optimum with the
    sensors at g = 1, and, for two sensors or more, the cheapest solved proper subset's optimum with the
    added sensors at g_max (their cheapest grade; that point is nearly the smaller configuration's optimum)."""
    base = unaided.grades if unaided is not None else {}
    starts = {"unaided": np.array([base.get(n, 1.0) for n in am.item_names])}
    smaller = [r for r in solved if r.solution is not None and r.sensors and set(r.sensors) < set(am.sensors)]
    if smaller:
        r = min(smaller, key=lambda r: r.solution.cost)
        gmax = dict(zip(am.item_names, am.g_max))
        starts["+".join(r.sensors)] = np.array([r.solution.grades.get(n, gmax[n]) for n in am.item_names])
    return starts


def solve_from_starts(am: AidedModel, starts: dict) -> tuple:
    """The cheapest of the solves from each start; ``info`` records every start's cost (or failure)."""
    sols, costs = {}, {}
    for label, g0 in starts.items():
        try:
            sols[label] = solve_aided(am, g0)
            costs[label] = sols[label].cost
        except SizingError as exc:
            costs[label] = str(exc)
    if not sols:
        raise SizingError(f"sizing ({'+'.join(am.sensors)}): no start converged: {costs}")
    best = min(sols, key=lambda k: sols[k].cost)
    sol = sols[best]
    sol.design = (sol.design or {}) | {"evaluations": len(am.eval_s), "evaluation_s": float(np.sum(am.eval_s))}
    return sol, {"start": best, "start_costs": costs}


def subset_table(results: list, units: str = "k$") -> str:
    """Markdown: each subset's optimum cost, grades and active requirements."""
    names = []
    for r in results:
        if r.solution is not None:
            names += [n for n in r.solution.grades if n not in names]
    lines = ["| installed aiding | cost (" + units + ") | " + " | ".join(f"g {n}" for n in names) +
             " | active requirements | iterations | time (s) |",
             "|---|---|" + "---|" * len(names) + "---|---|---|"]
    for r in results:
        s = r.solution
        label = " + ".join(r.sensors) or "none (unaided)"
        if s is None:
            lines.append(f"| {label} | infeasible | " + " | ".join("–" for _ in names) + f" | {r.reason} | – | "
                         f"{r.wall_s:.0f} |")
            continue
        g = " | ".join(f"{s.grades[n]:.3f}" if n in s.grades else "not installed" for n in names)
        act = ", ".join(n.replace("insertion_3sigma.", "").replace("key_points.t_meco.nav_error_3sigma.", "nav ")
                        for n, a in zip(s.names, s.active) if a) or "none"
        lines.append(f"| {label} | {s.cost:.1f} | {g} | {act} | {s.iterations} | {r.wall_s:.0f} |")
    return "\n".join(lines)


def cheapest(results: list) -> SubsetResult | None:
    """The feasible subset of lowest optimum cost."""
    ok = [r for r in results if r.solution is not None]
    return min(ok, key=lambda r: r.solution.cost) if ok else None
