"""Figures of the Delta III benchmark (matplotlib ``Figure`` objects saved to PNG; no pyplot).

All curves are of the independent re-simulation (:func:`symascent.design.delta3.resimulate`);
the collocation points of the optimal solution are overlaid as markers.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from symascent.plotting.nominal import save_figure

COLORS = ("tab:red", "tab:orange", "tab:blue", "tab:green")


def _histories(res) -> dict:
    """Altitude, Earth-relative and inertial speed, mass, thrust elevation/azimuth, ground track."""
    rs, case = res.resim, res.case
    e = case["earth"]
    r, v, u, t = rs["r_m"], rs["v_mps"], rs["u"], rs["t_s"]
    rn = np.linalg.norm(r, axis=0)
    up = r / rn
    east = np.cross([0.0, 0.0, 1.0], up.T).T
    east /= np.linalg.norm(east, axis=0)
    north = np.cross(up.T, east.T).T
    w = np.array([0.0, 0.0, e["omega_radps"]])
    vrel = v - np.cross(w, r.T).T
    lon = (np.degrees(np.arctan2(r[1], r[0]) - e["omega_radps"] * t) + 180.0) % 360.0 - 180.0
    return {"t": t, "phase": rs["phase"], "alt_km": (rn - e["radius_m"]) / 1e3,
            "v_kmps": np.linalg.norm(v, axis=0) / 1e3, "vrel_kmps": np.linalg.norm(vrel, axis=0) / 1e3,
            "m_t": rs["m_kg"] / 1e3,
            "elev_deg": np.degrees(np.arcsin(np.clip(np.sum(u * up, axis=0), -1, 1))),
            "az_deg": np.degrees(np.arctan2(np.sum(u * east, axis=0), np.sum(u * north, axis=0))),
            "lat_deg": np.degrees(np.arcsin(r[2] / rn)), "lon_deg": lon}


def _by_phase(ax, H, y, names):
    for p in np.unique(H["phase"]):
        m = H["phase"] == p
        ax.plot(H["t"][m], H[y][m], color=COLORS[p % len(COLORS)], lw=1.4, label=names[p])


def figures(res, outdir) -> list:
    """Write altitude, speed, mass, thrust direction (vs time) and ground-track PNGs; return paths."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    H = _histories(res)
    names = [ph["name"] for ph in res.summary["phases"]]
    paths = []

    def save(fig, name):
        paths.append(save_figure(fig, outdir / name))

    fig = Figure(figsize=(11.0, 7.5), layout="constrained")
    axs = fig.subplots(2, 2)
    _by_phase(axs[0, 0], H, "alt_km", names)
    axs[0, 0].set_ylabel("altitude (km)")
    _by_phase(axs[0, 1], H, "v_kmps", names)
    axs[0, 1].plot(H["t"], H["vrel_kmps"], "k--", lw=0.8, label="Earth-relative")
    axs[0, 1].set_ylabel("inertial speed (km/s)")
    _by_phase(axs[1, 0], H, "m_t", names)
    axs[1, 0].set_ylabel("mass (t)")
    _by_phase(axs[1, 1], H, "elev_deg", names)
    axs[1, 1].plot(H["t"], H["az_deg"] - 90.0, "k:", lw=0.9, label="azimuth − 90° (from east)")
    axs[1, 1].set_ylabel("thrust elevation above local horizontal (deg)")
    for ax in axs.ravel():
        ax.set_xlabel("time (s)")
        ax.grid(True, lw=0.4, alpha=0.6)
    axs[0, 0].legend(fontsize=8)
    axs[0, 1].legend(fontsize=8)
    axs[1, 1].legend(fontsize=8)
    s = res.summary
    fig.suptitle(f"Delta III to GTO: {s['final_mass_kg']:.3f} kg delivered "
                 f"(Betts {s['betts_final_mass_kg']:.3f} kg), re-simulated", fontsize=11)
    save(fig, "delta3_histories.png")

    fig = Figure(figsize=(8.0, 4.5), layout="constrained")
    ax = fig.add_subplot()
    for p in np.unique(H["phase"]):
        m = H["phase"] == p
        ax.plot(H["lon_deg"][m], H["lat_deg"][m], color=COLORS[p % len(COLORS)], lw=1.6, label=names[p])
    ax.plot(H["lon_deg"][0], H["lat_deg"][0], "k^", label="pad")
    ax.set_xlabel("longitude east of the launch meridian (deg)")
    ax.set_ylabel("geocentric latitude (deg)")
    ax.grid(True, lw=0.4, alpha=0.6)
    ax.legend(fontsize=8)
    ax.set_title("Ground track (rotating Earth)", fontsize=11)
    save(fig, "delta3_ground_track.png")
    return paths
