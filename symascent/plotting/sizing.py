"""Sizing figures: cost against one 3σ requirement along the Pareto front and the grades along it
(a Figure saved to a PNG; no pyplot)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def pareto_figure(front: dict, path, mark: tuple[float, float] | None = None, baseline: float | None = None,
                  unit: str = ""):
    """Cost versus limit (top) and the grades along the front (bottom) of
    :func:`symascent.design.sizing.pareto_front`, saved to ``path``; Agg canvas, no pyplot."""
    L = np.array(front["limits"])
    c = np.array(front["cost"], float)
    G = np.array(front["grades"], float)
    fig = Figure(figsize=(7.5, 7.5))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(L, c, "o-", color="tab:blue", ms=3, label="minimum cost (Pareto front)")
    best = front["best_achievable"]
    left = best - 0.06 * (np.nanmax(L) - best)
    for ax in (ax1, ax2):
        ax.axvspan(left, best, color="0.85", label="unreachable (all items at g_min)" if ax is ax1 else None)
        ax.set_xlim(left, np.nanmax(L) + 0.02 * (np.nanmax(L) - best))
        if baseline is not None:
            ax.axvline(baseline, color="0.4", ls=":", label="baseline hardware 3σ" if ax is ax1 else None)
    if mark is not None:
        ax1.plot([mark[0]], [mark[1]], "*", color="tab:red", ms=12, label="study requirement")
    ax1.set_ylabel(f"total cost [{front['units']}]")
    ax1.set_title(f"Cost vs 3σ requirement on {front['name']}")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    for i, it in enumerate(front["items"]):
        ax2.semilogy(L, G[:, i], "-", label=it)
    ax2.axhline(1.0, color="k", lw=0.6)
    ax2.set_ylabel("grade g (1 = baseline)")
    ax2.set_xlabel(f"3σ limit on {front['name']}" + (f" [{unit}]" if unit else ""))
    ax2.grid(alpha=0.3, which="both")
    ax2.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
