"""Checks of the scenario's planet models, vehicle kind and tables, and open-loop flight (docs/earth.md §11).

The option words of ``planet.*`` and ``vehicle.kind`` are listed here once; :func:`check_environment` is
called by :func:`symascent.config.scenario.build` and raises :class:`~symascent.config.scenario.ConfigError`
naming the key at fault.  The defaults (``moon``, ``point_mass``, ``sphere``, no atmosphere, no wind, the
lunar single-stage vehicle) are the seed's Moon, so the lunar cases are unchanged.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

from symascent.config.scenario import ConfigError

PLANETS = ("moon", "earth")
GRAVITY_MODELS = ("point_mass", "inverse_square", "j2")
SHAPES = ("sphere", "wgs84")
ATMOSPHERES = ("none", "us1976", "exponential")
WINDS = ("none", "steady", "profile")
VEHICLE_KINDS = ("lunar_single_stage", "nesc_two_stage")
#: the closed-loop GN&C vehicle (nominal, lincov, montecarlo, …); the others fly open loop (nominal only)
CLOSED_LOOP_KIND = "lunar_single_stage"
WGS84_A_M = 6378137.0                     # the wgs84 shape's equatorial radius (truth.earth.geodesy)
#: planet.name -> (μ m³/s², mean radius m): planet.mu_m3ps2 and planet.radius_m must lie within
#: CONSTANTS_TOLERANCE of them, so that a name and another planet's constants (μ differs ×81, the radius
#: ×3.7 between the Moon and the Earth) are caught, while variations for a study stay possible
PLANET_CONSTANTS = {"moon": (4.9028e12, 1737.4e3), "earth": (3.986004418e14, 6371.0e3)}
CONSTANTS_TOLERANCE = 0.1
#: where a relative ``vehicle.*_tables`` path is looked up: the NESC model folder (as truth.earth.nesc.NESC_DIR)
TABLES_DIR = Path(os.environ.get("SYMASCENT_NESC_DIR", Path(__file__).resolve().parents[1] / "data" / "nesc")) \
    / "models"


def table_path(value: str) -> Path:
    """The file of a ``vehicle.*_tables`` value: an absolute path as given, a relative one in :data:`TABLES_DIR`."""
    p = Path(value)
    return p if p.is_absolute() else TABLES_DIR / p


def _one_of(key: str, value: str, options: tuple) -> None:
    if value not in options:
        raise ConfigError(f"{key}: unknown model {value!r} (known: {', '.join(options)})")


def _check_planet(pl) -> None:
    _one_of("planet.name", pl.name, PLANETS)
    _one_of("planet.gravity", pl.gravity, GRAVITY_MODELS)
    _one_of("planet.shape", pl.shape, SHAPES)
    _one_of("planet.atmosphere", pl.atmosphere, ATMOSPHERES)
    _one_of("planet.wind", pl.wind, WINDS)
    if not (math.isfinite(pl.j2) and pl.j2 >= 0):
        raise ConfigError(f"planet.j2: must be non-negative, got {pl.j2!r}")
    if pl.gravity == "j2" and pl.j2 == 0:
        raise ConfigError("planet.j2: the \"j2\" gravity model needs the planet's J2 (> 0), got 0")
    if pl.shape == "wgs84":
        if pl.name != "earth":
            raise ConfigError(f"planet.shape: \"wgs84\" is the Earth's ellipsoid, but planet.name = {pl.name!r}")
        if pl.radius_m != WGS84_A_M:
            raise ConfigError(f"planet.radius_m: the wgs84 shape has the equatorial radius {WGS84_A_M:.0f} m, "
                              f"got {pl.radius_m!r}")
    if pl.name == "moon" and pl.atmosphere != "none":
        raise ConfigError(f"planet.atmosphere: the Moon has no atmosphere (got {pl.atmosphere!r}); "
                          f"use \"none\" or planet.name = \"earth\"")
    for key, value, ref in (("mu_m3ps2", pl.mu_m3ps2, PLANET_CONSTANTS[pl.name][0]),
                            ("radius_m", pl.radius_m, PLANET_CONSTANTS[pl.name][1])):
        if abs(value / ref - 1.0) > CONSTANTS_TOLERANCE:
            raise ConfigError(f"planet.{key}: {value:g} is more than {100 * CONSTANTS_TOLERANCE:g} % off the "
                              f"{pl.name}'s {ref:g} (planet.name = {pl.name!r}): another planet's constant?")
    if pl.wind != "none" and pl.atmosphere == "none":
        raise ConfigError(f"planet.wind: a wind ({pl.wind!r}) needs an atmosphere (planet.atmosphere is \"none\")")
    if pl.wind == "profile":
        alt = pl.wind_profile_alt_m
        if len(alt) < 2:
            raise ConfigError(f"planet.wind_profile_alt_m: a profile wind needs at least 2 altitudes, got {list(alt)}")
        if any(b <= a for a, b in zip(alt, alt[1:])):
            raise ConfigError(f"planet.wind_profile_alt_m: altitudes must increase, got {list(alt)}")
        for key in ("wind_profile_north_mps", "wind_profile_east_mps"):
            if len(getattr(pl, key)) != len(alt):
                raise ConfigError(f"planet.{key}: needs one value per planet.wind_profile_alt_m entry "
                                  f"({len(alt)}), got {len(getattr(pl, key))}")


def _check_vehicle(sc) -> None:
    v, pl = sc.vehicle, sc.planet
    _one_of("vehicle.kind", v.kind, VEHICLE_KINDS)
    if pl.atmosphere != "none" and not v.aero_tables:
        raise ConfigError(f"vehicle.aero_tables: a flight in an atmosphere (planet.atmosphere = {pl.atmosphere!r}) "
                          f"needs the vehicle's aerodynamic tables (a DAVE-ML file)")
    needed = ("aero_tables", "mass_tables", "propulsion_tables") if v.kind == "nesc_two_stage" else ()
    for key in needed:
        if not getattr(v, key):
            raise ConfigError(f"vehicle.{key}: the {v.kind} vehicle needs its DAVE-ML file")
    for key in ("aero_tables", "mass_tables", "propulsion_tables"):
        value = getattr(v, key)
        if value and not table_path(value).is_file():
            raise ConfigError(f"vehicle.{key}: no such file {str(table_path(value))!r}")
    if v.kind == CLOSED_LOOP_KIND and pl.atmosphere != "none":
        raise ConfigError(f"planet.atmosphere: the closed-loop {CLOSED_LOOP_KIND} vehicle has no aerodynamics "
                          f"model yet; it flies without an atmosphere (\"none\"), got {pl.atmosphere!r}")


def _check_open_loop(ol) -> None:
    if not -90 < ol.initial_pitch_deg <= 90:
        raise ConfigError(f"open_loop.initial_pitch_deg: must be within (-90, 90], got {ol.initial_pitch_deg}")
    for key in ("initial_speed_mps", "coast_s"):
        if getattr(ol, key) < 0:
            raise ConfigError(f"open_loop.{key}: must be non-negative, got {getattr(ol, key)}")
    if ol.t_end_s <= 0:
        raise ConfigError(f"open_loop.t_end_s: must be positive, got {ol.t_end_s}")


def check_environment(sc) -> None:
    """Every check of ``planet.*`` (model names and their cross-key rules), ``vehicle.kind`` and its tables,
    and ``open_loop.*``; one line naming the key."""
    _check_planet(sc.planet)
    _check_vehicle(sc)
    _check_open_loop(sc.open_loop)


def require_closed_loop(sc, command: str) -> None:
    """Bad input when a closed-loop command is asked to fly a vehicle that only flies open loop."""
    if sc.vehicle.kind != CLOSED_LOOP_KIND:
        raise ConfigError(f"vehicle.kind: '{command}' flies the closed-loop {CLOSED_LOOP_KIND} vehicle only, "
                          f"got {sc.vehicle.kind!r} (its nominal: symascent nominal)")
