"""Study: optimal vs optimised-closed-loop vs seed-profile ascent (issue 6).

Usage: python studies/optimize_nominal/run.py [--case baseline] [--out DIR] [--set key=value ...]

Writes ``optimize_nominal.npz/.json`` and the three comparison figures to DIR (default
``studies/optimize_nominal/out``) and prints the summary table and the gap analysis.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from symascent.cli.optimize import write_outputs
from symascent.config import scenario as config
from symascent.config.scenario import parse_value
from symascent.design.optimize_nominal import optimize_nominal


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="baseline")
    ap.add_argument("--out", default=str(Path(__file__).parent / "out"))
    ap.add_argument("--set", dest="sets", action="append", default=[])
    a = ap.parse_args(argv)
    over = {k.strip(): parse_value(v.strip()) for k, v in (s.split("=", 1) for s in a.sets)}
    sc = config.load(a.case, over)
    res = optimize_nominal(sc, say=print)
    write_outputs(res, a.out, plots=True, say=print)
    d = res.to_json()
    print(f"\n{'ascent':28s} {'propellant kg':>14s} {'burn s':>10s} {'solve s':>8s}  status")
    for k in ("optimal", "closed_loop_optimised", "seed_profile"):
        R = d[k]
        print(f"{k:28s} {R['propellant_kg']:14.3f} {R['burn_time_s']:10.3f} {R['solve_s']:8.2f}  {R['status']}")
    print("\ngap:", json.dumps(d["gap"], indent=1))
    print(f"wall {d['wall_s']:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
