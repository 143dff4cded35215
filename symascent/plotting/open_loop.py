"""Figures of an open-loop nominal (``symascent nominal --case nesc_two_stage``): altitude, speed, dynamic
pressure, Mach, angle of attack and mass against time, one PNG each, with the flight's events marked.
Drawn on :class:`matplotlib.figure.Figure` with the Agg canvas (no pyplot, no window)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from symascent.plotting.nominal import save_figure

#: file stem -> (history key(s), y label, scale from SI)
PANELS = {
    "altitude": (("alt_m",), "altitude, km", 1e-3),
    "speed": (("speed_mps", "inertial_speed_mps"), "speed, km/s", 1e-3),
    "dynamic_pressure": (("qbar_pa",), "dynamic pressure, kPa", 1e-3),
    "mach": (("mach",), "Mach number", 1.0),
    "angle_of_attack": (("alpha_rad",), "angle of attack, deg", 180.0 / np.pi),
    "mass": (("m_kg",), "mass, t", 1e-3),
}
LABELS = {"speed_mps": "Earth-relative", "inertial_speed_mps": "inertial"}
EVENT_LABELS = {"stage1_burnout_s": "stage-1 burnout", "staging_s": "staging", "stage2_burnout_s": "stage-2 burnout"}


def open_loop_figures(history: dict, events: dict, outdir, title: str = "") -> list[Path]:
    """The six time-history figures of ``history`` (keys of :data:`PANELS`, ``t_s``) as PNG files in ``outdir``;
    ``events`` maps :data:`EVENT_LABELS` keys to times (vertical lines)."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    t = np.asarray(history["t_s"], float)
    paths = []
    for stem, (keys, ylabel, scale) in PANELS.items():
        fig = Figure(figsize=(7.5, 4.2))
        ax = fig.add_subplot(1, 1, 1)
        for k in keys:
            ax.plot(t, scale * np.asarray(history[k], float), lw=1.4, label=LABELS.get(k))
        for name, label in EVENT_LABELS.items():
            if name in events:
                ax.axvline(events[name], color="0.5", ls=":", lw=1.0)
                ax.annotate(label, (events[name], 1.0), xycoords=("data", "axes fraction"), rotation=90,
                            va="top", ha="right", fontsize=7, color="0.35")
        if len(keys) > 1:
            ax.legend(fontsize=8)
        ax.set_xlabel("time, s")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.set_title(f"{title}: {ylabel.split(',')[0]}" if title else ylabel.split(",")[0])
        fig.tight_layout()
        paths.append(save_figure(fig, outdir / f"open_loop_{stem}.png"))
    return paths
