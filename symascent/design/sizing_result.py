"""The sizing pipeline (budget → model → Ipopt, with or without closed-loop design variables) and its
typed result, whose :meth:`SizingResult.to_json` is what ``symascent size --json`` prints."""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from symascent.design.budget_cache import Budget, compute_budget
from symascent.design.catalogue import Catalogue, load_catalogue
from symascent.design.jsonable import jsonable
from symascent.design.requirements import Requirements
from symascent.design.sizing import Model, Solution, solve
from symascent.design.sizing_design import DesignModel, solve_design
from symascent.lincov.design_sens import DESIGN_VARIABLES


def design_values(sc) -> dict:
    """The closed-loop design actually used, by design-variable name (SI)."""
    return {n: float(sc.get(key)) for n, (key, _) in DESIGN_VARIABLES.items()}


def size(sc, requirements: Requirements, catalogue: Catalogue | None = None, cache: bool = True):
    """Budget → model → Ipopt; returns (scenario used, budget, model, solution).  With design variables
    the scenario returned carries the optimal design values, and the budget and the (grades-only) model
    are those at that design."""
    if requirements.design:
        sc = sc.replace(**requirements.design)
    catalogue = catalogue or load_catalogue(requirements.catalogue)
    if not requirements.variables:
        bud = compute_budget(sc, cache=cache)
        model = Model(bud, catalogue, requirements.limits)
        return sc, bud, model, solve(model)
    dm = DesignModel(sc, catalogue, requirements.limits, requirements.variables)
    t0 = time.perf_counter()
    dm.sens._kernels                                   # compile/load the kernels outside the solve time
    kernels_s = time.perf_counter() - t0
    sol, info = solve_design(dm)
    info["kernels_s"] = kernels_s
    sol.design = info
    sc = sc.replace(**{DESIGN_VARIABLES[n][0]: v for n, v in info["values"].items()})
    dval = np.array(list(info["values"].values()))
    s = dm.at(dval)["sens"]
    bud = Budget(s.names, s.groups, s.V, sc.meta.name, None, float(np.sum(dm.eval_s)), False)
    return sc, bud, dm.fixed(dval), sol


@dataclass
class SizingResult:
    """The chosen grades (and design values), every requirement's limit, achieved 3σ, activity and dual,
    the verifications and the timings."""
    wall_s: float | None
    status: str
    cost: float
    grades: dict                 # item → grade g
    design: dict                 # closed-loop design used, by design-variable name (SI)
    requirements: list           # {"name", "limit", "achieved", "active", "dual"} per requirement
    design_variables: dict | None   # solve_design's info (values, bounds, gradients) or None
    verification: dict           # lincov_all_met, montecarlo (or None), lincov_3sigma, lincov_max_rel_violation
    timing_s: dict               # budget, budget_cached, solve, lincov_verification, montecarlo (s)
    aiding: dict | None = None   # the aiding subsets sized (sizing_aided), when the requirements name candidates

    @classmethod
    def of(cls, sc, budget: Budget, sol: Solution, lc, mc: dict | None) -> "SizingResult":
        """From the scenario used, its budget, the solution and the LinCov (and Monte Carlo) verification
        (:func:`~symascent.design.verification.verify_lincov`, ``verify_montecarlo``)."""
        mc_pub = None if mc is None else {k: v for k, v in mc.items() if k != "wall_s"}
        return cls(None, sol.status, sol.cost, sol.grades, design_values(sc), sol.requirements(), sol.design or None,
                   {"lincov_all_met": lc.all_met, "montecarlo": mc_pub, "lincov_3sigma": lc.three_sigma,
                    "lincov_max_rel_violation": lc.max_rel_violation},
                   {"budget": budget.wall_s, "budget_cached": budget.cached, "solve": sol.solve_s,
                    "lincov_verification": lc.wall_s, "montecarlo": None if mc is None else mc["wall_s"]})

    def to_json(self) -> dict:
        """The ``--json`` summary (plain Python numbers, lists and dicts)."""
        return jsonable({"wall_s": self.wall_s, "status": self.status, "cost": self.cost, "grades": self.grades,
                         "design": self.design, "requirements": self.requirements,
                         "design_variables": self.design_variables, "verification": self.verification,
                         "timing_s": self.timing_s} | ({} if self.aiding is None else {"aiding": self.aiding}))
