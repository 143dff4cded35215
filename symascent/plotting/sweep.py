"""Figures of a sweep: every insertion 3σ, every key-point RSS 3σ and the budget's top source groups against
each swept value (one curve per combination of the other axes' values)."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from symascent.analysis.sweep import INSERTION_KEYS, KP_ENTRIES, SweepResult, flat_rss, kp_name
from symascent.closedloop.outputs import KEY_POINTS

LINESTYLES = ("-", "--", ":", "-.")


def _figure(n_panels: int, ncols: int = 4):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    nrows = -(-n_panels // ncols)
    fig = Figure(figsize=(3.6 * ncols, 2.9 * nrows + 0.6))
    FigureCanvasAgg(fig)
    axs = [fig.add_subplot(nrows, ncols, i + 1) for i in range(n_panels)]
    return fig, axs


def curves(res: SweepResult, j: int) -> tuple[np.ndarray, list[str], list[tuple[str, list[int]]]]:
    """x positions of axis j's values, their tick labels, and per combination of the other axes' values
    (label, point indices in axis-j order)."""
    key, vals = res.axes[j]
    numeric = res.numeric_axes()[j]
    x = np.array([float(v) for v in vals]) if numeric else np.arange(len(vals), dtype=float)
    others = [k for i, (k, _) in enumerate(res.axes) if i != j]
    groups: dict[tuple, list] = {}
    for p in res.points:
        groups.setdefault(tuple(repr(p["values"][k]) for k in others), []).append(p)
    out = []
    for combo, ps in groups.items():
        ps.sort(key=lambda p: vals.index(p["values"][key]))
        label = ", ".join(f"{k.rsplit('.', 1)[-1]}={c}" for k, c in zip(others, combo)) or None
        out.append((label, [p["index"] for p in ps]))
    return x, [str(v) for v in vals], out


def _xaxis(ax, res, j, x, labels):
    if not res.numeric_axes()[j]:
        ax.set_xticks(x)
        ax.set_xticklabels(labels, fontsize=7, rotation=30)
    ax.tick_params(which="both", labelsize=7)


def _safe(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", key)


def sweep_figures(res: SweepResult, outdir, top: int = 3) -> list[Path]:
    """Per swept axis with two or more values: ``sweep_insertion_<key>.png`` (LinCov, and MC markers with -n),
    ``sweep_key_points_<key>.png`` (one panel per RSS quantity, one colour per key point) and
    ``sweep_budget_<key>.png`` (variance share of the groups that are among the top ``top`` anywhere).  Failed
    points are gaps in the curves; with every point failed there is no figure."""
    if len(res.failed) == len(res.points):        # nothing to plot
        return []
    d = Path(outdir)
    d.mkdir(parents=True, exist_ok=True)
    ins = res.insertion_matrix()
    mc = res.insertion_matrix("montecarlo") if res.n_mc else None
    rss = [flat_rss(p["key_points"]) for p in res.points]
    kps = list(KEY_POINTS)
    paths = []
    for j, (key, vals) in enumerate(res.axes):
        if len(vals) < 2:
            continue
        x, labels, cs = curves(res, j)
        colours = [f"C{i % 10}" for i in range(len(cs))]

        fig, axs = _figure(len(INSERTION_KEYS))
        for q, ax in enumerate(axs):
            for (lab, idx), c in zip(cs, colours):
                ax.plot(x, ins[idx, q], "o-", color=c, ms=3, label=(lab or "LinCov") if q == 0 else None)
                if mc is not None:
                    ax.plot(x, mc[idx, q], "x--", color=c, ms=5, lw=0.8,
                            label=f"MC N={res.n_mc}" + (f" {lab}" if lab else "") if q == 0 else None)
            ax.set_title(f"insertion 3σ {INSERTION_KEYS[q]}", fontsize=8)
            ax.set_xlabel(key, fontsize=7)
            _xaxis(ax, res, j, x, labels)
        if axs[0].get_legend_handles_labels()[0]:
            axs[0].legend(fontsize=6)
        fig.suptitle(f"Sweep ({res.case}): insertion 3σ against {key}", fontsize=10)
        fig.tight_layout()
        paths.append(_save(fig, d / f"sweep_insertion_{_safe(key)}.png"))

        fig, axs = _figure(len(KP_ENTRIES))
        for q, (g, name) in enumerate(KP_ENTRIES):
            ax = axs[q]
            for k, kp in enumerate(kps):
                for n, (lab, idx) in enumerate(cs):
                    y = [rss[i][kp_name(kp, g, name)] for i in idx]
                    ax.plot(x, y, marker="o", ms=2.5, color=f"C{k}", ls=LINESTYLES[n % len(LINESTYLES)],
                            label=(kp + (f" ({lab})" if lab else "")) if q == 0 and (n == 0 or k == 0) else None)
            what = "dispersion" if g.startswith("disp") else "nav error"
            ax.set_title(f"{what} {name}" + (" (3σ)" if name == "mass_kg" else " RSS 3σ"), fontsize=8)
            ax.set_xlabel(key, fontsize=7)
            ax.set_yscale("log")
            _xaxis(ax, res, j, x, labels)
        if axs[0].get_legend_handles_labels()[0]:
            axs[0].legend(fontsize=5)
        fig.suptitle(f"Sweep ({res.case}): key-point RSS 3σ against {key}", fontsize=10)
        fig.tight_layout()
        paths.append(_save(fig, d / f"sweep_key_points_{_safe(key)}.png"))

        groups = list(dict.fromkeys(c["group"] for p in res.points if p["top_contributors"] for k in INSERTION_KEYS
                                    for c in p["top_contributors"][f"insertion_3sigma.{k}"][:top]))
        fig, axs = _figure(len(INSERTION_KEYS))
        for q, ax in enumerate(axs):
            for m, grp in enumerate(groups):
                for n, (lab, idx) in enumerate(cs):
                    y = [100 * _share(res.points[i], f"insertion_3sigma.{INSERTION_KEYS[q]}", grp) for i in idx]
                    ax.plot(x, y, marker="o", ms=2.5, color=f"C{m % 10}", ls=LINESTYLES[n % len(LINESTYLES)],
                            label=(grp + (f" ({lab})" if lab else "")) if q == 0 and (n == 0 or m == 0) else None)
            ax.set_title(f"budget of {INSERTION_KEYS[q]}", fontsize=8)
            ax.set_xlabel(key, fontsize=7)
            ax.set_ylabel("share of 3σ², %", fontsize=7)
            ax.set_ylim(0, 100)
            _xaxis(ax, res, j, x, labels)
        if axs[0].get_legend_handles_labels()[0]:
            axs[0].legend(fontsize=5)
        fig.suptitle(f"Sweep ({res.case}): top error sources against {key} (blank: not in that point's top {top})",
                     fontsize=10)
        fig.tight_layout()
        paths.append(_save(fig, d / f"sweep_budget_{_safe(key)}.png"))
    return paths


def _share(p: dict, output: str, group: str) -> float:
    """The variance share of ``group`` in ``output`` at point p (NaN when not among its top contributors, or
    the point failed)."""
    for c in (p["top_contributors"] or {}).get(output, []):
        if c["group"] == group:
            return c["variance_fraction"]
    return float("nan")


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=100)
    fig.clear()
    return path
