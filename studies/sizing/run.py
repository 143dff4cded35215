"""Hardware sizing study (issue 5, item 6): the cheapest catalogue grades meeting insertion 3σ at 60 % of the
baseline LinCov for altitude, speed and FPA (baseline values elsewhere), verified by a fresh LinCov and an
N = 500 Monte Carlo, with cost-versus-requirement Pareto fronts and a brute-force check of the optimum; then
(issue 12) every subset of the aiding sensors sized with exact gradients through LinCov, each optimum checked
by a fresh LinCov, and the gradient checked against central differences.

    python3 studies/sizing/run.py [--samples 500] [--seed 1] [--no-montecarlo] [--no-design] [--no-aiding]
                                  [--aiding star_tracker,beacon,altimeter] [--out out/sizing]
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
from symascent.design.sizing_aided import AidedModel, cheapest, size_subsets, subset_table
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
    p.add_argument("--no-aiding", action="store_true", help="skip the aiding-subset part")
    p.add_argument("--aiding", default="star_tracker,beacon,altimeter", help="candidate aiding sensors")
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
    aided = None if a.no_aiding else aiding_part(a, sc, cat, reqs, sol, L)
    (out / "report.md").write_text("\n".join(L) + "\n")
    summary = {**res, "grid_check": grid, "design_study": design, "aiding_study": aided,
               "study_wall_s": time.perf_counter() - t0}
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


def gradient_check(sc, cat, reqs, sensors, h: float = 1e-3) -> dict:
    """The exact ∂V/∂s of one aided configuration at g = 1 against central differences of V in each
    variance scale s_i (step ±h), over every requirement: the largest difference relative to the largest
    |∂V_j/∂s_i| of that item."""
    am = AidedModel(sc, cat, reqs.limits, sensors)
    n = len(am.items)
    ev = am.at(np.ones(n))
    out = {}
    for i, name in enumerate(am.item_names):
        gp, gm = np.ones(n), np.ones(n)
        gp[i], gm[i] = np.sqrt(1 + h), np.sqrt(1 - h)
        fd = (am.at(gp).V - am.at(gm).V) / (2 * h)
        scale = max(float(np.abs(ev.dV[:, i]).max()), 1e-300)
        out[name] = float(np.abs(ev.dV[:, i] - fd).max() / scale)
    return {"sensors": list(sensors), "h": h, "max_rel_error": out, "evaluation_s": float(ev.wall_s)}


def aiding_part(a, sc, cat, reqs, unaided, L):
    """Every subset of the aiding sensors (Ipopt with exact gradients through LinCov), each optimum checked by
    a fresh LinCov; the answer: is a star tracker or a beacon cheaper than the unaided optimum's upgrades?"""
    cands = tuple(x for x in a.aiding.split(",") if x)
    results = size_subsets(sc, cat, reqs.limits, cands, unaided, progress=print)
    units = cat.units
    by = {r.sensors: r for r in results}
    upgrade = sum(c - cat.items[n].cost0 for n, c in unaided.item_costs.items() if unaided.grades[n] < 1)
    L += ["## Sizing with aiding (issue 12)", "",
          f"Candidates {', '.join(cands)}; every subset one Ipopt solve over the log grades of the items and of the "
          "installed sensors, exact gradients through LinCov (symascent/lincov/aided_sens.py), quasi-Newton Hessian, "
          "started from the unaided optimum and (two sensors or more) from the cheapest smaller configuration's "
          "optimum with the added sensors at g_max, the cheaper kept; a sensor not installed costs nothing.", "",
          subset_table(results, units), "",
          "| installed aiding | fresh LinCov max relative violation | sensitivity evaluations | "
          "optimum from each start |",
          "|---|---|---|---|"]
    for r in results:
        if r.solution is not None:
            ev = (r.solution.design or {}).get("evaluations", "GP")
            viol = r.info.get("lincov_max_rel_violation", float("nan"))
            starts = ", ".join(f"{k}: {v:.2f}" if isinstance(v, float) else f"{k}: failed ({v})"
                               for k, v in r.info.get("start_costs", {}).items()) or "global (GP)"
            L.append(f"| {' + '.join(r.sensors) or 'none'} | {viol:+.2e} | {ev} | {starts} |")
    L.append("")
    answer = {"unaided_cost": unaided.cost, "unaided_upgrade_spend": upgrade}
    for s in ("star_tracker", "beacon"):
        r = by.get((s,))
        if r is None:
            continue
        if r.solution is None:
            L.append(f"- {s} alone: infeasible ({r.reason}).")
            answer[s] = None
            continue
        c = r.solution.cost
        answer[s] = {"cost": c, "sensor_cost": r.solution.item_costs[s], "saving": unaided.cost - c}
        L.append(f"- {s} alone: optimum {c:.2f} {units} against the unaided {unaided.cost:.2f} {units} "
                 f"({'cheaper' if c < unaided.cost else 'dearer'} by {abs(unaided.cost - c):.2f} {units}; the sensor "
                 f"itself {r.solution.item_costs[s]:.2f} {units} at g = {r.solution.grades[s]:.3f}).  The unaided "
                 f"optimum spends {upgrade:.2f} {units} above the baseline price on the items it upgrades (g < 1).")
    best = cheapest(results)
    if best is not None:
        L.append(f"- cheapest configuration: {' + '.join(best.sensors) or 'unaided'} at "
                 f"{best.solution.cost:.2f} {units}.")
    t0 = time.perf_counter()
    chk = gradient_check(sc, cat, reqs, ("star_tracker", "beacon"))
    L += ["", f"Gradient check (star tracker + beacon at g = 1, central differences in each g², step 1e-3, "
          f"{time.perf_counter() - t0:.0f} s): largest difference relative to the item's largest |∂V/∂g²|: "
          + ", ".join(f"{n} {v:.1e}" for n, v in chk["max_rel_error"].items()) + ".", ""]
    return {"subsets": [r.to_json() for r in results], "answer": answer, "gradient_check": chk}


if __name__ == "__main__":
    main()
