"""Study: Betts' Delta III launch to GTO (issue 16) — refined multi-phase solve vs 7529.712 kg.

Usage: python studies/delta3/run.py [--case PATH] [--mesh 3 3 4 10] [--err-tol 1e-8]
       [--mass-tol 1e-3] [--repeats 5] [--uniform] [--out DIR] [--no-plots] [--set key=value ...]

Runs the adaptive mesh refinement from the honest guess, prints the delivered mass (ours, Betts',
ASSET's), the refinement history, the re-simulated terminal element errors and the timing; then
re-solves the final mesh ``--repeats`` times from the honest guess (NLP built once, so the solve is
"warm": libraries loaded, SX graph built) and prints the median Ipopt time.  ``--uniform`` adds a
uniform-mesh convergence table.  Writes delta3.json and the figures to DIR (default
studies/delta3/out).
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from symascent.cli.delta3 import parse_overrides, report_lines
from symascent.design import delta3 as d3
from symascent.design import multiphase as mp
from symascent.plotting.delta3 import figures


def warm_timing(res, repeats: int) -> dict:
    """Median Ipopt wall time of re-solving the final mesh from the honest guess (NLP built once)."""
    prob, u = d3.build_problem(res.case)
    guess = d3.HonestGuess(res.case, prob, u)
    tr = mp.Transcription(prob, res.solution.mesh)
    times, iters = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        s = tr.solve(guess)
        times.append(time.perf_counter() - t0)
        iters.append(s.iterations)
    return {"build_s": tr.build_s, "median_solve_s": statistics.median(times), "min_solve_s": min(times),
            "iterations": iters[0], "final_mass_kg": -s.objective * u.M}


def uniform_table(case, counts_list):
    rows = []
    for counts in counts_list:
        r = d3.optimize_delta3(case, mesh=counts, refine=False)
        s = r.summary
        rows.append((counts, s["final_mass_kg"], s["refinement"][0]["max_error"], s["iterations"],
                     s["refinement"][0]["solve_s"], s["resim"]["errors"]["a_m"]))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default=None, help="scenario TOML (default: built-in delta3_gto)")
    ap.add_argument("--mesh", type=int, nargs=4, default=list(d3.MESH0), help="initial intervals per phase")
    ap.add_argument("--err-tol", type=float, default=d3.ERR_TOL, help="interval error tolerance (scaled)")
    ap.add_argument("--mass-tol", type=float, default=d3.MASS_TOL_KG, help="optimum-moved tolerance (kg)")
    ap.add_argument("--repeats", type=int, default=5, help="warm re-solves of the final mesh for timing")
    ap.add_argument("--uniform", action="store_true", help="also print a uniform-mesh convergence table")
    ap.add_argument("--out", default=str(Path(__file__).parent / "out"))
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args(argv)
    case = d3.load_case(a.case, parse_overrides(a.sets))
    res = d3.optimize_delta3(case, mesh=tuple(a.mesh), err_tol=a.err_tol, mass_tol_kg=a.mass_tol, say=print)
    for line in report_lines(res.summary):
        print(line)
    warm = warm_timing(res, a.repeats) if a.repeats > 0 else None
    if warm:
        print(f"  warm re-solve of the final mesh from the honest guess ({a.repeats}×): median "
              f"{warm['median_solve_s']:.3f} s, min {warm['min_solve_s']:.3f} s, {warm['iterations']} iterations "
              f"(NLP build {warm['build_s']:.2f} s once)")
    if a.uniform:
        print("\n  uniform meshes (no refinement):")
        print(f"  {'intervals':>18s} {'mass kg':>14s} {'max err':>9s} {'iter':>5s} {'solve s':>8s} {'resim Δa m':>11s}")
        for c, m, e, it, ts, da in uniform_table(case, [(2, 2, 3, 8), (3, 3, 4, 10), (4, 4, 5, 12),
                                                         (8, 8, 10, 30), (16, 16, 20, 60)]):
            print(f"  {list(c)!s:>18s} {m:14.6f} {e:9.2e} {it:5d} {ts:8.3f} {da:11.3f}")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "delta3.json").write_text(json.dumps({**res.summary, "warm": warm}, indent=1))
    if not a.no_plots:
        for p in figures(res, out / "figures"):
            print(f"  figure: {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
