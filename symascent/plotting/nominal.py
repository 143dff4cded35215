"""Figures of the nominal reference trajectory (seed Figures 6.1–6.15).

:func:`nominal_histories` turns a :class:`~symascent.closedloop.flight.Flight` into named numpy time
histories (one sample per step start plus the state at MECO); :func:`nominal_figures` draws them
as PNG files.  Figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas, so
pyplot is never imported, no window is opened and no global figure registry is touched.

Every time-history figure follows the seed's layout: the time axis is split into the first 16 s
(vertical rise and pitch-over) and the rest of the burn, and a bar at the bottom marks the guidance
modes (VR, PO, PEG, FC) of the flight's operations.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from symascent.closedloop.assembly import NOISE, STATE, ClosedLoop
from symascent.config.geometry import geometry
from symascent.math import orbit
from symascent.math import quaternion as qt
from symascent.math.layout import quat_local_batch
from symascent.truth import models as plant

TITLE = "Nominal reference trajectory"
T_SPLIT_S = 16.0
MODE_LABELS = {"vr": "VR", "po": "PO", "peg": "PEG", "fc": "FC"}
MODE_COLORS = {"vr": "#fbd9b0", "po": "#c9def5", "peg": "#cdeccd", "fc": "#ecc9ea"}
MODE_LINES = {"vr": "tab:orange", "po": "tab:blue", "peg": "tab:green", "fc": "tab:purple"}
AXIS_COLORS = ("tab:blue", "tab:orange", "tab:green")
_RAD2DEG = 180.0 / np.pi
_IDENTITY_Q = np.array([0.0, 0.0, 0.0, 1.0])


# ------------------------------------------------------------------------------------------------
# data

def _qlog_deg(Q: np.ndarray) -> np.ndarray:
    """Rotation vectors (deg) of many quaternions (rows), shortest rotation."""
    return quat_local_batch(np.asarray(Q, float), _IDENTITY_Q) * _RAD2DEG


def _downrange_km(r: np.ndarray, t: np.ndarray, r_site0: np.ndarray, omega_p_i: np.ndarray,
                  radius_m: float) -> np.ndarray:
    """Great-circle surface distance from the launch site, which turns with the planet."""
    w = float(np.linalg.norm(omega_p_i))
    k = omega_p_i / w if w > 0 else np.array([0.0, 0.0, 1.0])
    ang = w * t
    c, s = np.cos(ang)[:, None], np.sin(ang)[:, None]
    # Rodrigues: site position at t, inertial coordinates
    site = r_site0 * c + np.cross(k, r_site0)[None, :] * s + np.outer(1 - c[:, 0], k * (k @ r_site0))
    cosang = np.einsum("ij,ij->i", site, r) / (np.linalg.norm(site, axis=1) * np.linalg.norm(r, axis=1))
    sinang = np.linalg.norm(np.cross(site, r), axis=1) / (np.linalg.norm(site, axis=1) * np.linalg.norm(r, axis=1))
    return radius_m * np.arctan2(sinang, cosang) / 1e3


def nominal_histories(cl: ClosedLoop, flight) -> dict:
    """Time histories (numpy, plotting units) of the quantities of Figures 6.1–6.15."""
    sc = cl.scenario
    idx = flight.step_index()
    ops = flight.ops
    t = np.array([ops[j].t for j in idx[:-1]] + [flight.t_meco], float)
    modes = [ops[j].mode for j in idx[:-1]] + ["fc"]
    Z = np.asarray(flight.z)[idx]
    X = STATE.unpack(Z)
    r, v, q, w, m = X["r_i"], X["v_i"], X["q_ib"], X["omega_b"], X["m"][:, 0]

    d = cl.design0()
    w0 = np.zeros(NOISE.n)
    n = len(t)
    q_cmd = np.empty((n, 4))
    w_cmd_b = np.empty((n, 3))
    m_acs = np.empty((n, 3))
    for i in range(n):
        z = STATE.unpack(Z[i])
        qc, wc_i, mc = (np.asarray(x, float).ravel() for x in cl.command_function(modes[i])(Z[i], w0, t[i], d, cl.k))
        q_cmd[i] = qc
        w_cmd_b[i] = np.asarray(qt.qdcm(z["q_ib"]), float) @ wc_i
        m_acs[i] = mc

    el = np.array([orbit.elements(r[i], v[i], sc.planet.radius_m) for i in range(n)], float)
    raan = np.unwrap(el[:, 4])
    raan = raan - 2 * np.pi * np.floor(raan[-1] / (2 * np.pi))   # final value in [0, 360)

    g = geometry(sc)
    r0 = STATE.unpack(np.asarray(flight.z[0]))["r_i"]
    return {
        "t": t, "modes": modes,
        "downrange_km": _downrange_km(r, t, np.asarray(r0, float), g.omega_p_i, sc.planet.radius_m),
        "r_km": r / 1e3, "v_mps": v,
        "att_deg": _qlog_deg(q), "att_cmd_deg": _qlog_deg(q_cmd),
        "w_dps": w * _RAD2DEG, "w_cmd_dps": w_cmd_b * _RAD2DEG,
        "m_kg": m, "J_kgm2": np.asarray(plant.inertia(m[:, None], cl.pp), float),
        "m_acs_nm": m_acs,
        "alt_km": el[:, 0] / 1e3, "speed_mps": el[:, 1], "fpa_deg": el[:, 2] * _RAD2DEG,
        "inc_deg": el[:, 3] * _RAD2DEG, "raan_deg": raan * _RAD2DEG,
    }


def mode_spans(flight) -> list[tuple[str, float, float]]:
    """Contiguous (mode, t_start, t_end) segments of the flight's step operations."""
    spans: list[list] = []
    for op in flight.ops:
        if op.kind != "step":
            continue
        if spans and spans[-1][0] == op.mode:
            spans[-1][2] = op.t + op.h
        else:
            spans.append([op.mode, op.t, op.t + op.h])
    return [(mname, float(a), float(b)) for mname, a, b in spans]


# ------------------------------------------------------------------------------------------------
# drawing

def save_figure(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)
    fig.clear()
    return path


def mode_legend(fig: Figure, spans):
    seen = []
    for mname, _, _ in spans:
        if mname not in seen:
            seen.append(mname)
    handles = [Patch(facecolor=MODE_COLORS.get(k, "0.9"), edgecolor="0.5", label=MODE_LABELS.get(k, k))
               for k in seen]
    fig.legend(handles=handles, loc="outside lower right", ncol=len(handles), fontsize=8,
               title="guidance mode", title_fontsize=8, frameon=False)


def _time_figure(t, spans, rows, title: str, t_split: float = T_SPLIT_S) -> Figure:
    """Split-time-axis figure.

    rows: list of (ylabel, curves, target) where curves = [(y, label, style_kwargs)] and target is
    None or (value, label) drawn as a horizontal line on the later panel."""
    t_end = float(t[-1])
    nr = len(rows)
    fig = Figure(figsize=(11.0, max(4.6, 1.2 + 2.3 * nr)), layout="constrained")
    gs = fig.add_gridspec(nr + 1, 2, width_ratios=[1.0, 2.6], height_ratios=[1.0] * nr + [0.16])
    left = right = None
    early = t <= t_split + 1e-9
    late = t >= t_split - 1e-9
    # include the neighbouring sample so both panels reach the split line
    i_split = int(np.searchsorted(t, t_split))
    early[min(i_split, len(t) - 1)] = True
    late[max(i_split - 1, 0)] = True
    for ir, (ylabel, curves, target) in enumerate(rows):
        axl = fig.add_subplot(gs[ir, 0], sharex=left)
        axr = fig.add_subplot(gs[ir, 1], sharex=right)
        left, right = left or axl, right or axr
        for ax, sel in ((axl, early), (axr, late)):
            for mname, a, b in spans:
                ax.axvspan(a, b, color=MODE_COLORS.get(mname, "0.9"), alpha=0.35, lw=0, zorder=0)
            for y, label, kw in curves:
                ax.plot(t[sel], np.asarray(y)[sel], label=label, **kw)
            ax.grid(True, lw=0.4, alpha=0.6)
        if target is not None:
            axr.axhline(target[0], color="k", ls="--", lw=1.0, label=target[1])
        axl.set_xlim(0.0, t_split)
        axr.set_xlim(t_split, t_end)
        axl.set_ylabel(ylabel)
        if len(curves) > 1 or target is not None:
            axr.legend(loc="best", fontsize=8, ncol=2 if len(curves) > 3 else 1)
        if ir < nr - 1:
            axl.tick_params(labelbottom=False)
            axr.tick_params(labelbottom=False)
    # mode bar
    for col, (a0, a1) in enumerate(((0.0, t_split), (t_split, t_end))):
        mode_bar(fig.add_subplot(gs[nr, col], sharex=left if col == 0 else right), spans, a0, a1)
    fig.suptitle(f"{TITLE}\n{title}", fontsize=11)
    mode_legend(fig, spans)
    return fig


def _xyz(y, label_fmt, ylabel_fmt, unit, cmd=None):
    """Rows for a 3-vector: one panel per component (optionally commanded dashed)."""
    rows = []
    for k, ax_name in enumerate("xyz"):
        curves = [(y[:, k], label_fmt.format(ax_name), dict(color=AXIS_COLORS[k], lw=1.3))]
        if cmd is not None:
            curves.append((cmd[:, k], "commanded", dict(color="k", ls="--", lw=1.0)))
        rows.append((f"{ylabel_fmt.format(ax_name)} ({unit})", curves, None))
    return rows


def nominal_figures(cl: ClosedLoop, flight, outdir) -> list[Path]:
    """Write Figures 6.1–6.15 of the nominal flight as PNG files in ``outdir``; return their paths."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    H = nominal_histories(cl, flight)
    spans = mode_spans(flight)
    t = H["t"]
    tg = cl.scenario.target
    paths: list[Path] = []

    # 6.1 altitude vs downrange, coloured by mode, with a zoom on the first 16 s
    fig = Figure(figsize=(9.0, 5.5), layout="constrained")
    ax = fig.add_subplot()
    ins = ax.inset_axes([0.58, 0.08, 0.39, 0.42])
    early = t <= T_SPLIT_S + 1e-9
    for mname, a, b in spans:
        sel = (t >= a - 1e-9) & (t <= b + 1e-9)
        kw = dict(color=MODE_LINES.get(mname, "k"), lw=2.0)
        ax.plot(H["downrange_km"][sel], H["alt_km"][sel], label=MODE_LABELS.get(mname, mname), **kw)
        ins.plot(H["downrange_km"][sel & early], H["alt_km"][sel & early], **kw)
    ax.plot(H["downrange_km"][-1], H["alt_km"][-1], "k*", ms=10, label="MECO")
    ax.axhline(tg.altitude_m / 1e3, color="k", ls="--", lw=0.8, label="target altitude")
    ax.set_xlabel("downrange from launch site (km)")
    ax.set_ylabel("planetocentric altitude (km)")
    ax.grid(True, lw=0.4, alpha=0.6)
    ax.legend(loc="upper left", fontsize=8)
    ins.set_title(f"first {T_SPLIT_S:g} s", fontsize=8)
    ins.set_xlabel("downrange (km)", fontsize=7)
    ins.set_ylabel("altitude (km)", fontsize=7)
    ins.tick_params(labelsize=7)
    ins.grid(True, lw=0.4, alpha=0.6)
    fig.suptitle(f"{TITLE}\nAltitude versus downrange", fontsize=11)
    paths.append(save_figure(fig, outdir / "fig6_01_altitude_downrange.png"))

    specs = [
        ("fig6_02_position.png", "Inertial position",
         _xyz(H["r_km"], "$r_{}$", "$r_{}^i$", "km")),
        ("fig6_03_velocity.png", "Inertial velocity",
         _xyz(H["v_mps"], "$v_{}$", "$v_{}^i$", "m/s")),
        ("fig6_04_attitude.png", "Body attitude w.r.t. inertial (Euler rotation vector of $q_i^b$)",
         _xyz(H["att_deg"], "$\\theta_{}$", "$\\theta_{}$", "deg")),
        ("fig6_05_angular_velocity.png", "Body angular velocity (body axes)",
         _xyz(H["w_dps"], "$\\omega_{}$", "$\\omega_{}^b$", "deg/s")),
        ("fig6_06_mass.png", "Wet mass",
         [("wet mass (kg)", [(H["m_kg"], "m", dict(color="tab:blue", lw=1.3))], None)]),
        ("fig6_07_inertia.png", "Principal-axis mass moments of inertia",
         [("MOI (kg m$^2$)", [(H["J_kgm2"][:, k], f"$J_{{{a}{a}}}$", dict(color=AXIS_COLORS[k], lw=1.3))
                              for k, a in enumerate("xyz")], None)]),
        ("fig6_08_acs_torque.png", "ACS torque command (body axes)",
         _xyz(H["m_acs_nm"], "$M_{}$", "$M_{}$", "N m")),
        ("fig6_09_attitude_cmd.png", "Commanded and actual body attitude (Euler rotation vector)",
         _xyz(H["att_deg"], "actual $\\theta_{}$", "$\\theta_{}$", "deg", cmd=H["att_cmd_deg"])),
        ("fig6_10_angular_velocity_cmd.png", "Commanded and actual body angular velocity (body axes)",
         _xyz(H["w_dps"], "actual $\\omega_{}$", "$\\omega_{}^b$", "deg/s", cmd=H["w_cmd_dps"])),
        ("fig6_11_altitude.png", f"Planetocentric altitude (target {tg.altitude_m / 1e3:g} km)",
         [("altitude (km)", [(H["alt_km"], "altitude", dict(color="tab:blue", lw=1.3))],
           (tg.altitude_m / 1e3, "target"))]),
        ("fig6_12_speed.png", f"Inertial velocity magnitude (target {tg.speed_mps:g} m/s)",
         [("inertial speed (m/s)", [(H["speed_mps"], "speed", dict(color="tab:blue", lw=1.3))],
           (tg.speed_mps, "target"))]),
        ("fig6_13_fpa.png", f"Inertial flight-path angle (target {tg.fpa_deg:g} deg)",
         [("inertial FPA (deg)", [(H["fpa_deg"], "FPA", dict(color="tab:blue", lw=1.3))],
           (tg.fpa_deg, "target"))]),
        ("fig6_14_inclination.png", f"Inclination (target {tg.inclination_deg:g} deg)",
         [("inclination (deg)", [(H["inc_deg"], "inclination", dict(color="tab:blue", lw=1.3))],
           (tg.inclination_deg, "target"))]),
        ("fig6_15_raan.png", f"Right ascension of the ascending node (target {tg.raan_deg:g} deg)",
         [("RAAN (deg)", [(H["raan_deg"], "RAAN", dict(color="tab:blue", lw=1.3))],
           (tg.raan_deg, "target"))]),
    ]
    for fname, title, rows in specs:
        paths.append(save_figure(_time_figure(t, spans, rows, title), outdir / fname))
    return paths



def mode_bar(ax, spans, a0: float, a1: float) -> None:
    """Draw the guidance-mode bar (VR/PO/PEG/FC spans) on an axis covering [a0, a1]."""
    for mname, s0, s1 in spans:
        ax.axvspan(s0, s1, color=MODE_COLORS.get(mname, "0.9"), lw=0.5, ec="0.4")
        lo, hi = max(s0, a0), min(s1, a1)
        if hi - lo > 0.06 * (a1 - a0):
            ax.text(0.5 * (lo + hi), 0.5, MODE_LABELS.get(mname, mname), ha="center", va="center", fontsize=8)
    ax.set_yticks([])
    ax.set_ylim(0, 1)
    ax.set_xlim(a0, a1)
    ax.set_xlabel("time since lift-off (s)")
