"""The reference of every scenario key, rendered from the dataclasses of :mod:`symascent.config.scenario`
(name, type, default) and the table below (meaning, valid range); ``docs/scenario-keys.md`` is its output
(``python3 -m symascent.config.keys > docs/scenario-keys.md``; a test checks the committed file is current).
Units come from the key's suffix."""
from __future__ import annotations

import dataclasses
from typing import get_type_hints

from symascent.config.scenario import GEOMETRY_OPTIONS, Floats, Scenario, Vec3

#: key suffix → unit (longest suffix first when matching)
UNITS = {
    "_deg_rtsec": "deg/√s", "_mps_rtsec": "m/s/√s", "_n_rtsec": "N/√s", "_nm_rtsec": "N·m/√s",
    "_m3ps2": "m³/s²", "_kgm2": "kg·m²", "_radps2": "rad/s²", "_mps2": "m/s²", "_radps": "rad/s",
    "_mps": "m/s", "_dps": "deg/s", "_dph": "deg/h", "_deg": "deg", "_arcsec": "arcsec", "_ppm": "ppm",
    "_rad": "rad", "_ug": "µg", "_kg": "kg", "_nm": "N·m", "_n": "N", "_s": "s", "_m": "m",
}

#: dotted key → (meaning, valid range)
DOC = {
    "meta.name": ("case name used in outputs and file names; a file defaults to its own stem", "any"),
    "meta.description": ("free text recorded in the outputs", "any"),
    "planet.name": ("the planet; selects which environment models are allowed (\"moon\": the seed's, no "
                    "atmosphere; \"earth\": docs/earth.md), and checks planet.mu_m3ps2 and planet.radius_m "
                    "against it (within 10 %: the Moon's and the Earth's differ ×81 and ×3.7). Default the Moon, "
                    "so the lunar cases are unchanged", "moon, earth"),
    "planet.radius_m": ("spherical planet radius (the equatorial radius with planet.shape = \"wgs84\"); the "
                        "reference of altitudes", "> 0; within 10 % of planet.name's; 6378137 with wgs84"),
    "planet.rate_dps": ("planet rotation rate about the inertial z axis", "finite"),
    "planet.mu_m3ps2": ("gravitational parameter", "> 0; within 10 % of planet.name's"),
    "planet.rotating": ("the planet turns at planet.rate_dps (false: a fixed planet, as NESC case 04). Default "
                        "true: the seed's Moon turns", "true, false"),
    "planet.gravity": ("gravity model: \"point_mass\" (-μ r/r³, the seed's Eq. 3.8, default), "
                       "\"inverse_square\" (the NESC \"1/R²\" name of the same field), \"j2\" (point mass + "
                       "zonal J2 about the inertial z axis, reference radius planet.radius_m)",
                       "point_mass, inverse_square, j2"),
    "planet.j2": ("zonal coefficient J2 of the \"j2\" gravity model (WGS-84/NESC Earth: 1.08262668e-3). Default 0: "
                  "unused by the default point mass", "≥ 0; > 0 with gravity = j2"),
    "planet.shape": ("figure for geodetic latitude and altitude: \"sphere\" (radius planet.radius_m, default: the "
                     "seed's Moon) or \"wgs84\" (the Earth ellipsoid, f = 1/298.257223563)",
                     "sphere, wgs84 (planet.name = earth)"),
    "planet.atmosphere": ("atmosphere model: \"none\" (default: the Moon has none), \"us1976\" (US Standard "
                          "Atmosphere 1976), \"exponential\" (1.225 kg/m³, 7.2 km scale height)",
                          "none, us1976, exponential; none on the Moon"),
    "planet.wind": ("wind model: \"none\" (default, still air), \"steady\" (planet.wind_ned_mps), "
                    "\"profile\" (planet.wind_profile_*, linear in altitude)",
                    "none, steady, profile; needs an atmosphere"),
    "planet.wind_ned_mps": ("steady wind: velocity of the air w.r.t. the surface, north, east, down (a wind "
                            "from the west is +east). Default still air", "finite"),
    "planet.wind_profile_alt_m": ("profile wind: altitudes of the table (held constant outside). Default empty: "
                                  "no profile", "increasing, ≥ 2 entries with wind = profile"),
    "planet.wind_profile_north_mps": ("profile wind: air velocity north at those altitudes",
                                      "one per altitude"),
    "planet.wind_profile_east_mps": ("profile wind: air velocity east at those altitudes", "one per altitude"),
    "site.latitude_deg": ("pad latitude (planetocentric)", "[-90, 90]; within the plane's highest latitude "
                          "(inclination, or 180 - inclination if retrograde)"),
    "site.longitude_deg": ("pad longitude, east positive", "finite"),
    "site.altitude_m": ("pad altitude above the spherical radius", "> -planet.radius_m"),
    "site.rotation_angle_deg": ("planet rotation angle Ξ at lift-off (inertial frame = planet frame at Ξ = 0); "
                                "\"first_opportunity\": the smallest Ξ in [0, 360) that puts the pad in the "
                                "target plane on a pass of direction site.opportunity", "finite or the word"),
    "site.opportunity": ("pass direction used by \"first_opportunity\": the orbit moves north (argument of "
                         "latitude in (-90, 90)) or south over the pad", "northerly, southerly"),
    "site.plane_tolerance_m": ("warn when an explicit geometry leaves the pad farther than this off the target "
                               "plane at lift-off. Measured on the baseline: 316 m off gives a RAAN insertion "
                               "error of 1.4e-4 deg, beyond Table 6.1's 1e-4 deg, while the baseline's own 5 m "
                               "gives 5e-5 deg; 100 m keeps the added plane error near 3e-5 deg. A wrong "
                               "latitude or rotation angle puts the pad hundreds of km off", "> 0"),
    "vehicle.wet_mass_kg": ("mass at lift-off", "> 0"),
    "vehicle.dry_mass_kg": ("mass with the propellant spent", "(0, wet mass)"),
    "vehicle.inertia_wet_kgm2": ("principal moments of inertia (body x, y, z) at lift-off", "each > 0"),
    "vehicle.inertia_dry_kgm2": ("principal moments of inertia at burnout (interpolated linearly in mass)",
                                 "each > 0"),
    "vehicle.thrust_n": ("main-engine thrust along body x", "> 0; thrust-to-weight at lift-off > 1"),
    "vehicle.isp_s": ("specific impulse", "> 0"),
    "vehicle.g0_mps2": ("standard gravity of the mass-flow law ṁ = T / (Isp g0)", "> 0"),
    "vehicle.kind": ("\"lunar_single_stage\": the seed's closed-loop GN&C vehicle (the keys above; every command). "
                     "\"nesc_two_stage\": the NESC case-17 DAVE-ML rocket, open loop (vehicle.*_tables, "
                     "open_loop.*; symascent nominal only; the keys above are not used)",
                     "lunar_single_stage, nesc_two_stage"),
    "vehicle.aero_tables": ("DAVE-ML aerodynamic model; a relative path is looked up in symascent/data/nesc/models "
                            "(or $SYMASCENT_NESC_DIR/models). Default \"\": no aerodynamics (the vacuum lunar "
                            "vehicle)", "an existing file; required with an atmosphere"),
    "vehicle.mass_tables": ("DAVE-ML mass-properties model (nesc_two_stage), looked up as vehicle.aero_tables",
                            "an existing file; required for nesc_two_stage"),
    "vehicle.propulsion_tables": ("DAVE-ML propulsion model (nesc_two_stage), looked up as vehicle.aero_tables",
                                  "an existing file; required for nesc_two_stage"),
    "target.altitude_m": ("insertion altitude above the spherical radius", "> 0"),
    "target.speed_mps": ("inertial insertion speed", "> 0"),
    "target.fpa_deg": ("insertion flight-path angle", "(-90, 90)"),
    "target.inclination_deg": ("target-plane inclination", "[0, 180]; the plane must reach the pad latitude"),
    "target.raan_deg": ("target-plane right ascension of the ascending node (inertial frame)", "finite"),
    "profile.vertical_rise_s": ("end of the vertical rise", "> 0, whole sim.dt_s steps"),
    "profile.peg_start_s": ("end of the pitch-over; PEG engaged", "> vertical rise, whole sim.dt_s steps"),
    "profile.pitch_angle_deg": ("pitch-over eigenaxis slew angle from the vertical", "finite"),
    "profile.azimuth_deg": ("heading of the pitch plane, from north through east; \"in_plane\": the heading of "
                            "the target plane's motion at the pad", "finite or the word"),
    "profile.slew_ramp_s": ("acceleration/deceleration time of the trapezoidal pitch-over rate profile",
                            "> 0, two ramps within the pitch-over"),
    "profile.fine_count_s": ("PEG hands over to fine count when the time-to-go reaches this", "> 0"),
    "guidance.period_s": ("PEG call period", "> 0, whole sim.dt_s steps"),
    "guidance.cold_start_passes": ("PEG passes on the frozen state at engagement", "≥ 1"),
    "guidance.limiter_passes": ("of those, passes with the smooth λ̇ limiter", "[0, cold_start_passes]"),
    "guidance.limiter_deg": ("limit on K·abs(λ̇) in the limited passes", "> 0"),
    "guidance.kepler_iterations": ("unrolled Newton steps of the coast-arc Kepler solve", "≥ 1"),
    "guidance.cold_start_angle_deg": ("prograde guess of the cutoff position", "finite"),
    "control.natural_freq_radps": ("attitude-control natural frequency ω (Rose 2012 Eqs. 3.114-3.115)", "> 0"),
    "control.damping": ("attitude-control damping ratio ζ", "> 0"),
    "sim.dt_s": ("step of the discrete map (control and navigation rate); the RK4 step of an open-loop vehicle",
                 "> 0"),
    "sim.t_max_s": ("the flight fails if MECO has not happened by then", "> 0"),
    "sim.max_body_rate_dps": ("the flight fails (attitude diverged) when the true body rate exceeds this", "> 0"),
    "open_loop.initial_pitch_deg": ("nesc_two_stage: body x above the local horizontal at lift-off (heading "
                                    "profile.azimuth_deg). Default NESC case 17's 55.220", "(-90, 90]"),
    "open_loop.initial_speed_mps": ("nesc_two_stage: Earth-relative speed along body x at lift-off. Default NESC "
                                    "case 17's 0.1 ft/s", "≥ 0"),
    "open_loop.coast_s": ("nesc_two_stage: coast from stage-1 depletion to staging. Default NESC case 17's",
                          "≥ 0"),
    "open_loop.t_end_s": ("nesc_two_stage: end of the flight. Default 200 s, where the NESC tools' histories end",
                          "> 0"),
    "open_loop.inertia_rate": ("nesc_two_stage: integrate d(Jω)/dt = M (adds -J̇ω) instead of J ω̇ = M - ω × Jω. "
                               "Default false: the NESC model defines no J̇ω term (docs/earth.md §10)",
                               "true, false"),
    "errors.scale": ("multiplies every 3σ below (high_cost 0.1, low_cost 10)", "≥ 0"),
    "errors.initial.position_north_m": ("3σ initial true-position dispersion, north (Rose 2012 Table 7.1)", "≥ 0"),
    "errors.initial.position_east_m": ("3σ initial true-position dispersion, east", "≥ 0"),
    "errors.initial.position_down_m": ("3σ initial true-position dispersion, down", "≥ 0"),
    "errors.initial.attitude_deg": ("3σ initial true-attitude dispersion per axis", "each ≥ 0"),
    "errors.initial.mass_kg": ("3σ lift-off mass dispersion", "≥ 0"),
    "errors.knowledge.position_north_m": ("3σ initial navigation position error, north (Rose 2012 Table 7.2)",
                                          "≥ 0"),
    "errors.knowledge.position_east_m": ("3σ initial navigation position error, east", "≥ 0"),
    "errors.knowledge.position_down_m": ("3σ initial navigation position error, down", "≥ 0"),
    "errors.knowledge.attitude_deg": ("3σ initial navigation attitude error per axis", "each ≥ 0"),
    "errors.slosh.frequency_radps": ("slosh frequency", "≥ 0"),
    "errors.slosh.translational_mps2": ("3σ translational slosh amplitudes c1, c2 per axis", "≥ 0"),
    "errors.slosh.rotational_radps2": ("3σ rotational slosh amplitudes d1, d2 per axis", "≥ 0"),
    "errors.thruster.misalignment_tau_s": ("correlation time of the thrust misalignment", "> 0"),
    "sensors.gate_sigma": ("residual gate of the navigation filter: a measurement with any residual component "
                           "beyond this many σ of its predicted innovation is rejected (and counted)", "> 0"),
    "sensors.monte_carlo_filter": ("the Monte Carlo's navigation filter gains: \"own\", each sample's filter "
                                   "covariance P̂ (updated by its own measurements and gate; propagated between "
                                   "updates with the nominal's transition matrices), or \"nominal\", the nominal's "
                                   "P̂ for every sample (LinCov's assumption)", "own, nominal"),
    "sensors.gate_recovery_after": ("gate recovery of the navigation filter: after this many consecutive fixes of a "
                                    "sensor with a residual component rejected by the gate, that component of the "
                                    "next delivered fix is used without the gate (a forced acceptance, counted) and "
                                    "its count restarts; 0: never (a filter whose estimate left the gate stays locked "
                                    "out). Default 1: an isolated rejection stands, a component is never rejected "
                                    "twice in a row (with Gaussian residuals a 3σ gate rejects two in a row with "
                                    "probability 7e-6; the first tracker fixes, at 1 and 2 s, must recover before the "
                                    "pitch-over's blanking: docs/models.md §3.6)", "whole number ≥ 0"),
    "sensors.star_tracker.enabled": ("star tracker on (attitude fixes for the navigation filter)", "true, false"),
    "sensors.star_tracker.period_s": ("time between star-tracker fixes", "> 0, whole sim.dt_s steps"),
    "sensors.star_tracker.max_rate_dps": ("no fix while the true body rate exceeds this (star smearing; chosen: the "
                                          "full-accuracy tracking limit of current trackers is a few deg/s)", "> 0"),
    "sensors.star_tracker.boresight_b": ("boresight direction in body axes (tracker z); body y is normal to the "
                                         "pitch plane and stays horizontal through the ascent", "non-zero"),
    "sensors.star_tracker.noise_cross_arcsec": ("3σ white noise about each cross-boresight axis (1σ 5 arcsec, "
                                                "issue 12; docs/models.md)", "≥ 0"),
    "sensors.star_tracker.noise_boresight_arcsec": ("3σ white noise about the boresight (1σ 70 arcsec, issue 12: "
                                                    "roll about the boresight is the weak axis)", "≥ 0"),
    "sensors.star_tracker.bias_arcsec": ("3σ slowly varying (thermo-elastic) error per tracker axis (chosen, 1σ "
                                         "of the order of the cross-boresight noise)", "≥ 0"),
    "sensors.star_tracker.bias_tau_s": ("correlation time of that error (chosen: a thermal time scale)", "> 0"),
    "sensors.star_tracker.misalignment_arcsec": ("3σ mounting misalignment to the IMU per body axis (chosen equal to "
                                                 "the IMU misalignment of Rose 2012 Table 7.1)", "≥ 0"),
    "sensors.star_tracker.tau_s": ("correlation time of the misalignment (a random constant)", "> 0"),
    "sensors.beacon.enabled": ("pad beacon on (two-way range and range rate to a transponder at the pad)",
                               "true, false"),
    "sensors.beacon.period_s": ("time between beacon measurements", "> 0, whole sim.dt_s steps"),
    "sensors.beacon.elevation_mask_deg": ("no measurement while the vehicle is below this elevation seen from the "
                                          "pad (geometry ends the schedule; chosen, a usual ground-station mask)",
                                          "[0, 90)"),
    "sensors.beacon.min_range_m": ("the filter uses no beacon fix while its predicted range from the pad is "
                                   "shorter (geometry: near the pad the range is of the order of the position "
                                   "knowledge error and the linearised update does not hold; docs/models.md §3.6)",
                                   "≥ 0"),
    "sensors.beacon.range_noise_m": ("3σ two-way range noise (1σ 1 m, issue 12)", "≥ 0"),
    "sensors.beacon.range_rate_noise_mps": ("3σ two-way range-rate noise (1σ 1 mm/s, issue 12)", "≥ 0"),
    "sensors.beacon.range_bias_m": ("3σ range bias (transponder-delay calibration residual; chosen equal to the "
                                    "noise)", "≥ 0"),
    "sensors.beacon.range_rate_bias_mps": ("3σ range-rate bias (reference-oscillator offset; chosen equal to the "
                                           "noise)", "≥ 0"),
    "sensors.beacon.tau_s": ("correlation time of the beacon biases (random constants)", "> 0"),
    "sensors.altimeter.enabled": ("laser altimeter on (height above the reference sphere)", "true, false"),
    "sensors.altimeter.period_s": ("time between altimeter measurements", "> 0, whole sim.dt_s steps"),
    "sensors.altimeter.max_range_m": ("no return above this height (chosen, landing-lidar class)", "> 0"),
    "sensors.altimeter.noise_m": ("3σ range noise (chosen, 1σ 0.5 m)", "≥ 0"),
    "sensors.altimeter.scale_factor_ppm": ("3σ scale-factor error (chosen, 1σ 0.1 %)", "≥ 0"),
    "sensors.altimeter.tau_s": ("correlation time of the scale factor (a random constant)", "> 0"),
    "errors.atmosphere.wind_mps": ("3σ Gauss-Markov wind error north, east, down (truth/environment.py; an Earth "
                                   "atmosphere only, not yet an error state of the map). Default 1σ 5, 5, 0.5 m/s: "
                                   "placeholders until a range wind database is adopted (docs/earth.md §4)",
                                   "each ≥ 0"),
    "errors.atmosphere.wind_corr_alt_m": ("correlation altitude of the wind error. Default 2 km: the order of the "
                                          "thickness of jet-stream shear layers", "> 0"),
    "errors.atmosphere.density_rel": ("3σ Gauss-Markov relative density error. Default 1σ 3 %: the order of "
                                      "seasonal and diurnal departures from US 1976 below 30 km", "≥ 0"),
    "errors.atmosphere.density_corr_alt_m": ("correlation altitude of the density error. Default 5 km", "> 0"),
}

#: meanings shared by the sensor/actuator groups (errors.gyro, .accelerometer, .thruster, .acs; Table 7.1)
GROUP_DOC = {
    "scale_factor_ppm": ("3σ scale-factor error", "≥ 0"),
    "misalignment_arcsec": ("3σ misalignment (orthogonal and non-orthogonal, per axis)", "≥ 0"),
    "misalignment_rad": ("3σ misalignment", "≥ 0"),
    "bias_dph": ("3σ bias", "≥ 0"), "bias_ug": ("3σ bias", "≥ 0"), "bias_nm": ("3σ bias", "≥ 0"),
    "bias_n": ("3σ bias per body axis", "each ≥ 0"),
    "noise_deg_rtsec": ("angle random walk (3σ)", "≥ 0"),
    "noise_mps_rtsec": ("velocity random walk (3σ)", "≥ 0"),
    "noise_n_rtsec": ("white force noise (3σ)", "≥ 0"), "noise_nm_rtsec": ("white torque noise (3σ)", "≥ 0"),
    "tau_s": ("correlation time of the first-order Gauss-Markov errors", "> 0"),
}

GROUP_NAMES = {"gyro": "gyro", "accelerometer": "accelerometer", "thruster": "main-engine thrust",
               "acs": "attitude-control torque", "slosh": "propellant slosh"}


def unit(name: str) -> str:
    for suf in sorted(UNITS, key=len, reverse=True):
        if name.endswith(suf):
            return UNITS[suf]
    return "-"


def rows() -> list[dict]:
    """One row per scenario key: key, type, unit, default, meaning, range."""
    out = []

    def walk(cls, prefix, inst):
        hints = get_type_hints(cls)
        for f in dataclasses.fields(cls):
            t, key, val = hints[f.name], prefix + f.name, getattr(inst, f.name)
            if dataclasses.is_dataclass(t):
                walk(t, key + ".", val)
                continue
            tname = "3 numbers" if t == Vec3 else "list of numbers" if t == Floats else (
                "true or false" if t is bool else t.__name__)
            if key in GEOMETRY_OPTIONS:
                tname += f' or "{GEOMETRY_OPTIONS[key]}"'
            if key in DOC:
                meaning, rng = DOC[key]
            else:
                group = prefix.split(".")[-2]
                meaning, rng = GROUP_DOC[f.name]
                meaning = f"{GROUP_NAMES.get(group, group)}: {meaning}"
            default = list(val) if isinstance(val, tuple) else val
            out.append({"key": key, "type": tname, "unit": unit(f.name), "default": default,
                        "meaning": meaning, "range": rng})

    walk(Scenario, "", Scenario())
    return out


def render() -> str:
    """``docs/scenario-keys.md``."""
    lines = ["# Scenario keys", "",
             "Every key of a scenario file (TOML) and of `--set KEY=VALUE`. Generated from the configuration "
             "dataclasses by `python3 -m symascent.config.keys > docs/scenario-keys.md`; do not edit by hand "
             "(a test checks this file is current). Defaults are those of the dataclasses, which equal the "
             "built-in `baseline` case except for `meta`. Every number must be finite; a value outside its "
             "range is bad input (exit status 2, one line naming the key). The sensor and actuator 3σ "
             "values are those of Rose (2012) Tables 7.1-7.2.", "",
             "| key | type | unit | default | meaning | valid range |", "|---|---|---|---|---|---|"]
    for r in rows():
        d = r["default"]
        d = f'"{d}"' if isinstance(d, str) else str(d).lower() if isinstance(d, bool) else str(d)
        lines.append(f"| `{r['key']}` | {r['type']} | {r['unit']} | {d} | {r['meaning']} | {r['range']} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # pragma: no cover
    print(render(), end="")
