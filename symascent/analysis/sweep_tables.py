"""A sweep as files: the table of every grid point (CSV, JSON, Markdown) and the budget's top contributors
at each point (long-format CSV; a Markdown table of the insertion entries)."""
from __future__ import annotations

import csv
import json
from pathlib import Path

from symascent.analysis.sweep import INSERTION_KEYS, KP_ENTRIES, KP_NAMES, SweepResult, flat_rss, kp_name


def table(res: SweepResult) -> tuple[list[str], list[list]]:
    """One row per grid point: index, the swept values, LinCov insertion 3σ, key-point RSS 3σ, the MC
    insertion 3σ (with ``-n``), wall time and kernels compiled."""
    keys = [k for k, _ in res.axes]
    cols = ["index"] + keys + [f"insertion_3sigma.{k}" for k in INSERTION_KEYS] + list(KP_NAMES)
    if res.n_mc:
        cols += [f"montecarlo.insertion_3sigma.{k}" for k in INSERTION_KEYS] + ["montecarlo.n_failed"]
    cols += ["wall_s", "compiled_kernels", "failed"]
    rows = []
    for p in res.points:                       # a failed point: its values and reason, empty results
        rss = flat_rss(p["key_points"])
        ins = p["insertion_3sigma"] or {}
        row = [p["index"]] + [p["values"][k] for k in keys] + [ins.get(k) for k in INSERTION_KEYS]
        row += [rss[n] if ins else None for n in KP_NAMES]
        if res.n_mc:
            mc = p["montecarlo"] or {"insertion_3sigma": {}, "n_failed": None}
            row += [mc["insertion_3sigma"].get(k) for k in INSERTION_KEYS] + [mc["n_failed"]]
        rows.append(row + [sum(p["wall_s"].values()), p["compiled_kernels"], p["failed"] or ""])
    return cols, rows


def _cell(x) -> str:
    if x is None:
        return ""
    if isinstance(x, float):
        return f"{x:.9g}"
    if isinstance(x, (list, dict)):
        return json.dumps(x)
    return str(x)


def _md(x) -> str:
    return "—" if x is None else f"{x:.5g}" if isinstance(x, float) else _cell(x).replace("|", "/")


def markdown(res: SweepResult) -> str:
    keys = [k for k, _ in res.axes]
    mc = f", Monte Carlo N = {res.n_mc} per point (seed {res.seed})" if res.n_mc else ""
    lines = [f"# Sweep: case {res.case}", "",
             f"{len(res.points)} grid points over {', '.join(f'{k} ({len(v)} values)' for k, v in res.axes)}; "
             f"{res.wall_s:.1f} s ({'Dask ' + str(res.scheduler) if res.scheduler else 'serial'}){mc}; "
             f"{res.compiled_kernels} kernel(s) compiled.", ""]
    if res.failed:
        lines += [f"{len(res.failed)} point(s) failed (nominal flight; results left empty):", ""]
        lines += [f"- point {f['index']} ({', '.join(f'{k}={_md(v)}' for k, v in f['values'].items())}): "
                  f"{f['reason']}" for f in res.failed] + [""]
    lines += ["## LinCov insertion 3σ", ""]
    head = ["#"] + keys + list(INSERTION_KEYS) + ["wall s", "compiled"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in res.points:
        ins = p["insertion_3sigma"] or {}
        row = [p["index"]] + [p["values"][k] for k in keys] + [ins.get(k) for k in INSERTION_KEYS]
        lines.append("| " + " | ".join(_md(x) for x in row + [sum(p["wall_s"].values()), p["compiled_kernels"]])
                     + " |")
    if res.n_mc:
        lines += ["", "## Monte Carlo insertion 3σ", ""]
        head = ["#"] + keys + list(INSERTION_KEYS) + ["failed"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for p in (p for p in res.points if p["montecarlo"]):
            m = p["montecarlo"]
            row = [p["index"]] + [p["values"][k] for k in keys] + [m["insertion_3sigma"][k] for k in INSERTION_KEYS]
            lines.append("| " + " | ".join(_md(x) for x in row + [m["n_failed"]]) + " |")
    lines += ["", "## LinCov key-point RSS 3σ (mass: 3σ)", ""]
    qs = [f"{'δx' if g.startswith('disp') else 'δe'} {q}" for g, q in KP_ENTRIES]
    head = ["#"] + keys + ["key point"] + qs
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in (p for p in res.points if p["key_points"]):
        rss = flat_rss(p["key_points"])
        for kp in p["key_points"]:
            row = [p["index"]] + [p["values"][k] for k in keys] + [kp] + [rss[kp_name(kp, g, q)] for g, q in KP_ENTRIES]
            lines.append("| " + " | ".join(_md(x) for x in row) + " |")
    lines += ["", "## Error budget: top contributors to each insertion 3σ (share of the variance)", ""]
    head = ["#"] + keys + list(INSERTION_KEYS)
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in (p for p in res.points if p["top_contributors"]):
        cells = [", ".join(f"{c['group']} {100 * c['variance_fraction']:.0f} %"
                           for c in p["top_contributors"][f"insertion_3sigma.{k}"]) for k in INSERTION_KEYS]
        lines.append("| " + " | ".join([_md(p["index"])] + [_md(p["values"][k]) for k in keys] + cells) + " |")
    lines += ["", "δx: dispersion of the true state; δe: navigation error. The top contributors of every key-point "
              "entry are in sweep_budget.csv and sweep.json."]
    return "\n".join(lines) + "\n"


def write_tables(res: SweepResult, outdir) -> list[Path]:
    """``sweep_table.csv``, ``sweep_table.json`` (columns + rows), ``sweep_budget.csv`` (one row per point,
    output and rank) and ``sweep.md`` in ``outdir``."""
    d = Path(outdir)
    d.mkdir(parents=True, exist_ok=True)
    cols, rows = table(res)
    with open(d / "sweep_table.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        w.writerows([[_cell(x) for x in r] for r in rows])
    (d / "sweep_table.json").write_text(json.dumps({"case": res.case, "columns": cols, "rows": rows}, indent=1))
    keys = [k for k, _ in res.axes]
    with open(d / "sweep_budget.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["index"] + keys + ["output", "rank", "group", "variance_fraction", "contribution_3sigma"])
        for p in res.points:
            for name, top in (p["top_contributors"] or {}).items():
                for r, c in enumerate(top, 1):
                    w.writerow([p["index"]] + [_cell(p["values"][k]) for k in keys] +
                               [name, r, c["group"], _cell(c["variance_fraction"]), _cell(c["contribution_3sigma"])])
    (d / "sweep.md").write_text(markdown(res))
    return [d / "sweep_table.csv", d / "sweep_table.json", d / "sweep_budget.csv", d / "sweep.md"]
