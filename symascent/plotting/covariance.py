"""Figures of the linear covariance analysis (seed Figures 7.5–7.14 and 7.35–7.39).

:func:`lincov_figures` draws the ±3σ time histories of one :class:`~symascent.lincov.LinCovResult`:
true state dispersions and true navigation state errors of position, velocity, attitude and angular
velocity (x, y, z and RSS rows), the wet-mass dispersion and the output quantities, with the onboard
filter covariance P̂ dashed on the navigation-error figures and, optionally, a Monte Carlo (or any
other run with the same structure) overlaid in another colour.  :func:`case_comparison_figures`
draws the RSS 3σ of several cases on one log-scale figure per vehicle state.

Style follows :mod:`symascent.plots`: :class:`matplotlib.figure.Figure` on the Agg canvas (pyplot is
never imported), a time axis split into the first 16 s and the rest of the burn, and a bar marking
the guidance modes.  As in the seed (§7.2), the x, y and z rows of a state share one vertical scale,
and the navigation-error figure of a state uses the scales of its dispersion figure.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from symascent.closedloop.outputs import OUTPUTS
from symascent.plotting.nominal import MODE_COLORS, T_SPLIT_S, mode_bar, mode_legend, mode_spans, save_figure

_RAD2DEG = 180.0 / np.pi
LC_COLOR = "tab:blue"
OVERLAY_COLOR = "tab:red"
FILTER_COLOR = "k"
CASE_COLORS = {"baseline": "tab:blue", "high_cost": "tab:green", "low_cost": "tab:red"}
_CYCLE = ("tab:blue", "tab:green", "tab:red", "tab:purple", "tab:orange", "tab:brown", "tab:olive", "tab:cyan")
ZOOM_S = 16.0

#: vehicle states: (file stem, title, dispersion key, navigation key or None, SI → plot scale, unit, symbol)
STATES = (
    ("position", "Inertial position", "r_i", "r", 1.0, "m", "r"),
    ("velocity", "Inertial velocity", "v_i", "v", 1.0, "m/s", "v"),
    ("attitude", "Body attitude", "q_ib", "theta", _RAD2DEG, "deg", "\\theta"),
    ("angular_velocity", "Body angular velocity", "omega_b", None, _RAD2DEG, "deg/s", "\\omega"),
    ("mass", "Wet mass", "m", None, 1.0, "kg", "m"),
)
#: output quantities: OUTPUTS name → (axis label, unit)
OUTPUT_LABELS = {
    "altitude_m": ("altitude", "m"),
    "speed_mps": ("inertial speed", "m/s"),
    "fpa_deg": ("inertial FPA", "deg"),
    "inclination_deg": ("inclination", "deg"),
    "raan_deg": ("RAAN", "deg"),
    "rel_speed_mps": ("relative speed", "m/s"),
    "rel_fpa_deg": ("relative FPA", "deg"),
}


# ------------------------------------------------------------------------------------------------
# data

def _three_sigma(sig, scale: float) -> np.ndarray | None:
    """(K, k) 1σ SI → (K, k+1) 3σ in plot units: the components and (k > 1) their RSS."""
    if sig is None:
        return None
    s = 3.0 * scale * np.asarray(sig, float)
    if s.ndim == 1:
        s = s[:, None]
    if s.shape[1] == 1:
        return s
    return np.column_stack([s, np.sqrt(np.sum(s ** 2, axis=1))])


def _get(d, key):
    """d[key] if d is a dict holding it (missing blocks, e.g. an empty filter history, give None)."""
    if not isinstance(d, dict):
        return None
    v = d.get(key)
    return None if v is None or np.size(v) == 0 else v


# ------------------------------------------------------------------------------------------------
# drawing

class _Curve:
    """One time history; ``sym`` draws it as a ±y pair of lines of one colour."""

    def __init__(self, t, y, label, sym=True, **kw):
        self.t = np.asarray(t, float)
        self.y = np.asarray(y, float)
        self.label, self.sym, self.kw = label, sym, kw
        if len(self.t) != len(self.y):
            raise ValueError(f"curve {label!r}: {len(self.t)} times but {len(self.y)} values")

    def peak(self, a: float, b: float, positive: bool = False) -> tuple[float, float]:
        """(smallest positive |y|, largest |y|) over a ≤ t ≤ b (NaN/inf ignored)."""
        sel = (self.t >= a - 1e-9) & (self.t <= b + 1e-9)
        v = np.abs(self.y[sel])
        v = v[np.isfinite(v)]
        if positive:
            v = v[v > 0]
        if v.size == 0:
            return np.inf, 0.0
        return float(v.min()), float(v.max())


def _windows(t_end: float, zoom: bool) -> tuple[tuple[float, float], tuple[float, float]]:
    if zoom:
        return (0.0, min(ZOOM_S, t_end)), (max(t_end - ZOOM_S, 0.0), t_end)
    return (0.0, T_SPLIT_S), (T_SPLIT_S, t_end)


def _row_peaks(curves, windows, log=False):
    """Per window (min positive, max) of |y| over the row's curves."""
    out = []
    for a, b in windows:
        lo, hi = np.inf, 0.0
        for c in curves:
            c_lo, c_hi = c.peak(a, b, positive=log)
            lo, hi = min(lo, c_lo), max(hi, c_hi)
        out.append((lo, hi))
    return out


def _sym_ylim(hi: float) -> tuple[float, float]:
    hi = hi if np.isfinite(hi) and hi > 0 else 1.0
    return -1.08 * hi, 1.08 * hi


def _log_ylim(lo: float, hi: float) -> tuple[float, float]:
    if not (np.isfinite(hi) and hi > 0):
        return 1e-3, 1.0
    lo = lo if np.isfinite(lo) and 0 < lo <= hi else hi * 1e-3
    return lo / 1.6, hi * 1.6


def _split_figure(rows, spans, windows, suptitle: str, *, log: bool = False,
                  width_ratios=(1.0, 2.6), legend_handles=None) -> Figure:
    """Two-column (time windows) figure with a mode bar.

    rows: list of (ylabel, curves, ylims) where ylims is None (scale from the data) or one
    (lo, hi) per window."""
    nr = len(rows)
    fig = Figure(figsize=(11.0, max(4.8, 1.3 + 2.1 * nr)), layout="constrained")
    gs = fig.add_gridspec(nr + 1, 2, width_ratios=list(width_ratios), height_ratios=[1.0] * nr + [0.16])
    first = [None, None]
    for ir, (ylabel, curves, ylims) in enumerate(rows):
        if ylims is None:
            pk = _row_peaks(curves, windows, log)
            ylims = [_log_ylim(*p) if log else _sym_ylim(p[1]) for p in pk]
        for col, (a, b) in enumerate(windows):
            ax = fig.add_subplot(gs[ir, col], sharex=first[col])
            first[col] = first[col] or ax
            for mname, s0, s1 in spans:
                ax.axvspan(s0, s1, color=MODE_COLORS.get(mname, "0.9"), alpha=0.35, lw=0, zorder=0)
            # draw only the samples in (and bordering) the window: cheaper, and no clipping artefacts
            for c in curves:
                sel = (c.t >= a - 1e-9) & (c.t <= b + 1e-9)
                idx = np.flatnonzero(sel)
                if idx.size == 0:
                    continue
                lo_i, hi_i = max(idx[0] - 1, 0), min(idx[-1] + 1, len(c.t) - 1)
                tt, yy = c.t[lo_i:hi_i + 1], c.y[lo_i:hi_i + 1]
                if log:
                    yy = np.where(yy > 0, yy, np.nan)
                ax.plot(tt, yy, label=c.label, **c.kw)
                if c.sym:
                    ax.plot(tt, -yy, **c.kw)
            if log:
                ax.set_yscale("log")
                ax.grid(True, which="major", lw=0.4, alpha=0.6)
                ax.grid(True, which="minor", lw=0.25, alpha=0.35)
            else:
                ax.grid(True, lw=0.4, alpha=0.6)
            ax.set_xlim(a, b)
            ax.set_ylim(*ylims[col])
            if col == 0:
                ax.set_ylabel(ylabel)
            if ir < nr - 1:
                ax.tick_params(labelbottom=False)
            if ir == 0 and col == 1:
                ax.legend(handles=legend_handles, loc="upper left", fontsize=8,
                          ncol=min(4, len(legend_handles) if legend_handles else len(curves)))
    # mode bar
    for col, (a0, a1) in enumerate(windows):
        mode_bar(fig.add_subplot(gs[nr, col], sharex=first[col]), spans, a0, a1)
    fig.suptitle(suptitle, fontsize=11)
    mode_legend(fig, spans)
    return fig


def _handles(label, overlay_label=None, filt=False):
    h = [Line2D([], [], color=LC_COLOR, lw=1.3, label=f"{label} ±3σ")]
    if overlay_label:
        h.append(Line2D([], [], color=OVERLAY_COLOR, lw=1.0, label=f"{overlay_label} ±3σ"))
    if filt:
        h.append(Line2D([], [], color=FILTER_COLOR, lw=1.0, ls="--", label="filter P̂ ±3σ"))
    return h


def _title(kind: str, what: str, case: str | None, sym: str = "±3σ") -> str:
    head = {"disp": f"True State Dispersions {sym}", "nav": f"True Navigation State Errors {sym}",
            "out": f"Output Dispersions {sym}"}[kind]
    return f"{head}" + (f" – {case}" if case else "") + f"\n{what}"


# ------------------------------------------------------------------------------------------------
# Figures 7.5–7.14

def lincov_figures(res, outdir, label: str = "LC", overlay: dict | None = None, *,
                   case: str | None = None, prefix: str = "lc") -> list[Path]:
    """Write the ±3σ time histories of ``res`` (seed Figures 7.5–7.14, plus the outputs) as PNGs.

    (Over 80 lines: it is the table of the seed's figure layout — one row per figure, its blocks, units and
    scales — followed by one loop; the rows read best together.)

    ``overlay``: optional {"t", "sigma_disp", "sigma_nav", ["sigma_out"], "label"} with the layout of
    ``res`` (1σ, SI), e.g. a Monte Carlo, drawn on top in another colour; NaN samples leave gaps.
    Returns the written paths."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    t = np.asarray(res.t, float)
    t_end = float(t[-1])
    spans = mode_spans(res.nominal)
    ov = overlay or {}
    ov_t = np.asarray(ov["t"], float) if overlay is not None else None
    ov_label = ov.get("label", "MC") if overlay is not None else None
    filt = getattr(res, "sigma_filter", None) or {}
    lc_kw = dict(color=LC_COLOR, lw=1.3)
    ov_kw = dict(color=OVERLAY_COLOR, lw=1.0, alpha=0.9)
    fi_kw = dict(color=FILTER_COLOR, lw=1.0, ls="--")
    paths: list[Path] = []

    for stem, what, kd, kn, scale, unit, sym in STATES:
        D = _three_sigma(_get(res.sigma_disp, kd), scale)
        if D is None:
            continue
        N = _three_sigma(_get(res.sigma_nav, kn), scale) if kn else None
        F = _three_sigma(_get(filt, kn), scale) if kn else None
        if F is not None and len(F) != len(t):
            F = None
        oD = _three_sigma(_get(ov.get("sigma_disp"), kd), scale) if overlay is not None else None
        oN = _three_sigma(_get(ov.get("sigma_nav"), kn), scale) if (overlay is not None and kn) else None
        ncol = D.shape[1]
        names = ["x", "y", "z", "RSS"] if ncol == 4 else [""]

        def rows_of(M, oM, FF):
            rows = []
            for k in range(ncol):
                curves = [_Curve(t, M[:, k], f"{label} ±3σ", **lc_kw)]
                if oM is not None:
                    curves.append(_Curve(ov_t, oM[:, k], f"{ov_label} ±3σ", **ov_kw))
                if FF is not None:
                    curves.append(_Curve(t, FF[:, k], "filter P̂ ±3σ", **fi_kw))
                nm = names[k]
                if stem == "mass":
                    ylab = f"wet mass ({unit})"
                elif nm == "RSS":
                    ylab = f"RSS ({unit})"
                else:
                    ylab = f"${sym}_{nm}$ ({unit})"
                rows.append([ylab, curves, None])
            return rows

        windows = _windows(t_end, zoom=False)
        figs = [("dispersion", "disp", rows_of(D, oD, None))]
        if N is not None:
            figs.append(("nav", "nav", rows_of(N, oN, F)))
        # shared vertical scales (seed §7.2): x, y, z alike; navigation errors on the dispersion scales
        groups = [list(range(min(3, ncol)))] + ([[3]] if ncol == 4 else [])
        for g in groups:
            pk = [_row_peaks([c for _, _, rows in figs for c in rows[k][1]], windows) for k in g]
            lim = [_sym_ylim(max(p[w][1] for p in pk)) for w in range(2)]
            for _, _, rows in figs:
                for k in g:
                    rows[k][2] = lim
        for suffix, kind, rows in figs:
            handles = _handles(label, ov_label if (oD if kind == "disp" else oN) is not None else None,
                               kind == "nav" and F is not None)
            fig = _split_figure(rows, spans, windows, _title(kind, what, case), legend_handles=handles)
            paths.append(save_figure(fig, outdir / f"{prefix}_{stem}_{suffix}.png"))
        # zoomed views of the first and last 16 s (seed Figures 7.10 and 7.13)
        if stem in ("attitude", "angular_velocity"):
            rows = [[r[0], r[1], None] for r in figs[0][2]]
            zw = _windows(t_end, zoom=True)
            for g in groups:
                pk = [_row_peaks(rows[k][1], zw) for k in g]
                lim = [_sym_ylim(max(p[w][1] for p in pk)) for w in range(2)]
                for k in g:
                    rows[k][2] = lim
            fig = _split_figure(rows, spans, zw, _title("disp", what + f" (first and last {ZOOM_S:g} s)", case),
                                width_ratios=(1.0, 1.0),
                                legend_handles=_handles(label, ov_label if oD is not None else None))
            paths.append(save_figure(fig, outdir / f"{prefix}_{stem}_dispersion_zoom.png"))

    # output quantities (seed §5.5.5; insertion values of Table 7.7 are the last samples)
    S = np.asarray(res.sigma_out, float) * 3.0
    oS = ov.get("sigma_out") if overlay is not None else None
    oS = None if oS is None else np.asarray(oS, float) * 3.0
    rows = []
    for i, name in enumerate(OUTPUTS):
        lab, unit = OUTPUT_LABELS.get(name, (name, ""))
        curves = [_Curve(t, S[:, i], f"{label} ±3σ", **lc_kw)]
        if oS is not None:
            curves.append(_Curve(ov_t, oS[:, i], f"{ov_label} ±3σ", **ov_kw))
        rows.append((f"{lab} ({unit})", curves, None))
    fig = _split_figure(rows, spans, _windows(t_end, zoom=False),
                        _title("out", "Altitude, speed, flight-path angle, inclination, RAAN, relative speed and "
                                      "relative flight-path angle", case),
                        legend_handles=_handles(label, ov_label if oS is not None else None))
    paths.append(save_figure(fig, outdir / f"{prefix}_outputs.png"))
    return paths


# ------------------------------------------------------------------------------------------------
# Figures 7.35–7.39

def case_comparison_figures(results: dict, outdir, *, prefix: str = "cases") -> list[Path]:
    """RSS 3σ of true dispersions (and navigation errors) of several cases, one log-scale figure per
    vehicle state (seed Figures 7.35–7.39).  ``results`` maps case name → LinCovResult."""
    if not results:
        raise ValueError("case_comparison_figures: no results")
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    names = list(results)
    colors = {n: CASE_COLORS.get(n, _CYCLE[i % len(_CYCLE)]) for i, n in enumerate(names)}
    ref = results[names[0]]
    spans = mode_spans(ref.nominal)
    t_end = max(float(np.asarray(r.t)[-1]) for r in results.values())
    windows = _windows(t_end, zoom=False)
    handles = [Line2D([], [], color=colors[n], lw=1.3, label=n.replace("_", " ")) for n in names]
    paths: list[Path] = []
    for stem, what, kd, kn, scale, unit, sym in STATES:
        rows = []
        for kind, key, src in (("dispersions", kd, "sigma_disp"), ("navigation errors", kn, "sigma_nav")):
            if key is None:
                continue
            curves = []
            for n in names:
                M = _three_sigma(_get(getattr(results[n], src), key), scale)
                if M is not None:
                    curves.append(_Curve(results[n].t, M[:, -1], n, sym=False, color=colors[n], lw=1.3))
            if curves:
                tag = "RSS" if stem != "mass" else "wet mass"
                rows.append((f"{tag} {kind}\n3σ ({unit})", curves, None))
        if not rows:
            continue
        head = "True State Dispersions" + (" and True Navigation State Errors" if len(rows) > 1 else "")
        fig = _split_figure(rows, spans, windows, f"{head} 3σ – case comparison\n{what}"
                            + (" (RSS)" if stem != "mass" else ""), log=True, legend_handles=handles)
        paths.append(save_figure(fig, outdir / f"{prefix}_{stem}.png"))
    return paths


def hair_plot(fl, data: dict, outdir, res=None, case: str | None = None, n_max: int = 150) -> Path:
    """Seed Figures 7.1–7.2: planetocentric-altitude dispersions of up to ``n_max`` Monte Carlo samples
    (post-event points aligned to each sample's event) with the MC and (optionally) LC ±3σ."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from symascent.montecarlo.batch import HIST_COLS
    from symascent.montecarlo.statistics import mc_history_times

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    ok = data["ok"].astype(bool)
    Zh = data["z_hist"][ok]
    H = Zh.shape[1]
    th = mc_history_times(fl)[:H]
    tg = fl.times[fl.step_index()]
    zs = fl.z[fl.step_index()]
    from symascent.closedloop.assembly import STATE as _S
    ir = _S.slice("r_i")
    rs = Zh[:, :, [int(np.where(HIST_COLS == i)[0][0]) for i in range(ir.start, ir.stop)]]
    alt = np.linalg.norm(rs, axis=2)
    nom = np.array([np.linalg.norm(zs[np.argmin(np.abs(tg - t))][_S.slice("r_i")]) for t in th])
    dalt = alt - nom[None, :]
    fig = Figure(figsize=(9, 5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(111)
    for i in range(min(n_max, dalt.shape[0])):
        ax.plot(th, dalt[i], color="0.6", lw=0.4)
    n_eff = np.sum(np.isfinite(dalt), axis=0)
    s3 = 3 * np.sqrt(np.nansum(dalt ** 2, axis=0) / np.maximum(n_eff - 1, 1))
    s3[n_eff < 0.9 * dalt.shape[0]] = np.nan      # the seed's gap around the event (samples re-aligned)
    ax.plot(th, s3, color="tab:red", lw=1.5, label="MC ±3σ")
    ax.plot(th, -s3, color="tab:red", lw=1.5)
    if res is not None:
        ax.plot(res.t, 3 * res.sigma_out[:, 0], color="tab:blue", lw=1.2, label="LC ±3σ")
        ax.plot(res.t, -3 * res.sigma_out[:, 0], color="tab:blue", lw=1.2)
    ax.set_xlabel("nominal time, s (aligned to each sample's fine-count event afterwards)")
    ax.set_ylabel("planetocentric altitude dispersion, m")
    ax.set_title(f"True state dispersions, {min(n_max, dalt.shape[0])} MC samples" + (f" — {case}" if case else ""))
    ax.legend(loc="upper left")
    ax.grid(alpha=0.3)
    p = outdir / "mc_altitude_hair.png"
    fig.savefig(p, dpi=110)
    fig.clear()
    return p
