"""Figures of the error budget: stacked variance-fraction bars."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from symascent.lincov.budget import Budget


def stacked_bars(bt: Budget, outdir) -> list[Path]:
    """One stacked bar per output quantity (variance fractions by group), insertion entries and the
    key-point RSS values on separate figures."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    d = Path(outdir)
    d.mkdir(parents=True, exist_ok=True)
    groups, names = bt.groups, bt.names
    V = bt.V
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
        ax.set_title(f"Error budget ({bt.case}): {stem.replace('_', ' ')}")
        ax.legend(fontsize=6, ncol=2, bbox_to_anchor=(1.01, 1), loc="upper left")
        fig.tight_layout()
        p = d / f"budget_{bt.case}_{stem}.png"
        fig.savefig(p, dpi=110)
        fig.clear()
        paths.append(p)
    return paths
