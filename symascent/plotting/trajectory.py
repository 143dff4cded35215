"""Figures of ``optimize-nominal``: altitude against downrange, the pitch history and the mass of the
optimal, the optimised closed-loop and the seed-profile ascents (Figures saved to PNG files; no pyplot)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from symascent.closedloop.assembly import STATE, ClosedLoop
from symascent.config.geometry import geometry
from symascent.config.scenario import Scenario
from symascent.math import quaternion as qt
from symascent.plotting.nominal import save_figure


def downrange_km(r, t, r_site0, omega_p_i, radius_m):
    """Great-circle distance (km) from the launch site, which turns with the planet."""
    w = float(np.linalg.norm(omega_p_i))
    k = omega_p_i / w if w > 0 else np.array([0.0, 0.0, 1.0])
    c, s = np.cos(w * t)[:, None], np.sin(w * t)[:, None]
    site = r_site0 * c + np.cross(k, r_site0)[None, :] * s + (1 - c) * k * (k @ r_site0)
    cr = np.linalg.norm(np.cross(site, r), axis=1)
    dt_ = np.einsum("ij,ij->i", site, r)
    return radius_m * np.arctan2(cr, dt_) / 1e3


def history(sc: Scenario, t, r, u, m) -> dict:
    """Plotting histories: altitude, downrange, pitch (thrust axis from the local vertical), mass."""
    g = geometry(sc)
    rn = np.linalg.norm(r, axis=1)
    un = u / np.linalg.norm(u, axis=1)[:, None]
    pitch = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", un, r) / rn, -1.0, 1.0)))
    return {"t_s": np.asarray(t, float), "alt_km": (rn - sc.planet.radius_m) / 1e3,
            "downrange_km": downrange_km(r, np.asarray(t, float), g.r0_i, g.omega_p_i, sc.planet.radius_m),
            "pitch_deg": pitch, "m_kg": np.asarray(m, float)}


def flight_history(cl: ClosedLoop, fl) -> dict:
    """:func:`history` of a closed-loop flight (thrust axis = body x)."""
    idx = fl.step_index()
    Z = STATE.unpack(fl.z[idx])
    u = np.array([np.asarray(qt.qdcm(q), float)[0] for q in Z["q_ib"]])
    return history(cl.scenario, fl.times[idx], Z["r_i"], u, Z["m"][:, 0])


def optimal_history(sc: Scenario, rs: dict) -> dict:
    """:func:`history` of the re-simulated optimal ascent (:func:`symascent.design.ascent_opt.resimulate`)."""
    X = rs["X"]
    return history(sc, rs["t"], X[:, 0:3], X[:, 7:10], X[:, 6])


STYLE = {"optimal": dict(color="k", lw=1.6, label="optimal (re-simulated)"),
         "closed_loop_optimised": dict(color="tab:green", lw=1.4, ls="--", label="closed loop, optimised profile"),
         "seed_profile": dict(color="tab:red", lw=1.2, ls=":", label="closed loop, seed profile")}


def optimize_figures(histories: dict, outdir, title: str = "") -> list:
    """Altitude vs downrange, pitch history and mass of the three ascents (PNG files)."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    paths = []

    def save(fig, name):
        paths.append(save_figure(fig, outdir / name))

    # altitude vs downrange (with the first 20 s enlarged)
    fig = Figure(figsize=(9.0, 5.5), layout="constrained")
    ax = fig.add_subplot()
    ins = ax.inset_axes([0.56, 0.08, 0.41, 0.42])
    for k, H in histories.items():
        ax.plot(H["downrange_km"], H["alt_km"], **STYLE[k])
        e = H["t_s"] <= 20.0
        ins.plot(H["downrange_km"][e], H["alt_km"][e], **{**STYLE[k], "label": None})
    ax.set_xlabel("downrange from launch site (km)")
    ax.set_ylabel("altitude (km)")
    ax.grid(True, lw=0.4, alpha=0.6)
    ax.legend(loc="upper left", fontsize=8)
    ins.set_title("first 20 s", fontsize=8)
    ins.tick_params(labelsize=7)
    ins.grid(True, lw=0.4, alpha=0.6)
    fig.suptitle(f"Altitude versus downrange{title}", fontsize=11)
    save(fig, "optimize_altitude_downrange.png")

    # pitch: thrust axis from the local vertical
    fig = Figure(figsize=(11.0, 4.8), layout="constrained")
    gs = fig.add_gridspec(1, 2, width_ratios=[1.0, 2.2])
    a1, a2 = fig.add_subplot(gs[0]), fig.add_subplot(gs[1])
    for k, H in histories.items():
        e = H["t_s"] <= 20.0
        a1.plot(H["t_s"][e], H["pitch_deg"][e], **STYLE[k])
        a2.plot(H["t_s"], H["pitch_deg"], **STYLE[k])
    for a in (a1, a2):
        a.grid(True, lw=0.4, alpha=0.6)
        a.set_xlabel("time since lift-off (s)")
    a1.set_ylabel("thrust axis from local vertical (deg)")
    a1.set_title("vertical rise and pitch-over", fontsize=9)
    a2.legend(loc="lower right", fontsize=8)
    fig.suptitle(f"Pitch history{title}", fontsize=11)
    save(fig, "optimize_pitch.png")

    # mass: the histories differ only in where they end, so the propellant is shown beside them
    fig = Figure(figsize=(11.0, 4.8), layout="constrained")
    gs = fig.add_gridspec(1, 2, width_ratios=[2.0, 1.0])
    ax, bx = fig.add_subplot(gs[0]), fig.add_subplot(gs[1])
    names, used = [], []
    for k, H in histories.items():
        ax.plot(H["t_s"], H["m_kg"], **STYLE[k])
        names.append(STYLE[k]["label"].replace(", ", "\n").replace(" (", "\n("))
        used.append(H["m_kg"][0] - H["m_kg"][-1])
    ax.set_xlabel("time since lift-off (s)")
    ax.set_ylabel("wet mass (kg)")
    ax.grid(True, lw=0.4, alpha=0.6)
    ax.legend(loc="upper right", fontsize=8)
    xs = np.arange(len(used))
    bx.bar(xs, used, color=[STYLE[k]["color"] for k in histories], width=0.6)
    for x_, u_ in zip(xs, used):
        bx.text(x_, u_, f"{u_:.2f}", ha="center", va="bottom", fontsize=8)
    lo, hi = min(used), max(used)
    bx.set_ylim(lo - 0.6 * (hi - lo) - 0.05, hi + 0.4 * (hi - lo) + 0.05)
    bx.set_xticks(xs, names, fontsize=7)
    bx.set_ylabel("propellant used (kg)")
    bx.grid(True, axis="y", lw=0.4, alpha=0.6)
    fig.suptitle(f"Wet mass and propellant{title}", fontsize=11)
    save(fig, "optimize_mass.png")
    return paths

