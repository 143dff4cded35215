"""Hardware sizing study (issue 5, item 6): the cheapest catalogue grades meeting insertion 3σ at 60 % of the
baseline LinCov for altitude, speed and FPA (baseline values elsewhere), verified by a fresh LinCov and an
N = 500 Monte Carlo, with cost-versus-requirement Pareto fronts and a brute-force check of the optimum.

    python3 studies/sizing/run.py [--samples 500] [--seed 1] [--no-montecarlo] [--out out/sizing]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from symascent.cli.size import cmd_size
from symascent.config import scenario as config
from symascent.design import sizing
from symascent.design.budget_cache import Budget, compute_budget
from symascent.design.catalogue import load_catalogue
from symascent.design.jsonable import jsonable
from symascent.design.requirements import load_requirements
from symascent.lincov.design_sens import DesignSensitivity
from symascent.plotting.sizing import pareto_figure

HERE = Path(__file__).resolve().parent
TIGHTENED = ("insertion_3sigma.altitude_m", "insertion_3sigma.speed_mps", "insertion_3sigma.fpa_deg")


def pareto_fronts(model, sol, reqs, base: dict, out: Path) -> dict:
    """Cost against each tightened requirement from 1.01 × its best achievable 3σ to 1.2 × baseline, the
    others held (figure and JSON per requirement)."""
    fronts = {}
    for name in TIGHTENED:
        j = model.req_names.index(name)
        lo = float(model.best()[j]) * 1.01
        hi = base[name] * 1.2
        limits = np.exp(np.linspace(np.log(lo), np.log(hi), 40))
        fr = sizing.pareto_front(model, name, limits)
        fronts[name] = fr
        stem = name.replace(".", "_")
        pareto_figure(fr, out / "figures" / f"study_pareto_{stem}.png", mark=(reqs.limits[name], sol.cost),
                      baseline=base[name])
        (out / f"study_pareto_{stem}.json").write_text(json.dumps(jsonable(fr), indent=1))
    return fronts


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--requirements", default=str(HERE / "requirements.toml"))
    p.add_argument("--design-requirements", default=str(HERE / "requirements_design.toml"),
                   help="the same requirements with the ACS natural frequency and damping as design variables")
    p.add_argument("--no-design", action="store_true", help="skip the closed-loop design part")
    p.add_argument("--samples", type=int, default=500)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--no-montecarlo", action="store_true")
    p.add_argument("--out", default="out/sizing")
    a = p.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    sc = config.load("baseline")
    reqs = load_requirements(a.requirements)
    cat = load_catalogue(reqs.catalogue)

    # the requirements file against the baseline budget it was written from
    bud = compute_budget(sc)
    base = bud.three_sigma()
    drift = {n: L / ((0.6 if n in TIGHTENED else 1.0) * base[n]) - 1 for n, L in reqs.limits.items()}
    worst = max(drift.items(), key=lambda kv: abs(kv[1]))
    if abs(worst[1]) > 1e-4:
        print(f"warning: {worst[0]} = {reqs.limits[worst[0]]} is {100 * worst[1]:+.3f} % off the value the study "
              f"defines from today's baseline LinCov ({base[worst[0]]:.7g})")

    args = SimpleNamespace(requirements=a.requirements, json=False, quiet=False, out=str(out), no_plots=False,
                           montecarlo=not a.no_montecarlo, samples=a.samples, seed=a.seed)
    res = cmd_size(args, sc)

    # Pareto fronts: cost against each tightened requirement, the others held
    model = sizing.Model(bud, cat, reqs.limits)
    sol = sizing.solve(model)
    fronts = pareto_fronts(model, sol, reqs, base, out)
    grid = sizing.pairwise_grid_check(model, sol, n=25)

    # report
    units = cat.units
    L = ["# Hardware sizing study", "",
         f"Requirements `{Path(a.requirements).name}`: {reqs.description}.  Catalogue: {cat.source}.", "",
         f"Ipopt: {res['status']} in {res['timing_s']['solve']:.3f} s; error budget "
         f"{res['timing_s']['budget']:.1f} s{' (cached)' if res['timing_s']['budget_cached'] else ''}; verifying "
         f"LinCov {res['timing_s']['lincov_verification']:.1f} s"
         + (f"; Monte Carlo {res['timing_s']['montecarlo']:.1f} s" if res['timing_s']['montecarlo'] else "") + ".", "",
         f"**Total cost {res['cost']:.2f} {units}** "
         f"(all items at baseline grade: {cat.baseline_cost():.2f} {units}).", "",
         "| item | grade g | cost |", "|---|---|---|"]
    for it in cat.items:
        L.append(f"| {it} | {res['grades'][it]:.4f} | {sol.item_costs[it]:.2f} |")
    mc = res["verification"]["montecarlo"]
    L += ["", "Dual = cost saved per unit of relaxation of the limit (= marginal cost of tightening it), "
          f"{units} per output unit.  MC columns: N = {mc['n_samples'] if mc else 0} 3σ and its 95 % "
          "percentile-bootstrap interval.", "",
          "| requirement | limit | baseline 3σ | sized LinCov 3σ | active | dual | MC 3σ | MC 95 % | met (95 %) |",
          "|---|---|---|---|---|---|---|---|---|"]
    for r in res["requirements"]:
        n = r["name"]
        lc = res["verification"]["lincov_3sigma"][n]
        m = mc["requirements"][n] if mc else None
        L.append(f"| {n} | {r['limit']:.6g} | {base[n]:.6g} | {lc:.6g} | {'yes' if r['active'] else 'no'} | "
                 f"{r['dual']:.4g} | " + (f"{m['mc_3sigma']:.6g} | [{m['lo95']:.4g}, {m['hi95']:.4g}] | "
                                         f"{'yes' if m['met_95'] else 'NO'} |" if m else " | | |"))
    L += ["", f"Fresh LinCov at the chosen grades: every requirement met: {res['verification']['lincov_all_met']} "
          f"(max relative violation {res['verification']['lincov_max_rel_violation']:+.2e}).",
          ("" if not mc else f"Monte Carlo: {mc['n_failed']} failed samples; all requirements met at 95 % "
           f"(lower bound ≤ limit): {mc['all_met_95']}; demonstrated (upper bound ≤ limit): "
           f"{mc['all_demonstrated_95']}."),
          f"Brute force (25 × 25 log grid over every pair of items, others at the optimum): best feasible grid "
          f"point is {100 * -grid['best_rel_gain']:.3f} % dearer than the optimum (pair {grid['pair']}).", "",
          "Pareto fronts: " + ", ".join(f"`figures/study_pareto_{n.replace('.', '_')}.png`" for n in TIGHTENED), ""]
    for name, fr in fronts.items():
        L.append(f"- {name}: best achievable {fr['best_achievable']:.6g}; cost at the study limit "
                 f"{reqs.limits[name]:.6g}: {sol.cost:.2f}; at 1.01 × best: {fr['cost'][0]:.2f} {units}")
    L.append("")
    design = None if a.no_design else design_part(a, sc, cat, res, L, out)
    (out / "report.md").write_text("\n".join(L) + "\n")
    summary = {**res, "grid_check": grid, "design_study": design, "study_wall_s": time.perf_counter() - t0}
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=1))
    print("\n".join(L))


def design_part(a, sc, cat, res_fixed, L, out):
    """Grades and ACS (ω, ζ) together: Ipopt with exact AD gradients through LinCov, verified by a fresh
    LinCov and the Monte Carlo at the chosen design, brute-force grid over item pairs at that design."""
    reqs = load_requirements(a.design_requirements)
    args = SimpleNamespace(requirements=a.design_requirements, json=False, quiet=False, out=str(out / "design"),
                           no_plots=False, montecarlo=not a.no_montecarlo, samples=a.samples, seed=a.seed)
    res = cmd_size(args, sc)
    dv = res["design_variables"]
    names = list(dv["values"])
    s = DesignSensitivity(sc, design=tuple(names), outputs=list(reqs.limits)).evaluate(
        np.array([dv["values"][n] for n in names]), derivatives=False)
    model = sizing.Model(Budget(s.names, s.groups, s.V, sc.meta.name), cat, reqs.limits)
    sol = sizing.solve(model)                      # grades-only optimum at the chosen design
    grid = sizing.pairwise_grid_check(model, sol, n=25)
    mc = res["verification"]["montecarlo"]
    units = cat.units
    L += ["## With the ACS natural frequency and damping as design variables", "",
          f"Requirements `{Path(a.design_requirements).name}`: {reqs.description}.", "",
          f"Ipopt over the {len(cat.items)} log grades and ({', '.join(names)}), exact gradients by AD through LinCov "
          f"(symascent/lincov/design_sens.py), quasi-Newton Hessian: {res['status']} in {dv['evaluation_s']:.1f} s of "
          f"sensitivity evaluations ({dv['evaluations']} evaluations); whole `size` call {res['wall_s']:.1f} s "
          f"including the verifications.", "",
          f"**Total cost {res['cost']:.2f} {units}** (grades only, design fixed at the scenario's: "
          f"{res_fixed['cost']:.2f} {units}).", "",
          "| design variable | start | optimum | bounds | d cost*/d value |", "|---|---|---|---|---|"]
    for n in names:
        L.append(f"| {n} | {dv['start'][n]:.4g} | {dv['values'][n]:.6g} | {dv['bounds'][n]} | "
                 f"{dv['marginal_cost_per_unit'][n]:+.4g} {units}/unit |")
    L += ["", "| item | grade g |", "|---|---|"] + [f"| {it} | {res['grades'][it]:.4f} |" for it in cat.items]
    L += ["", "| requirement | limit | sized LinCov 3σ | active | dual | MC 3σ | MC 95 % | met (95 %) |",
          "|---|---|---|---|---|---|---|---|"]
    for r in res["requirements"]:
        n = r["name"]
        m = mc["requirements"][n] if mc else None
        L.append(f"| {n} | {r['limit']:.6g} | {res['verification']['lincov_3sigma'][n]:.6g} | "
                 f"{'yes' if r['active'] else 'no'} | {r['dual']:.4g} | "
                 + (f"{m['mc_3sigma']:.6g} | [{m['lo95']:.4g}, {m['hi95']:.4g}] | {'yes' if m['met_95'] else 'NO'} |"
                    if m else " | | |"))
    L += ["", f"Fresh LinCov at the chosen grades and design: every requirement met: "
          f"{res['verification']['lincov_all_met']} (max relative violation "
          f"{res['verification']['lincov_max_rel_violation']:+.2e}).",
          ("" if not mc else f"Monte Carlo at the chosen grades and design: {mc['n_failed']} failed samples; all "
           f"requirements met at 95 %: {mc['all_met_95']}."),
          f"Grades-only re-solve at the chosen design: {sol.cost:.4f} {units} (joint optimum {res['cost']:.4f}).",
          f"Brute force (25 × 25 log grid over every pair of items, others at the optimum, design fixed at the "
          f"optimum): best feasible grid point is {100 * -grid['best_rel_gain']:.3f} % dearer "
          f"(pair {grid['pair']}).", ""]
    return {"result": res, "grid_check": grid, "grades_only_cost_at_design": sol.cost}


if __name__ == "__main__":
    main()
