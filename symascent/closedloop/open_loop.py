"""A scenario with ``vehicle.kind = "nesc_two_stage"`` flown open loop (NESC case 17 through
:mod:`symascent.closedloop.case17`): the Earth environment of its ``[planet]`` section, the lift-off state
from ``site``, ``profile.azimuth_deg`` and ``open_loop``, the summary (event times, final orbit, max q̄)
and the named histories the figures draw.  SI throughout; degrees only in the summary's ``_deg`` keys.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from symascent.closedloop import case17
from symascent.closedloop.oplist import FlightFailed
from symascent.config.environment import table_path
from symascent.config.scenario import ConfigError
from symascent.math import smath as sm
from symascent.truth.earth import geodesy, sixdof, twostage, winds

#: scenario word -> the Earth 6-DOF environment's word (symascent.truth.earth.eom.Environment)
GRAVITY = {"point_mass": "point", "inverse_square": "point", "j2": "j2"}
ATMOSPHERE = {"none": "none", "us1976": "us76", "exponential": "exponential"}


def _steady(alt_m, w):
    return sm.vec(*(float(x) + 0.0 * alt_m for x in w))


def environment_of(sc) -> sixdof.Environment:
    """The Earth 6-DOF environment of the scenario's ``[planet]`` section."""
    pl = sc.planet
    omega = float(np.radians(pl.rate_dps)) if pl.rotating else 0.0
    shape = geodesy.EarthShape(pl.radius_m, geodesy.F_WGS84 if pl.shape == "wgs84" else 0.0, omega)
    wind = None
    if pl.wind == "steady":
        wind = functools.partial(_steady, w=tuple(pl.wind_ned_mps))
    elif pl.wind == "profile":
        wind = functools.partial(winds.profile_ned, alt_table_m=pl.wind_profile_alt_m,
                                 north_mps=pl.wind_profile_north_mps, east_mps=pl.wind_profile_east_mps)
    return sixdof.Environment(shape, GRAVITY[pl.gravity], ATMOSPHERE[pl.atmosphere], wind,
                              mu_m3ps2=pl.mu_m3ps2, j2_coef=pl.j2, j2_radius_m=pl.radius_m)


def launch_state(sc, env, vehicle) -> np.ndarray:
    """Lift-off state: at the site (geodetic), heading ``profile.azimuth_deg``, body x ``open_loop.initial_pitch_deg``
    above the horizontal, moving ``open_loop.initial_speed_mps`` along body x relative to the Earth, at rest
    relative to the pad in rotation (ω_b = the Earth rate in body axes)."""
    lat, lon = np.radians(sc.site.latitude_deg), np.radians(sc.site.longitude_deg)
    psi, th = np.radians(sc.profile.azimuth_deg), np.radians(sc.open_loop.initial_pitch_deg)
    T_ned2b = sixdof.T_ned2b_euler(psi, th, 0.0)
    v_ned = sc.open_loop.initial_speed_mps * T_ned2b[0]           # body x in NED
    w_ned = env.earth.omega_radps * np.array([np.cos(lat), 0.0, -np.sin(lat)])
    return sixdof.initial_state(lat, lon, sc.site.altitude_m, v_ned, (psi, th, 0.0), T_ned2b @ w_ned,
                                vehicle.m_liftoff_kg, env.earth)


def stage2_burnout_s(v1, coast_s: float) -> float:
    """Time of stage-2 depletion from the propulsion and mass tables alone (burns at constant mass flow)."""
    mdot1 = v1.prop.evaluate({"stg1firing": 1.0, "stg2firing": 0.0})["mdot"]
    mdot2 = v1.prop.evaluate({"stg1firing": 0.0, "stg2firing": 1.0})["mdot"]
    return float((v1.m_liftoff_kg - v1.m_stage1_burnout_kg) / mdot1 + coast_s
                 + (v1.m_stage2_ignition_kg - v1.m_stage2_burnout_kg) / mdot2)


#: how far below the pad altitude counts as having hit the ground (the flight is not valid after that)
GROUND_MARGIN_M = 1.0
PHASES = (("stage1_burnout", "stage1"), ("staging", "coast"), ("stage2_burnout", "stage2"))


def _check_ground(hist, res, pad_alt_m) -> None:
    """A named physical failure (cause, time, phase) if the vehicle goes below the pad: neither the NESC case
    nor the Walker stops a flight at the ground, so a lift-off attitude that points into it would otherwise
    fly on through the planet."""
    below = np.nonzero(hist["alt_m"] < pad_alt_m - GROUND_MARGIN_M)[0]
    if below.size:
        t = float(hist["t_s"][below[0]])
        phase = next((p for ev, p in PHASES if t <= res[f"t_{ev}_s"]), "orbit_coast")
        raise FlightFailed(f"the vehicle hit the ground (altitude {hist['alt_m'][below[0]]:.1f} m) at t = {t:.2f} s "
                           f"in phase {phase}")


@dataclass(frozen=True)
class OpenLoopFlight:
    summary: dict            # JSON-able (symascent nominal --json)
    history: dict            # name -> array over the sampled times (t_s first)


def _history(env, res) -> dict:
    """Sampled histories over every phase and the orbit coast: altitude, Earth-relative and inertial speed,
    dynamic pressure, Mach, angle of attack, mass."""
    parts = [(T, X) for _, T, X in res["phases"]] + [res["coast"]]
    T = np.concatenate([p[0] for p in parts])
    X = np.vstack([p[1] for p in parts])
    y = sixdof.evaluate_outputs(env, T, X)
    return {"t_s": T, "alt_m": y["alt_m"],
            "speed_mps": np.sqrt(y["v_north_mps"] ** 2 + y["v_east_mps"] ** 2 + y["v_down_mps"] ** 2),
            "inertial_speed_mps": np.linalg.norm(X[:, 3:6], axis=1),
            "qbar_pa": y["qbar_pa"], "mach": y["mach"], "alpha_rad": y["alpha_rad"], "m_kg": X[:, sixdof.MASS]}


def fly(sc) -> OpenLoopFlight:
    """Fly the scenario's NESC two-stage vehicle (``vehicle.*_tables``) open loop to ``open_loop.t_end_s``."""
    env = environment_of(sc)
    v = sc.vehicle
    files = {"aero": table_path(v.aero_tables), "inertia": table_path(v.mass_tables),
             "prop": table_path(v.propulsion_tables)}
    t_bo2 = stage2_burnout_s(twostage.TwoStage(twostage.LIFTOFF, files=files), sc.open_loop.coast_s)
    if sc.open_loop.t_end_s <= t_bo2:
        raise ConfigError(f"open_loop.t_end_s: {sc.open_loop.t_end_s:g} s ends the flight before its stage-2 burnout "
                          f"at {t_bo2:.3f} s")
    res = case17.fly_case17(env, sc.sim.dt_s, inertia_rate=sc.open_loop.inertia_rate,     # FlightFailed: named
                            t_end_s=sc.open_loop.t_end_s, files=files, coast_s=sc.open_loop.coast_s,
                            x0=lambda veh: launch_state(sc, env, veh))
    x = res["x_final"]
    oe = twostage.orbit_elements(x[0:3], x[3:6], sc.planet.mu_m3ps2, sc.planet.radius_m)
    hist = _history(env, res)
    _check_ground(hist, res, sc.site.altitude_m)
    k = int(np.argmax(hist["qbar_pa"]))
    summary = {"case": sc.meta.name, "vehicle": v.kind,
               "events": {"stage1_burnout_s": res["t_stage1_burnout_s"], "staging_s": res["t_staging_s"],
                          "stage2_burnout_s": res["t_stage2_burnout_s"], "end_s": float(res["t_end_s"])},
               "orbit": {"perigee_alt_m": float(oe["perigee_alt_m"]), "apogee_alt_m": float(oe["apogee_alt_m"]),
                         "inclination_deg": float(oe["inclination_deg"]), "sma_m": float(oe["sma_m"]),
                         "eccentricity": float(oe["ecc"])},
               "max_qbar_pa": float(hist["qbar_pa"][k]), "t_max_qbar_s": float(hist["t_s"][k]),
               "final_mass_kg": float(x[sixdof.MASS])}
    return OpenLoopFlight(summary, hist)
