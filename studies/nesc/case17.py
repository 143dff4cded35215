"""NESC atmospheric case 17: the open-loop two-stage rocket to orbit.

Flies ``twostage_{aero,inertia,prop}.dml`` with the symascent Earth 6-DOF: sea level on the equator
heading east, pitch 55.220° above the horizontal, 0.1 ft/s along body x, zero rate w.r.t. the
launch site; stage-1 burn to depletion (state event, exact crossing by the secant method on the
partial step), 96.79 s coast, stage drop (mass and c.m./MRC jump), stage-2 burn to depletion.
Reports event times, the final orbit (perigee/apogee altitude, inclination), max dynamic pressure,
the state at 200 s (where the NESC tools' histories end), and writes ``case17.json`` and
``case17.png`` to ``--out`` (default ``out/nesc``).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from symascent.closedloop import case17
from symascent.truth.earth import geodesy, gravity, sixdof, twostage
from symascent.truth.earth.units import FT_M

ROUND_R_M = 20902255.199 * FT_M


def environment(earth: str) -> tuple[sixdof.Environment, float]:
    """(environment, reference radius for orbit altitudes)."""
    if earth == "round":
        return sixdof.Environment(geodesy.round_rotating(ROUND_R_M), "point", "us76"), ROUND_R_M
    return sixdof.Environment(geodesy.WGS84, "j2", "us76"), geodesy.A_WGS84_M


def run(earth="round", h_s=0.01, lift_scale=1.0, pitch_deg=55.220, inertia_rate=False):
    env, r_ref = environment(earth)
    t0 = time.perf_counter()
    res = case17.fly_case17(env, h_s, lift_scale=lift_scale, pitch_deg=pitch_deg,
                              inertia_rate=inertia_rate)
    wall = time.perf_counter() - t0
    T4, X4 = case17.coast_to(env, res, h_s=h_s)
    y4 = sixdof.evaluate_outputs(env, T4[-1:], X4[-1:])
    x = res["x_final"]
    oe = twostage.orbit_elements(x[0:3], x[3:6], gravity.MU_WGS84_M3PS2, r_ref)
    qmax, t_qmax = twostage.max_dynamic_pressure(env, res["phases"])
    _, T1, X1 = res["phases"][0]
    y1 = sixdof.evaluate_outputs(env, T1[-1:], X1[-1:])
    gam1 = np.degrees(np.arctan2(-y1["v_down_mps"][0], np.hypot(y1["v_north_mps"][0],
                                                                  y1["v_east_mps"][0])))
    out = {"earth": earth, "step_s": h_s, "lift_scale": lift_scale, "pitch_deg": pitch_deg,
           "inertia_rate": inertia_rate, "wall_s": wall, "fpa_stage1_burnout_deg": float(gam1),
           "t_stage1_burnout_s": float(res["t_stage1_burnout_s"]),
           "t_staging_s": float(res["t_staging_s"]),
           "t_stage2_burnout_s": float(res["t_stage2_burnout_s"]),
           "max_qbar_pa": qmax, "t_max_qbar_s": t_qmax,
           **{k: float(v) for k, v in oe.items()},
           # state at 200 s, where the NESC tools' histories end
           "alt_200s_m": float(y4["alt_m"][0]),
           "speed_200s_mps": float(np.sqrt(y4["v_north_mps"][0] ** 2 + y4["v_east_mps"][0] ** 2
                                           + y4["v_down_mps"][0] ** 2)),
           "pitch_200s_deg": twostage.pitch_deg_of(env, T4[-1], X4[-1])}
    return out, res, env


def figure(res, env, path: Path):
    fig = Figure(figsize=(10, 7))
    axs = [fig.add_subplot(2, 2, k + 1) for k in range(4)]
    for veh, T, X in res["phases"]:
        y = sixdof.evaluate_outputs(env, T, X)
        v = np.sqrt(y["v_north_mps"] ** 2 + y["v_east_mps"] ** 2 + y["v_down_mps"] ** 2)
        gam = np.degrees(np.arctan2(-y["v_down_mps"], np.hypot(y["v_north_mps"], y["v_east_mps"])))
        axs[0].plot(T, y["alt_m"] / 1e3, label=veh.phase.name)
        axs[1].plot(T, v / 1e3)
        axs[2].plot(T, gam)
        axs[3].plot(T, X[:, 13] / 1e3)
    for ax, lab in zip(axs, ("altitude, km", "Earth-relative speed, km/s",
                             "flight-path angle, deg", "mass, t")):
        ax.set_ylabel(lab)
        ax.set_xlabel("t, s")
    axs[0].legend(fontsize=8)
    fig.suptitle("NESC case 17, two-stage rocket (open loop)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/nesc", help="output directory (default out/nesc)")
    ap.add_argument("--earth", choices=("round", "wgs84"), default="round",
                    help="round rotating Earth with 1/R² gravity (NESC's statement) or WGS-84 + J2")
    ap.add_argument("--step", type=float, default=0.01, help="RK4 step in s (default 0.01)")
    ap.add_argument("--sweep", type=float, nargs="*", default=None, metavar="PITCH_DEG",
                    help="diagnostic only: also fly these initial pitch angles (deg)")
    ap.add_argument("--lift-scale", type=float, default=1.0,
                    help="diagnostic only: scale the model's C_L (default 1 = the model)")
    ap.add_argument("--inertia-rate", action="store_true",
                    help="integrate d(Jω)/dt = M (adds −J̇ω) instead of J ω̇ = M − ω × Jω")
    a = ap.parse_args(argv)
    out_dir = Path(a.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    out, res, env = run(a.earth, a.step, a.lift_scale, inertia_rate=a.inertia_rate)
    for k, v in out.items():
        print(f"{k:22s} {v}")
    if a.sweep:
        out["sweep"] = []
        print("pitch_deg  fpa_bo1_deg  perigee_km  apogee_km")
        for p in a.sweep:
            o, _, _ = run(a.earth, a.step, a.lift_scale, p, a.inertia_rate)
            out["sweep"].append(o)
            print(f"{p:9.3f}  {o['fpa_stage1_burnout_deg']:11.2f}  {o['perigee_alt_m'] / 1e3:10.1f}"
                  f"  {o['apogee_alt_m'] / 1e3:9.1f}")
    (out_dir / "case17.json").write_text(json.dumps(out, indent=1))
    figure(res, env, out_dir / "case17.png")


if __name__ == "__main__":
    main()
