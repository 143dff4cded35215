"""Figures of aided navigation (issue 12): the measurement times, the filter covariance P̂ against the true
navigation errors ±3σ (LinCov and Monte Carlo), and the measurement residuals with their predicted 3σ.

Every function takes arrays (prepared by :func:`symascent.closedloop.aiding.nominal_measurements`,
:func:`symascent.montecarlo.residuals.residual_histories`, :func:`symascent.montecarlo.statistics.
sigma_histories` and :func:`~symascent.montecarlo.statistics.nav_error_samples`), draws a
:class:`matplotlib.figure.Figure` on the Agg canvas (pyplot is never imported), saves it and returns the path.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from symascent.plotting.nominal import save_figure

_RAD2DEG = 180.0 / np.pi
_ARCSEC = 180.0 / np.pi * 3600.0
SENSOR_LABELS = {"star_tracker": "star tracker", "beacon": "pad beacon", "altimeter": "laser altimeter"}
#: residual components: sensor → (labels, SI → plot scale, unit)
RESIDUALS = {"star_tracker": (("x", "y", "z (boresight)"), _ARCSEC, "arcsec"),
             "beacon": (("range", "range rate"), (1.0, 1e3), ("m", "mm/s")),
             "altimeter": (("height",), 1.0, "m")}
#: navigation errors: key → (title, SI → plot scale, unit)
NAV = (("r", "position", 1.0, "m"), ("v", "velocity", 1.0, "m/s"), ("theta", "attitude", _RAD2DEG, "deg"))


def _title(what: str, case: str | None) -> str:
    return what + (f" – {case}" if case else "")


def measurement_times_figure(schedule: dict, outdir, case: str | None = None, residuals: dict | None = None) -> Path:
    """Each sensor's measurement times on the nominal (used; not delivered by the sensor; kept out by the
    filter's use condition) and, with ``residuals`` (a Monte Carlo), the fraction of samples whose fix was
    accepted (every component within the gate) at each time."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    names = list(schedule)
    fig = Figure(figsize=(10, 1.2 + 1.6 * len(names)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
    for ax, name in zip(axes, names):
        s = schedule[name]
        t, dl, us = s["t"], s["delivered"], s["used"]
        ax.vlines(t[dl], 0.55, 1.0, color="tab:green", lw=0.6, label="nominal: used")
        ax.vlines(t[us & ~dl], 0.55, 1.0, color="tab:red", lw=0.6, label="nominal: not delivered (sensor)")
        ax.vlines(t[~us], 0.55, 1.0, color="0.6", lw=0.6, label="nominal: kept out (use condition)")
        ax.set_ylim(0, 1.05)
        ax.set_yticks([])
        if residuals is not None and name in residuals:
            r = residuals[name]
            ax2 = ax.twinx()
            ax2.plot(r["t"], r["accepted"].mean(axis=1), color="tab:blue", lw=1.0,
                     label=f"MC: fraction accepted ({r['accepted'].shape[1]} samples)")
            ax2.set_ylim(0, 1.05 / 0.5)
            ax2.set_yticks([0, 0.5, 1.0])
            ax2.set_ylabel("accepted")
            ax2.legend(loc="lower right", fontsize=7)
        ax.set_ylabel(SENSOR_LABELS.get(name, name))
        ax.legend(loc="lower left", fontsize=7, ncol=3)
        ax.grid(alpha=0.3, axis="x")
    axes[-1].set_xlabel("time since lift-off, s")
    fig.suptitle(_title("Measurement times", case))
    return save_figure(fig, outdir / "aided_measurement_times.png")


def navigation_consistency_figure(t_lc, sigma_nav: dict, sigma_filter: dict, outdir, case: str | None = None,
                                  mc: dict | None = None, samples: tuple | None = None) -> Path:
    """P̂ against the true navigation errors ±3σ: per axis of position, velocity and attitude, LinCov's true
    navigation-error 3σ, the filter's P̂ 3σ, and optionally a Monte Carlo's sample 3σ (``mc``: {"t",
    "sigma_nav"}, 1σ SI) and some samples' errors (``samples``: (t, {"r", "v", "theta"} → (n, H, 3)))."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(13, 9), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 3, sharex=True)
    for row, (key, what, scale, unit) in enumerate(NAV):
        for c in range(3):
            ax = axes[row, c]
            if samples is not None:
                ts, E = samples
                for e in E[key][:, :, c]:
                    ax.plot(ts, e * scale, color="0.75", lw=0.4)
            lc = 3 * np.asarray(sigma_nav[key])[:, c] * scale
            ax.plot(t_lc, lc, color="tab:blue", lw=1.3, label="LC true ±3σ")
            ax.plot(t_lc, -lc, color="tab:blue", lw=1.3)
            fi = 3 * np.asarray(sigma_filter[key])[:, c] * scale
            ax.plot(t_lc, fi, color="k", lw=1.0, ls="--", label="filter P̂ ±3σ")
            ax.plot(t_lc, -fi, color="k", lw=1.0, ls="--")
            curves = [lc, fi]
            if mc is not None:
                m = 3 * np.asarray(mc["sigma_nav"][key])[:, c] * scale
                ax.plot(mc["t"], m, color="tab:red", lw=1.0, label="MC true ±3σ")
                ax.plot(mc["t"], -m, color="tab:red", lw=1.0)
                curves.append(m)
            ax.set_ylabel(f"{what} {'xyz'[c]} ({unit})")
            ax.grid(alpha=0.3)
            lim = max(np.nanpercentile(np.abs(x), 90) for x in curves)   # the first seconds' prior may be clipped
            if np.isfinite(lim) and lim > 0:
                ax.set_ylim(-2 * lim, 2 * lim)
    axes[0, 0].legend(loc="upper right", fontsize=7)
    for c in range(3):
        axes[-1, c].set_xlabel("time since lift-off, s")
    fig.suptitle(_title("Filter covariance P̂ against the true navigation errors ±3σ (inertial axes)", case))
    return save_figure(fig, outdir / "aided_navigation_consistency.png")


def residuals_figure(schedule: dict, outdir, case: str | None = None, residuals: dict | None = None,
                     gate_sigma: float = 3.0) -> Path:
    """Each sensor's residuals with their predicted 3σ: LinCov's √(H P̂⁻ Hᵀ + R) on the nominal and, with
    ``residuals`` (a Monte Carlo), the samples' residuals of the fixes their filter used, with the gate's
    ±n σ (the σ each sample's gate used: its median over the samples)."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    rows = [(name, i) for name in schedule for i in range(len(RESIDUALS[name][0]))]
    fig = Figure(figsize=(10, 1.0 + 2.2 * len(rows)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(rows), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (name, i) in zip(axes, rows):
        labels, scale, unit = RESIDUALS[name]
        sc = scale[i] if isinstance(scale, tuple) else scale
        un = unit[i] if isinstance(unit, tuple) else unit
        s = schedule[name]
        m = s["delivered"]
        lim = np.where(m, 3 * s["sigma"][:, i] * sc, np.nan)         # gaps where the nominal has no fix
        ax.plot(s["t"], lim, color="tab:blue", lw=1.2, label="LC predicted ±3σ (nominal)")
        ax.plot(s["t"], -lim, color="tab:blue", lw=1.2)
        if m.any():                 # the scale of the fixes after the first ones (the prior's may be clipped)
            ax.set_ylim(-3 * np.median(lim[m]), 3 * np.median(lim[m]))
        if residuals is not None and name in residuals:
            r = residuals[name]
            use = r["valid"] & r["used"]
            tt = np.repeat(r["t"][:, None], use.shape[1], axis=1)
            rr = r["r"][:, :, i] * sc
            forced = r["forced"][:, :, i] if "forced" in r else np.zeros_like(use)   # the gate-recovery rule
            ok = use & ((np.abs(r["r"][:, :, i]) <= gate_sigma * r["sigma"][:, :, i]) | forced)
            ax.plot(tt[ok], rr[ok], ".", ms=1.5, color="0.45", label="MC residuals (used)")
            ax.plot(tt[use & ~ok], rr[use & ~ok], "x", ms=3, color="tab:red", label="MC residuals (gated out)")
            keep = np.any(use, axis=1)
            if np.any(keep):
                g = np.where(use[keep], gate_sigma * r["sigma"][keep][:, :, i] * sc, np.nan)
                med = np.nanmedian(g, axis=1)
                ax.plot(r["t"][keep], med, color="tab:red", lw=0.9, ls="--", label=f"MC gate ±{gate_sigma:g}σ")
                ax.plot(r["t"][keep], -med, color="tab:red", lw=0.9, ls="--")
        ax.set_ylabel(f"{SENSOR_LABELS.get(name, name)}\n{labels[i]} ({un})")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=2)
    axes[-1].set_xlabel("time since lift-off, s")
    fig.suptitle(_title("Measurement residuals and their predicted 3σ", case))
    return save_figure(fig, outdir / "aided_residuals.png")


def aided_figures(schedule: dict, t_lc, sigma_nav: dict, sigma_filter: dict, outdir, case: str | None = None,
                  mc: dict | None = None, samples: tuple | None = None, residuals: dict | None = None,
                  gate_sigma: float = 3.0) -> list[Path]:
    """The three figures of an aided case (LinCov alone, or with a Monte Carlo's ``mc``, ``samples`` and
    ``residuals``)."""
    return [measurement_times_figure(schedule, outdir, case, residuals),
            navigation_consistency_figure(t_lc, sigma_nav, sigma_filter, outdir, case, mc, samples),
            residuals_figure(schedule, outdir, case, residuals, gate_sigma)]
