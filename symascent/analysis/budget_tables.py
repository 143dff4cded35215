"""The error budget as files: JSON, CSV (3σ contributions) and Markdown (variance fractions)."""
from __future__ import annotations

import csv
import json
from pathlib import Path

from symascent.lincov.budget import Budget


def write_budget_tables(bt: Budget, outdir) -> list[Path]:
    d = Path(outdir)
    d.mkdir(parents=True, exist_ok=True)
    groups, names = bt.groups, bt.names
    table = bt.table()
    js = d / f"budget_{bt.case}.json"
    js.write_text(json.dumps(bt.to_json(), indent=1))
    cp = d / f"budget_{bt.case}.csv"
    with cp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["output", "total_3sigma"] + groups)
        for n in names:
            o = table[n]
            w.writerow([n, o["total_3sigma"]] + [o["contributions_3sigma"][g] for g in groups])
    md = d / f"budget_{bt.case}.md"
    lines = [f"# Error budget — {bt.case}", "", "Variance fractions (%) of each output's 3σ² by source group.", "",
             "| output | 3σ | " + " | ".join(groups) + " |", "|---|---|" + "---|" * len(groups)]
    for n in names:
        o = table[n]
        lines.append(f"| {n} | {o['total_3sigma']:.4g} | " +
                     " | ".join(f"{100 * o['variance_fraction'][g]:.1f}" for g in groups) + " |")
    md.write_text("\n".join(lines) + "\n")
    return [js, cp, md]
