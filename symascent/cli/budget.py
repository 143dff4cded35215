"""``symascent budget``: exact error budget, each source group's share of every 3σ."""
from __future__ import annotations

import time
from pathlib import Path

from symascent.analysis.budget_tables import write_budget_tables
from symascent.closedloop.assembly import ClosedLoop
from symascent.lincov.budget import variance_contributions


def cmd_budget(args, sc) -> dict:
    t0 = time.perf_counter()
    cl = ClosedLoop(sc)
    bt = variance_contributions(cl)
    out = {"wall_s": time.perf_counter() - t0} | bt.to_json()
    out = {"case": out["case"], "wall_s": out["wall_s"], "groups": out["groups"], "outputs": out["outputs"]}
    if args.out:
        write_budget_tables(bt, args.out)
        if not args.no_plots:
            from symascent.plotting.budget import stacked_bars
            stacked_bars(bt, Path(args.out) / "figures")
    if not args.json and not args.quiet:
        print(f"case {sc.meta.name}: error budget in {out['wall_s']:.1f} s")
        for n in bt.names:
            if n.startswith("insertion"):
                o = out["outputs"][n]
                top = sorted(o["variance_fraction"].items(), key=lambda kv: -kv[1])[:3]
                print(f"  {n:34s} 3σ {o['total_3sigma']:.4g}: " +
                      ", ".join(f"{g} {100 * f:.0f} %" for g, f in top))
    return out
