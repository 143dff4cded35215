"""Exact error budgets (issue: error budgets and sizing): the variance contribution of every
independent error source to every insertion 3σ and to the RSS values at the key points.

LinCov is linear in the initial covariance S0 and the noise covariance Q, so the variance of any
output y = r δz at a probe point splits exactly into per-source terms.  One adjoint sweep backward
through the same op-by-op linear maps that LinCov propagated (A of each step, the PEG-call maps, the
fine-count shaping) gives, for all outputs at once,

    var(y) = Σ_sources (λ₀ G0)_s² S0_s + Σ_steps Σ_channels (λ_{k+1} B_k)_c² Q_c ,

with λ the adjoint row of the output.  Contributions are grouped as in Tables 7.1–7.2.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from symascent.closedloop.assembly import ClosedLoop, NOISE, SOURCES, STATE
from symascent.config.units import DEG
from symascent.truth.errors import error_states, white_noises
from symascent.lincov import propagate as lincov

R2D2 = (1 / DEG) ** 2


def source_groups(sc) -> list[str]:
    """Budget group of every initial source (SOURCES order)."""
    g = [""] * SOURCES.n
    named = {"dr_ned": "initial.position", "er_ned": "knowledge.position", "dth_b": "initial.attitude",
             "eth_b": "knowledge.attitude", "dm": "initial.mass"}
    for b, name in named.items():
        for i in range(SOURCES.slice(b).start, SOURCES.slice(b).stop):
            g[i] = name
    for es in error_states(sc):
        for i in range(SOURCES.slice("p_" + es.name).start, SOURCES.slice("p_" + es.name).stop):
            g[i] = es.group
    return g


def noise_groups(sc) -> list[str]:
    g = [""] * NOISE.n
    for wn in white_noises(sc):
        for i in range(NOISE.slice(wn.name).start, NOISE.slice(wn.name).stop):
            g[i] = wn.group
    for es in error_states(sc):
        for i in range(NOISE.slice("xi_" + es.name).start, NOISE.slice("xi_" + es.name).stop):
            g[i] = es.group
    return g


def _outputs(res) -> tuple[list[str], list[tuple[int, np.ndarray, float]]]:
    """Named outputs as (probe state index, row, unit factor); RSS outputs are sums of rows."""
    L = res.linear
    na = len(L["act"])
    di = L["disp_idx"]
    E = L["E"]
    rows, names = [], []

    def unit_row(sl, k):
        r = np.zeros(na)
        r[sl.start + k] = 1.0
        return r

    def add(name, idx, rlist, f):
        names.append(name)
        rows.append((idx, np.array(rlist), f))

    j, brow = L["burn_row"]
    add("insertion_3sigma.burn_time_s", j, [brow], 1.0)
    H = L["H_meco"]
    end = L["probes"]["t_meco"]
    for i, q in enumerate(("altitude_m", "speed_mps", "fpa_deg", "inclination_deg", "raan_deg")):
        add(f"insertion_3sigma.{q}", end, [H[i]], 1.0)
    add("insertion_3sigma.propellant_kg", end, [unit_row(di["m"], 0)], 1.0)
    for kp in lincov.KEY_POINTS:
        idx = L["probes"][kp]
        for q, b in (("position_m", "r_i"), ("velocity_mps", "v_i"), ("attitude_deg", "q_ib"),
                     ("angular_velocity_dps", "omega_b")):
            f = R2D2 if b in ("q_ib", "omega_b") else 1.0
            add(f"key_points.{kp}.dispersion_3sigma.{q}.rss", idx, [unit_row(di[b], k) for k in range(3)], f)
        add(f"key_points.{kp}.dispersion_3sigma.mass_kg", idx, [unit_row(di["m"], 0)], 1.0)
        for n, q in enumerate(("position_m", "velocity_mps", "attitude_deg")):
            f = R2D2 if q == "attitude_deg" else 1.0
            add(f"key_points.{kp}.nav_error_3sigma.{q}.rss", idx, [E[3 * n + k] for k in range(3)], f)
    return names, rows


def variance_contributions(cl: ClosedLoop, res=None):
    """(output names, group names, V[output, group]) of exact variance contributions (SI/deg units of
    the output, variances of the 1σ; 3σ² = 9 V)."""
    sc = cl.scenario
    res = res or lincov.run(cl, keep_maps=True)
    L = res.linear
    names, outs = _outputs(res)
    # stack all output rows into one adjoint matrix, remembering which rows belong to which output
    allrows, owner, inject = [], [], {}
    for o, (idx, R, f) in enumerate(outs):
        for r in R:
            inject.setdefault(idx, []).append((len(allrows), r * np.sqrt(f)))
            allrows.append(r)
            owner.append(o)
    m = len(allrows)
    na = len(L["act"])
    Lam = np.zeros((m, na))
    nwc = np.zeros((m, NOISE.n))
    maps = L["maps"]
    Q = L["Q"]
    for j in range(len(maps), -1, -1):
        for row, r in inject.get(j, []):          # outputs defined on the state with index j
            Lam[row] += r
        if j == 0:
            break
        M, B = maps[j - 1]
        if B is not None:
            nwc += (Lam @ B) ** 2 * Q
        Lam = Lam @ M
    src = (Lam @ L["G0"]) ** 2 * L["S0"]
    groups = sorted(set(source_groups(sc)) | set(noise_groups(sc)))
    gi = {g: i for i, g in enumerate(groups)}
    Vrow = np.zeros((m, len(groups)))
    for c, g in enumerate(source_groups(sc)):
        Vrow[:, gi[g]] += src[:, c]
    for c, g in enumerate(noise_groups(sc)):
        Vrow[:, gi[g]] += nwc[:, c]
    V = np.zeros((len(names), len(groups)))
    for row, o in enumerate(owner):
        V[o] += Vrow[row]
    return names, groups, V, res


def budget_table(cl: ClosedLoop, res=None) -> dict:
    names, groups, V, res = variance_contributions(cl, res)
    tot = V.sum(axis=1)
    table = {}
    for i, n in enumerate(names):
        table[n] = {"total_3sigma": float(3 * np.sqrt(tot[i])),
                    "contributions_3sigma": {g: float(3 * np.sqrt(max(V[i, k], 0))) for k, g in enumerate(groups)},
                    "variance_fraction": {g: float(V[i, k] / tot[i]) if tot[i] > 0 else 0.0 for k, g in enumerate(groups)}}
    return {"case": cl.scenario.meta.name, "groups": groups, "outputs": table, "_V": V, "_names": names, "_res": res}


def write(bt: dict, outdir) -> list[Path]:
    d = Path(outdir)
    d.mkdir(parents=True, exist_ok=True)
    groups, names = bt["groups"], bt["_names"]
    js = d / f"budget_{bt['case']}.json"
    js.write_text(json.dumps({"case": bt["case"], "groups": groups, "outputs": bt["outputs"]}, indent=1))
    cp = d / f"budget_{bt['case']}.csv"
    with cp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["output", "total_3sigma"] + groups)
        for n in names:
            o = bt["outputs"][n]
            w.writerow([n, o["total_3sigma"]] + [o["contributions_3sigma"][g] for g in groups])
    md = d / f"budget_{bt['case']}.md"
    lines = [f"# Error budget — {bt['case']}", "", "Variance fractions (%) of each output's 3σ² by source group.", "",
             "| output | 3σ | " + " | ".join(groups) + " |", "|---|---|" + "---|" * len(groups)]
    for n in names:
        o = bt["outputs"][n]
        lines.append(f"| {n} | {o['total_3sigma']:.4g} | " +
                     " | ".join(f"{100 * o['variance_fraction'][g]:.1f}" for g in groups) + " |")
    md.write_text("\n".join(lines) + "\n")
    return [js, cp, md]


def stacked_bars(bt: dict, outdir) -> list[Path]:
    """One stacked bar per output quantity (variance fractions by group), insertion entries and the
    key-point RSS values on separate figures."""
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    d = Path(outdir)
    d.mkdir(parents=True, exist_ok=True)
    groups, names = bt["groups"], bt["_names"]
    V = bt["_V"]
    frac = V / np.maximum(V.sum(axis=1, keepdims=True), 1e-300)
    colors = [f"C{i % 10}" for i in range(len(groups))]
    hatches = ["", "//", "..", "xx"]
    paths = []
    for stem, sel in (("insertion", [i for i, n in enumerate(names) if n.startswith("insertion")]),
                      ("key_points", [i for i, n in enumerate(names) if n.startswith("key_points")])):
        fig = Figure(figsize=(max(8, 0.35 * len(sel) + 4), 6))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(111)
        bottom = np.zeros(len(sel))
        for k, g in enumerate(groups):
            ax.bar(range(len(sel)), 100 * frac[sel, k], bottom=bottom, color=colors[k],
                   hatch=hatches[(k // 10) % 4], label=g, edgecolor="white", linewidth=0.3)
            bottom += 100 * frac[sel, k]
        ax.set_xticks(range(len(sel)))
        ax.set_xticklabels([names[i].replace("insertion_3sigma.", "").replace("key_points.", "")
                            .replace("dispersion_3sigma.", "δx ").replace("nav_error_3sigma.", "δe ")
                            for i in sel], rotation=75, ha="right", fontsize=7)
        ax.set_ylabel("share of 3σ² (variance), %")
        ax.set_title(f"Error budget ({bt['case']}): {stem.replace('_', ' ')}")
        ax.legend(fontsize=6, ncol=2, bbox_to_anchor=(1.01, 1), loc="upper left")
        fig.tight_layout()
        p = d / f"budget_{bt['case']}_{stem}.png"
        fig.savefig(p, dpi=110)
        fig.clear()
        paths.append(p)
    return paths


def cmd_budget(args, sc) -> dict:
    import time
    t0 = time.perf_counter()
    cl = ClosedLoop(sc)
    bt = budget_table(cl)
    out = {"case": sc.meta.name, "wall_s": time.perf_counter() - t0, "groups": bt["groups"], "outputs": bt["outputs"]}
    if args.out:
        write(bt, args.out)
        if not args.no_plots:
            stacked_bars(bt, Path(args.out) / "figures")
    if not args.json and not args.quiet:
        print(f"case {sc.meta.name}: error budget in {out['wall_s']:.1f} s")
        for n in bt["_names"]:
            if n.startswith("insertion"):
                o = bt["outputs"][n]
                top = sorted(o["variance_fraction"].items(), key=lambda kv: -kv[1])[:3]
                print(f"  {n:34s} 3σ {o['total_3sigma']:.4g}: " +
                      ", ".join(f"{g} {100 * f:.0f} %" for g, f in top))
    return out
