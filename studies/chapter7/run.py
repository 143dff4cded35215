"""Rose (2012) Chapter 7 replication: LinCov and Monte Carlo (N = 500 each, as the seed) on the
baseline, high-cost and low-cost cases, with a report placing our LC, our MC and the seed's published
LC and MC side by side.

    python3 studies/chapter7/run.py [--samples 500] [--seed 1] [--workers 1] [--out out/chapter7]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from symascent import lincov, montecarlo
from symascent.analysis import compare
from symascent.cli.montecarlo import progress_bar
from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import ClosedLoop
from symascent.config import scenario as config

# Seed Tables 7.7 (baseline; inclination misprint corrected, design note §6), 7.12 and 7.17:
# LC and MC 3-sigma at MECO.  High/low-cost LC values are exactly 0.1x / 10x the baseline LC (the
# seed's LC is linear in the error level); the MC columns are as printed in the seed where we have
# them, otherwise None.
SEED = {
    "baseline": {"LC": lincov.SEED_TABLE_7_7_LC,
                 "MC": {"burn_time_s": 4.76313, "altitude_m": 398.687, "speed_mps": 1.26162, "fpa_deg": 0.096515,
                        "inclination_deg": 0.065890, "raan_deg": 0.148147, "propellant_kg": 40.9902}},
    "high_cost": {"LC": {k: 0.1 * v for k, v in lincov.SEED_TABLE_7_7_LC.items()},
                  "MC": {"propellant_kg": 4.10670}},       # Table 7.11 wet mass at MECO
    "low_cost": {"LC": {k: 10 * v for k, v in lincov.SEED_TABLE_7_7_LC.items()},
                 "MC": {"propellant_kg": 409.043}},        # Table 7.16 wet mass at MECO
}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=500)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out", default="out/chapter7")
    a = p.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    lines = ["# Chapter 7 replication", "",
             f"N = {a.samples} Monte Carlo samples per case, root seed {a.seed}.", ""]
    summary = {}
    lc_results = {}
    for case in ("baseline", "high_cost", "low_cost"):
        sc = config.load(case)
        cl = ClosedLoop(sc)
        t0 = time.perf_counter()
        res = lincov.run(cl)
        lc_results[case] = res
        lc = lincov.summary(cl, res)
        t_lc = time.perf_counter() - t0
        t0 = time.perf_counter()
        data = montecarlo.run(sc, a.samples, a.seed, workers=a.workers, out=out / case, resume=True,
                              progress=progress_bar)
        st = montecarlo.statistics(cl, simulate.nominal(cl), data, a.seed)
        t_mc = time.perf_counter() - t0
        mc = st.to_json()
        pd = compare.percent_diff(lc, mc)
        worst, where = compare.worst_entry(pd)
        boot = compare.bootstrap_table(st, lc, 0.99)
        compare.write_tables(lc, mc, pd, out / case)
        inside = sum(v["inside"] for v in boot.values())
        summary[case] = {"max_percent_diff": worst, "worst_entry": where, "lincov_s": t_lc, "montecarlo_s": t_mc,
                         "n_failed": mc["n_failed"], "bootstrap99_inside": f"{inside}/{len(boot)}"}
        lines += [f"## {case}", "",
                  f"LinCov {t_lc:.1f} s, Monte Carlo {t_mc:.1f} s ({a.samples / t_mc:.1f} samples/s), "
                  f"{mc['n_failed']} failed; max normalised % difference {worst:.2f} at `{where}`; "
                  f"LinCov inside the MC 99 % bootstrap interval for {inside} of {len(boot)} entries.", "",
                  "| MECO 3σ | our LC | our MC | % diff | seed LC | seed MC |", "|---|---|---|---|---|---|"]
        for k in compare.INSERTION:
            s_lc = SEED[case]["LC"].get(k)
            s_mc = SEED[case]["MC"].get(k)
            lines.append(f"| {k} | {lc['insertion_3sigma'][k]:.6g} | {mc['insertion_3sigma'][k]:.6g} | "
                         f"{pd['insertion_3sigma'][k]:.3g} | {'' if s_lc is None else f'{s_lc:.6g}'} | "
                         f"{'' if s_mc is None else f'{s_mc:.6g}'} |")
        lines.append("")
    from symascent.plotting.covariance import case_comparison_figures
    figs = case_comparison_figures(lc_results, out / "figures")     # seed Figures 7.35-7.39
    lines += ["## Case comparison (LinCov, log scale)", ""] + [f"![{p.stem}](figures/{p.name})" for p in figs]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
