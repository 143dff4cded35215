"""The planet environment of the closed-loop truth, selected by the scenario's ``[planet]`` section, and the
Gauss–Markov atmosphere dispersions (pure functions: floats, numpy and CasADi alike, through ``smath``).

* :func:`acceleration` — gravitational acceleration in the inertial frame for the selected model:
  ``point_mass`` / ``inverse_square`` (the same field, −μ r/|r|³, the expression of
  :func:`symascent.truth.models.gravity`, so that the lunar map is unchanged bit for bit) or ``j2`` (point
  mass plus the zonal J2 term about the inertial z axis, which is the planet's spin axis in every frame of
  docs/conventions.md, reference radius ``planet.radius_m``; :func:`symascent.truth.earth.gravity.j2`).
  μ is an argument, not part of :class:`GravitySpec`; the closed loop builds the spec with its model word
  and the J2 constants of its parameter input ``k`` (``pp.j2``, ``pp.radius_m``), so they are values of the
  compiled maps, not constants folded into them.
* :class:`AtmosphereDispersion` and :func:`dispersion_step` — first-order Gauss–Markov wind (north, east,
  down) and relative-density errors correlated in altitude (exact discretisation,
  :func:`symascent.truth.earth.winds.gm_step_altitude`), their state in the named layout
  :data:`DISPERSION` (not yet in the error catalogue ``truth/errors.py``: adding them there would change
  the lunar state layout); :func:`dispersed_air` and :func:`dispersed_wind` apply them to the
  dispersion-free models.  Parameters: ``errors.atmosphere.*`` (3σ, scaled by ``errors.scale``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symascent.math import smath as sm
from symascent.math.layout import Block, Layout
from symascent.truth import models
from symascent.truth.earth import atmosphere, gravity, winds

GRAVITY_MODELS = ("point_mass", "inverse_square", "j2")


@dataclass(frozen=True)
class GravitySpec:
    """Structure of the gravity model: its word and the J2 constants (unused by the point mass)."""
    model: str = "point_mass"
    j2: float = 0.0
    radius_m: float = 1.0


def gravity_spec(planet) -> GravitySpec:
    """The :class:`GravitySpec` of a scenario's ``planet`` section."""
    if planet.gravity not in GRAVITY_MODELS:
        raise ValueError(f"unknown gravity model {planet.gravity!r}")
    return GravitySpec(planet.gravity, float(planet.j2), float(planet.radius_m))


def acceleration(r_i, mu_m3ps2, spec: GravitySpec = GravitySpec()):
    """Gravitational acceleration (m/s², inertial) at ``r_i`` for the model of ``spec``."""
    if spec.model in ("point_mass", "inverse_square"):
        return models.gravity(r_i, mu_m3ps2)
    if spec.model == "j2":
        return gravity.j2(r_i, mu_m3ps2, spec.j2, spec.radius_m)
    raise ValueError(f"unknown gravity model {spec.model!r}")


# -- Gauss–Markov atmosphere dispersions ------------------------------------------------------------

#: the dispersion state: wind error (m/s, north-east-down) and relative density error (-)
DISPERSION = Layout([Block("d_wind_ned", 3), Block("d_density_rel", 1)])


@dataclass(frozen=True)
class AtmosphereDispersion:
    """1σ (steady-state) of the wind and relative-density errors and their correlation altitudes."""
    sigma_wind_ned_mps: tuple = (5.0, 5.0, 0.5)
    corr_alt_wind_m: float = 2000.0
    sigma_density_rel: float = 0.03
    corr_alt_density_m: float = 5000.0


def atmosphere_dispersion(errors) -> AtmosphereDispersion:
    """The 1σ parameters of a scenario's ``errors`` section (``errors.atmosphere`` 3σ × ``errors.scale``)."""
    a, k = errors.atmosphere, errors.scale / 3.0
    return AtmosphereDispersion(tuple(k * np.asarray(a.wind_mps, float)), a.wind_corr_alt_m,
                                k * a.density_rel, a.density_corr_alt_m)


def dispersion_step(d, xi, dalt_m, p: AtmosphereDispersion):
    """Advance the dispersion state ``d`` (layout :data:`DISPERSION`) over an altitude change ``dalt_m`` with
    unit white noise ``xi`` (same layout): each component x⁺ = e^{−|Δh|/L} x + σ √(1 − e^{−2|Δh|/L}) ξ."""
    w, r = DISPERSION.slice("d_wind_ned"), DISPERSION.slice("d_density_rel")
    dw, dr, xw, xr = d[w], d[r], xi[w], xi[r]
    wind = [winds.gm_step_altitude(dw[j], xw[j], dalt_m, p.corr_alt_wind_m, p.sigma_wind_ned_mps[j])
            for j in range(3)]
    rho = winds.gm_step_altitude(dr[0], xr[0], dalt_m, p.corr_alt_density_m, p.sigma_density_rel)
    return sm.vec(*wind, rho)


def dispersed_air(air: atmosphere.AirState, d) -> atmosphere.AirState:
    """The air with the density scaled by (1 + δρ/ρ); temperature, pressure and speed of sound are kept
    (the dispersion is of the density the aerodynamic loads see, not a different atmosphere)."""
    dr = d[DISPERSION.slice("d_density_rel")][0]
    return atmosphere.AirState(air.temperature_k, air.pressure_pa, air.density_kgpm3 * (1.0 + dr),
                               air.sound_speed_mps)


def dispersed_wind(wind_ned, d):
    """The wind (north-east-down, m/s) plus the wind error."""
    return wind_ned + d[DISPERSION.slice("d_wind_ned")]
