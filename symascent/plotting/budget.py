"""Figures of the error budget: stacked variance-fraction bars."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from symascent.lincov.budget import Budget


def distinct_styles(n: int) -> list[tuple]:
    """(colour, hatch) of n groups, all distinct: the ten tab20 dark hues, then their light tones hatched,
    then Dark2 cross-hatched, and so on."""
    from matplotlib import colormaps
    t20 = colormaps["tab20"].colors
    d2 = colormaps["Dark2"].colors
    cycle = [(t20[2 * i], "") for i in range(10)] + [(t20[2 * i + 1], "//") for i in range(10)] + \
            [(c, "xx") for c in d2] + [(t20[2 * i], "..") for i in range(10)]
    return [cycle[i % len(cycle)] for i in range(n)]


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
    styles = distinct_styles(len(groups))
    paths = []
    for stem, sel in (("insertion", [i for i, n in enumerate(names) if n.startswith("insertion")]),
                      ("key_points", [i for i, n in enumerate(names) if n.startswith("key_points")])):
        fig = Figure(figsize=(max(8, 0.35 * len(sel) + 4), 6))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(111)
        bottom = np.zeros(len(sel))
        for k, g in enumerate(groups):
            ax.bar(range(len(sel)), 100 * frac[sel, k], bottom=bottom, color=styles[k][0],
                   hatch=styles[k][1], label=g, edgecolor="white", linewidth=0.3)
            bottom += 100 * frac[sel, k]
        ax.set_xticks(range(len(sel)))
        ax.set_xticklabels([names[i].replace("insertion_3sigma.", "").replace("key_points.", "")
                            .replace("dispersion_3sigma.", "δx ").replace("nav_error_3sigma.", "δe ")
                            for i in sel], rotation=75, ha="right", fontsize=7)
        ax.set_ylabel("share of 3σ² (variance), %")
        ax.set_title(f"Error budget ({bt.case}): {stem.replace('_', ' ')}")
        ax.set_xlim(-0.6, len(sel) - 0.4)
        ax.set_ylim(0, 100)
        h, lab = ax.get_legend_handles_labels()        # top of the stack first, one column beside the bars
        ax.legend(h[::-1], lab[::-1], fontsize=7, ncol=1 if len(groups) <= 24 else 2, bbox_to_anchor=(1.01, 1),
                  loc="upper left", borderaxespad=0.0, title="source group", title_fontsize=7)
        fig.tight_layout()
        p = d / f"budget_{bt.case}_{stem}.png"
        fig.savefig(p, dpi=110, bbox_inches="tight")      # the legend outside the axes is kept whole
        fig.clear()
        paths.append(p)
    return paths
