"""``symascent size``: its options and its handler (progress lines, the Pareto figure of the requirement
with the largest marginal cost, ``sizing.json``)."""
from __future__ import annotations

import json
import time
from pathlib import Path

from symascent.cli.montecarlo import progress_bar
from symascent.config.scenario import ConfigError
from symascent.design.catalogue import load_catalogue
from symascent.design.jsonable import jsonable
from symascent.design.requirements import aiding_candidates, load_requirements
from symascent.design.sizing import pareto_front
from symascent.design.sizing_aided import cheapest, size_subsets, subset_table
from symascent.design.sizing_result import SizingResult, size
from symascent.design.verification import sized_scenario, verify_lincov, verify_montecarlo


def add_size_arguments(q) -> None:
    """The ``size`` sub-command's own options (the CLI adds the common ones: --case, --set, --out, --json,
    --quiet, --no-plots).  ``-n 0`` is an error (use --no-montecarlo to skip the Monte Carlo)."""
    from symascent.cli.argtypes import mc_samples, nonnegative_int
    q.add_argument("--requirements", required=True, metavar="FILE", help="TOML file of 3σ requirements")
    q.add_argument("-n", "--samples", type=mc_samples, default=500,
                   help="Monte Carlo verification samples (at least 2; --no-montecarlo skips it)")
    q.add_argument("--seed", type=nonnegative_int, default=1, help="root seed of the Monte Carlo verification")
    q.add_argument("--no-montecarlo", dest="montecarlo", action="store_false",
                   help="verify with LinCov only (skip the Monte Carlo)")
    q.add_argument("--aiding", default=None, metavar="SENSORS",
                   help="candidate aiding sensors, comma-separated (star_tracker,beacon,altimeter; overrides the "
                        "requirements file's aiding key): every subset is sized, each by Ipopt with exact gradients "
                        "through LinCov; 'none' sizes the unaided configuration only")


def say_solution(say, sc, bud, sol, units: str) -> None:
    """The solve's progress line (and, with design variables, one line per variable)."""
    if sol.design:
        dv = sol.design
        say(f"case {sc.meta.name}: grades and closed-loop design ({', '.join(dv['values'])}) by Ipopt with exact "
            f"gradients: {sol.status} in {sol.solve_s:.1f} s ({sol.iterations} iterations, {dv['evaluations']} LinCov "
            f"sensitivity evaluations, {dv['evaluation_s']:.1f} s; kernels {dv['kernels_s']:.1f} s)")
        for n, v in dv["values"].items():
            say(f"  {n:16s} = {v:.6g}   (start {dv['start'][n]:.6g}, bounds {dv['bounds'][n]}"
                f"{', at a bound' if dv['at_bound'][n] else ''}; d cost*/d {n} = "
                f"{dv['marginal_cost_per_unit'][n]:+.4g} {units} per unit)")
    else:
        say(f"case {sc.meta.name}: error budget in {bud.wall_s:.1f} s{' (cached)' if bud.cached else ''}; "
            f"Ipopt {sol.status} in {sol.solve_s:.3f} s ({sol.iterations} iterations)")


def say_table(say, cat, sol) -> None:
    """Total cost, grades and the requirement table."""
    say(f"total cost {sol.cost:.6g} {cat.units} (baseline grades: {cat.baseline_cost():.6g} {cat.units})")
    for it in cat.items:
        say(f"  {it:14s} g = {sol.grades[it]:.4f}   cost {sol.item_costs[it]:9.3f}")
    say(f"  {'requirement':52s} {'limit':>11s} {'LinCov 3σ':>11s} active  dual [{cat.units}/unit]")
    for r in sol.requirements():
        say(f"  {r['name']:52s} {r['limit']:11.5g} {r['achieved']:11.5g}  {'yes' if r['active'] else 'no ':5s} "
            f"{r['dual']:.5g}")


def write_pareto(say, d: Path, model, bud, sol) -> None:
    """The Pareto front (figure and JSON) of the active requirement with the largest dual × limit."""
    act = [j for j in range(len(sol.names)) if sol.active[j]]
    if not act:
        return
    j = max(act, key=lambda i: sol.duals[i] * sol.limits[i])
    name = sol.names[j]
    front = pareto_front(model, name)
    from symascent.plotting.sizing import pareto_figure  # (matplotlib only when figures are drawn)
    p = pareto_figure(front, d / "figures" / f"pareto_{name.replace('.', '_')}.png",
                      mark=(sol.limits[j], sol.cost), baseline=bud.three_sigma()[name])
    (d / f"pareto_{name.replace('.', '_')}.json").write_text(json.dumps(jsonable(front), indent=1))
    say(f"figure: {p}")


def cmd_size(args, sc) -> dict:
    """``symascent size --requirements FILE [--json] [--quiet] [--out DIR] [--no-plots] [--no-montecarlo]
    [-n 500] [--seed 1]``: the --json dict (:meth:`SizingResult.to_json`)."""
    t0 = time.perf_counter()
    quiet = getattr(args, "quiet", False) or getattr(args, "json", False)
    say = (lambda *a: None) if quiet else print
    samples = int(getattr(args, "samples", 500))         # (was `or 500`: -n 0 silently ran N = 500)
    if getattr(args, "montecarlo", True) and samples < 2:
        raise ConfigError(f"--samples: the Monte Carlo verification needs at least 2 samples, got {args.samples}")
    reqs = load_requirements(args.requirements)
    aiding = reqs.aiding
    if getattr(args, "aiding", None) is not None:
        aiding = () if args.aiding == "none" else aiding_candidates(
            [s for s in args.aiding.split(",") if s], "--aiding")
        if aiding and reqs.variables:
            raise ConfigError("--aiding: sizing aiding subsets together with [design_variables] is not supported")
    cat = load_catalogue(reqs.catalogue)
    for s_ in aiding:
        cat.with_sensors((s_,))                         # a candidate the catalogue does not offer: the key named
    sc, bud, model, sol = size(sc, reqs, cat, cache=getattr(args, "cache", True))
    say_solution(say, sc, bud, sol, cat.units)
    sized = sized_scenario(sc, cat, sol.grades)
    lc = verify_lincov(sized, reqs.limits)
    say(f"verifying LinCov in {lc.wall_s:.1f} s: every requirement met: {lc.all_met} "
        f"(max relative violation {lc.max_rel_violation:+.2e})")
    mc = None
    if getattr(args, "montecarlo", True):
        mc = verify_montecarlo(sized, reqs.limits, samples, int(getattr(args, "seed", 1)),
                               progress=None if quiet else progress_bar, cl=lc.closed_loop)
        say(f"Monte Carlo N = {mc['n_samples']} ({mc['n_failed']} failed) in {mc['wall_s']:.1f} s: every requirement "
            f"met at 95 %: {mc['all_met_95']} (demonstrated: {mc['all_demonstrated_95']})")
    say_table(say, cat, sol)
    res = SizingResult.of(sc, bud, sol, lc, mc)
    if aiding:
        res.aiding = aiding_json(say, sc, cat, reqs.limits, aiding, sol, getattr(args, "out", None))
    out = getattr(args, "out", None)
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        if not getattr(args, "no_plots", False):
            write_pareto(say, Path(out), model, bud, sol)
    res.wall_s = time.perf_counter() - t0
    if out:
        (Path(out) / "sizing.json").write_text(json.dumps(res.to_json(), indent=1))
    return res.to_json()


def aiding_json(say, sc, cat, limits: dict, candidates, unaided, out) -> dict:
    """Every subset of the candidate aiding sensors sized (the empty one is the solution above), the table
    printed (and written to ``DIR/aiding_subsets.md``), the JSON entry ``aiding``."""
    say(f"aiding subsets of {', '.join(candidates)}:")
    results = size_subsets(sc, cat, limits, candidates, unaided, progress=lambda m: say("  " + m))
    table = subset_table(results, cat.units)
    say(table)
    best = cheapest(results)
    if best is not None:
        say(f"cheapest configuration: {' + '.join(best.sensors) or 'unaided'} at {best.solution.cost:.2f} {cat.units} "
            f"(unaided optimum {unaided.cost:.2f} {cat.units})")
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "aiding_subsets.md").write_text(table + "\n")
    return {"candidates": list(candidates), "subsets": [r.to_json() for r in results],
            "cheapest": None if best is None else list(best.sensors),
            "cheapest_cost": None if best is None else best.solution.cost}
