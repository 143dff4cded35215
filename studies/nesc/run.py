"""NESC atmospheric check cases 01, 04–10: fly each case, compare with the tools, plot.

Prints the validation table (case × column: our worst |difference| over the tools / the tools'
spread, pass/fail) and writes ``table.md``, ``table.json`` and one overlay figure per case to
``--out`` (default ``out/nesc``).  Metric: see :mod:`symascent.truth.earth.nesc`.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from symascent.truth.earth import nesc

CASES = ("01", "04", "05", "06", "07", "08", "09", "10")


def overlay(cid, case, t, y, tools, out: Path):
    cols = [c for c in nesc.COLUMNS if sum(c in d.dtype.names for d in tools.values()) >= 2]
    fig = Figure(figsize=(14, 2.2 * len(cols)))
    for k, col in enumerate(cols):
        name, fac = nesc.COLUMNS[col]
        ours = y[name] * fac
        ax = fig.add_subplot(len(cols), 2, 2 * k + 1)
        axd = fig.add_subplot(len(cols), 2, 2 * k + 2)
        ax.plot(t, ours, "k-", lw=2, label="symascent")
        for s, d in tools.items():
            if col in d.dtype.names:
                ax.plot(d["time"], d[col], "--", lw=1, label=f"sim_{s}")
                axd.plot(d["time"], np.interp(d["time"], t, ours) - d[col], lw=1,
                         label=f"ours − sim_{s}")
        ax.set_ylabel(col, fontsize=7)
        axd.set_ylabel("Δ " + col, fontsize=7)
        if k == 0:
            ax.legend(fontsize=7)
            axd.legend(fontsize=7)
    fig.suptitle(f"NESC atmospheric case {cid} ({case['dir']})")
    fig.tight_layout(rect=(0, 0, 1, 0.98))
    fig.savefig(out / f"case{cid}.png", dpi=80)


def run(cases, out: Path, h_s: float, plots: bool):
    all_cases = nesc.load_cases()
    rows, summary = [], {}
    for cid in cases:
        case = all_cases[cid]
        nesc.fly(case, h_s)                      # warm-up (builds the CasADi graph once)
        t, _, y, wall = nesc.fly(case, h_s)
        tools = nesc.read_tools(case)
        res = nesc.compare(t, y, tools)
        summary[cid] = {"wall_s": wall, "columns": {
            r.column: {"ours_worst": r.ours_worst, "ours_by_tool": r.ours_by_tool,
                       "spread": r.spread, "threshold": r.threshold, "zero_valued": r.zero_valued,
                       "fp_tie": r.fp_tie, "passed": r.passed}
            for r in res}}
        for r in res:
            nearest = min(r.ours_by_tool.values())
            zero = " (zero-valued)" if r.zero_valued else ""
            rows.append(f"| {cid} | {r.column} | {r.ours_worst:.3e} | {r.spread:.3e} | "
                        f"{r.threshold:.3e}{zero} | {nearest:.3e} | "
                        f"{'pass' if r.passed else 'FAIL'} |")
        if plots:
            overlay(cid, case, t, y, tools, out)
        print(f"case {cid}: flown in {wall:.3f} s warm, "
              f"{sum(r.passed for r in res)}/{len(res)} columns pass", flush=True)
    head = [("| case | column | ours worst | tools' spread | threshold | ours vs nearest tool | "
            "result |"), "|---|---|---|---|---|---|---|"]
    table = "\n".join(head + rows)
    print(table)
    (out / "table.md").write_text(table + "\n")
    (out / "table.json").write_text(json.dumps(summary, indent=1))
    return summary


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/nesc", help="output directory (default out/nesc)")
    ap.add_argument("--cases", nargs="*", default=list(CASES), help="case ids, e.g. 01 09")
    ap.add_argument("--step", type=float, default=0.01, help="RK4 step in s (default 0.01)")
    ap.add_argument("--no-plots", action="store_true", help="skip the overlay figures")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    run(a.cases, out, a.step, not a.no_plots)


if __name__ == "__main__":
    main()
