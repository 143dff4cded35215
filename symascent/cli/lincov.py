"""``symascent lincov``: linear covariance analysis about the nominal."""
from __future__ import annotations

from pathlib import Path

from symascent.closedloop.assembly import ClosedLoop
from symascent.closedloop.outputs import OUTPUTS
from symascent.config.scenario import BUILTIN, load
from symascent.io import results
from symascent.lincov.propagate import run
from symascent.lincov.summary import SEED_TABLE_7_7_LC, summary

SEED_CASES = ("baseline", "high_cost", "low_cost")
INSERTION_UNITS = {"burn_time_s": ("burn time", "s"), "altitude_m": ("altitude", "m"), "speed_mps": ("speed", "m/s"),
                   "fpa_deg": ("flight-path angle", "deg"), "inclination_deg": ("inclination", "deg"),
                   "raan_deg": ("RAAN", "deg"), "propellant_kg": ("propellant", "kg")}


def insertion_table(out: dict, sc, outdir) -> list[Path]:
    """The insertion 3σ table (seed Table 7.7 layout) as Markdown and CSV (named columns) in ``outdir``;
    the seed's LinCov values and the ratio to them only for the seed's own cases."""
    import csv
    d = Path(outdir)
    d.mkdir(parents=True, exist_ok=True)
    seed = sc.meta.name in SEED_CASES
    scale = sc.errors.scale
    cols = ["quantity", "description", "unit", "lincov_3sigma"]
    cols += ["seed_lincov_3sigma", "ratio_to_seed"] if seed else []
    rows = []
    for k, v in out["insertion_3sigma"].items():
        desc, unit = INSERTION_UNITS.get(k, (k, ""))
        row = [k, desc, unit, v]
        if seed:
            ref = SEED_TABLE_7_7_LC.get(k)
            row += [ref * scale, v / (ref * scale)] if ref else [None, None]
        rows.append(row)
    stem = f"lincov_insertion_{sc.meta.name}"
    with open(d / f"{stem}.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        w.writerows([["" if x is None else (f"{x:.9g}" if isinstance(x, float) else x) for x in r] for r in rows])
    md = [f"# LinCov insertion dispersions 3σ — case {sc.meta.name}", "",
          "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    md += ["| " + " | ".join("—" if x is None else (f"{x:.6g}" if isinstance(x, float) else str(x)) for x in r) + " |"
           for r in rows]
    if seed:
        md += ["", f"Seed values: Rose (2012) Table 7.7, LinCov column, × errors.scale = {scale:g}."]
    (d / f"{stem}.md").write_text("\n".join(md) + "\n")
    return [d / f"{stem}.md", d / f"{stem}.csv"]


def is_seed_case(sc) -> bool:
    """The scenario is one of the seed's own cases (by name) and equal to it key for key: only then are the
    seed's published Table 7.7 values a reference for it."""
    return sc.meta.name in BUILTIN and sc == load(sc.meta.name)


def cmd_lincov(args, sc) -> dict:
    cl = ClosedLoop(sc)
    res = run(cl)
    out = summary(cl, res)
    if args.out:
        arrays = {"t_s": res.t, "sigma_out": res.sigma_out, "C_meco": res.C_meco}
        arrays.update({f"sigma_disp_{k}": v for k, v in res.sigma_disp.items()})
        arrays.update({f"sigma_nav_{k}": v for k, v in res.sigma_nav.items()})
        arrays.update({f"sigma_filter_{k}": v for k, v in res.sigma_filter.items() if k != "P_meco"})
        results.save(args.out, "lincov", arrays, results.metadata(sc, "lincov", summary=out, outputs=list(OUTPUTS),
                                                                  timing=res.timing))
        insertion_table(out, sc, args.out)
        if not args.no_plots:
            from symascent.plotting.covariance import lincov_figures
            lincov_figures(res, Path(args.out) / "figures", case=sc.meta.name)
            from symascent.cli.aided import aided_figures
            aided_figures(cl, res, Path(args.out) / "figures")
    if not args.quiet and not args.json:
        print(f"case {sc.meta.name}: LinCov in {res.wall_s:.2f} s ({res.timing})")
        seed = is_seed_case(sc)
        for k, v in out["insertion_3sigma"].items():
            ref = SEED_TABLE_7_7_LC.get(k) if seed else None
            scale = sc.errors.scale
            ratio = f"  ratio to seed LC x{scale:g}: {v / (ref * scale):.3f}" if ref else ""
            print(f"  insertion 3σ {k:16s} {v:.6g}{ratio}")
    return out
