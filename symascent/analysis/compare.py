"""LinCov against Monte Carlo (seed §7.1.3): normalised percent differences (Eq. 7.4, MC-normalised),
bootstrap intervals, and the comparison tables of the seed's Tables 7.3–7.7."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from symascent.closedloop.outputs import DISP_BLOCKS, KEY_POINTS, NAV_PAIRS
from symascent.config.units import DEG
from symascent.math import orbit
from symascent.montecarlo.statistics import bootstrap_ci

INSERTION = ("burn_time_s",) + orbit.QUANTITIES + ("propellant_kg",)


def pct(mc, lc):
    mc, lc = np.asarray(mc, float), np.asarray(lc, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.abs(mc - lc) / np.abs(mc) * 100.0
    return np.where(mc == 0, np.nan, out)


def percent_diff(lc: dict, mc: dict) -> dict:
    out = {"key_points": {}, "insertion_3sigma": {}}
    for kp in KEY_POINTS:
        out["key_points"][kp] = {}
        for group in ("dispersion_3sigma", "nav_error_3sigma"):
            g = {}
            for q, v in lc["key_points"][kp][group].items():
                p = pct(mc["key_points"][kp][group][q], v)
                g[q] = [None if np.isnan(x) else float(x) for x in np.atleast_1d(p)] if np.ndim(v) else (
                    None if np.isnan(p) else float(p))
            out["key_points"][kp][group] = g
    for k in INSERTION:
        p = pct(mc["insertion_3sigma"][k], lc["insertion_3sigma"][k])
        out["insertion_3sigma"][k] = None if np.isnan(p) else float(p)
    return out


def worst_entry(pd: dict) -> tuple[float, str]:
    """max over every RSS entry, the mass and every insertion entry (design note §5); MC = 0 skipped."""
    best = (-1.0, "")
    for kp, groups in pd["key_points"].items():
        for group, qs in groups.items():
            for q, v in qs.items():
                val = v[-1] if isinstance(v, list) else v
                if val is not None and val > best[0]:
                    best = (val, f"key_points.{kp}.{group}.{q}" + (".rss" if isinstance(v, list) else ""))
    for k, v in pd["insertion_3sigma"].items():
        if v is not None and v > best[0]:
            best = (v, f"insertion_3sigma.{k}")
    return best


def bootstrap_table(mc_stats, lc: dict, level: float = 0.99) -> dict:
    """For every entry: the MC bootstrap interval of the 3σ and whether LinCov lies inside it."""
    out = {}
    errs = mc_stats.sample_errors
    r2d = 1 / DEG
    for kp in KEY_POINTS:
        e = errs[kp]
        for group, prefix, keys in (("dispersion_3sigma", "d_", list(DISP_BLOCKS) + ["mass_kg"]),
                                    ("nav_error_3sigma", "e_", list(NAV_PAIRS))):
            for q in keys:
                X = e[prefix + q] * (r2d if q in ("attitude_deg", "angular_velocity_dps") else 1)
                ci = bootstrap_ci(X, level)
                lcv = np.atleast_1d(lc["key_points"][kp][group][q])[: ci.shape[0]]
                for c in range(ci.shape[0]):
                    comp = "xyz"[c] if ci.shape[0] == 3 else ""
                    out[f"{kp}.{group}.{q}{'.' + comp if comp else ''}"] = {
                        "ci": [float(ci[c, 0]), float(ci[c, 1])], "lincov": float(lcv[c]),
                        "inside": bool(ci[c, 0] <= lcv[c] <= ci[c, 1])}
    dev = mc_stats.insertion_deviations
    ci = bootstrap_ci(dev, level)
    for j, k in enumerate(INSERTION):
        v = lc["insertion_3sigma"][k]
        out[f"insertion_3sigma.{k}"] = {"ci": [float(ci[j, 0]), float(ci[j, 1])], "lincov": float(v),
                                        "inside": bool(ci[j, 0] <= v <= ci[j, 1])}
    return out


def write_tables(lc: dict, mc: dict, pd: dict, outdir: str | Path) -> list[Path]:
    """Markdown and CSV tables in the layout of the seed's Tables 7.3–7.7."""
    d = Path(outdir)
    d.mkdir(parents=True, exist_ok=True)
    md = [f"# LinCov vs Monte Carlo — case {lc['case']} (N = {mc['n_samples']}, seed {mc['seed']})", ""]
    rows = []
    states = [("position_m", "Inertial position, m", True), ("velocity_mps", "Inertial velocity, m/s", True),
              ("attitude_deg", "Body attitude, deg", True),
              ("angular_velocity_dps", "Body angular velocity, deg/s", False)]
    for q, title, has_nav in states:
        md += [f"## {title}", "",
               "| key point | | δx x | δx y | δx z | δx RSS |" + (" δe x | δe y | δe z | δe RSS |" if has_nav else ""),
               "|---|---|---|---|---|---|" + ("---|---|---|---|" if has_nav else "")]
        for kp in KEY_POINTS:
            for lab, src in (("MC", mc), ("LC", lc), ("% Diff.", None)):
                if src is None:
                    a = pd["key_points"][kp]["dispersion_3sigma"][q]
                    b = pd["key_points"][kp]["nav_error_3sigma"].get(q) if has_nav else []
                else:
                    a = src["key_points"][kp]["dispersion_3sigma"][q]
                    b = src["key_points"][kp]["nav_error_3sigma"].get(q) if has_nav else []
                vals = list(a) + (list(b) if has_nav else [])
                fmt = ["—" if v is None else f"{v:.6g}" for v in vals]
                md.append(f"| {kp} | {lab} | " + " | ".join(fmt) + " |")
                rows.append([q, kp, lab] + vals)
        md.append("")
    md += ["## Wet mass, kg", "", "| key point | MC | LC | % Diff. |", "|---|---|---|---|"]
    for kp in KEY_POINTS:
        a = mc["key_points"][kp]["dispersion_3sigma"]["mass_kg"]
        b = lc["key_points"][kp]["dispersion_3sigma"]["mass_kg"]
        p = pd["key_points"][kp]["dispersion_3sigma"]["mass_kg"]
        md.append(f"| {kp} | {a:.6g} | {b:.6g} | {'—' if p is None else f'{p:.4g}'} |")
        rows.append(["mass_kg", kp, "MC/LC/%", a, b, p])
    md += ["", "## Orbit insertion at MECO (3σ)", "", "| quantity | MC | LC | % Diff. |", "|---|---|---|---|"]
    for k in INSERTION:
        a, b, p = mc["insertion_3sigma"][k], lc["insertion_3sigma"][k], pd["insertion_3sigma"][k]
        md.append(f"| {k} | {a:.6g} | {b:.6g} | {'—' if p is None else f'{p:.4g}'} |")
        rows.append(["insertion", k, "MC/LC/%", a, b, p])
    mdp = d / f"compare_{lc['case']}.md"
    mdp.write_text("\n".join(md) + "\n")
    cp = d / f"compare_{lc['case']}.csv"
    with cp.open("w", newline="") as f:
        csv.writer(f).writerows([["quantity", "key_point", "row", "values..."]] + rows)
    return [mdp, cp]
