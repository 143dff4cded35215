"""Wind models in local north-east-down axes (m/s) and Gauss–Markov dispersion processes.

Sign convention: a wind vector is the *velocity of the air mass* relative to the Earth, in NED.
A "wind from due west" at 20 ft/s is v_wind_ned = [0, +20 ft/s, 0].  The air-relative velocity is
v_air = v_earth_relative − v_wind (design notes §8).  This is what the NESC data shows: in case 07
the t = 0 aerodynamic side force on the sphere at rest is +east, and in case 08 it is +east at
30 000 ft (wind +70 ft/s toward east) with magnitude ½ρ(70 ft/s)² C_D S.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symascent.math import smath as sm
from symascent.truth.earth.units import FT_M


def steady_ned(v_wind_ned_mps, alt_m=None):
    """Constant wind (the altitude argument is accepted for a common signature and ignored)."""
    return v_wind_ned_mps


def linear_profile(alt_m, alt_table_m, value_table):
    """Piecewise-linear interpolation in altitude, held constant outside the table (C⁰, exact):
    v(h) = v_0 + Σ_k s_k (clamp(h, h_k, h_{k+1}) − h_k), s_k the slope of segment k."""
    h_tab = [float(x) for x in alt_table_m]
    v_tab = [float(x) for x in value_table]
    out = v_tab[0] + 0.0 * alt_m
    for k in range(len(h_tab) - 1):
        slope = (v_tab[k + 1] - v_tab[k]) / (h_tab[k + 1] - h_tab[k])
        out = out + slope * (sm.fmin(sm.fmax(alt_m, h_tab[k]), h_tab[k + 1]) - h_tab[k])
    return out


def profile_ned(alt_m, alt_table_m, north_mps, east_mps, down_mps=None):
    """Wind vector from per-axis altitude profiles (linear in altitude)."""
    down = down_mps if down_mps is not None else [0.0] * len(alt_table_m)
    return sm.vec(linear_profile(alt_m, alt_table_m, north_mps),
                  linear_profile(alt_m, alt_table_m, east_mps),
                  linear_profile(alt_m, alt_table_m, down))


NESC08_ALT_M = (0.0, 30000.0 * FT_M)
NESC08_EAST_MPS = (-20.0 * FT_M, 70.0 * FT_M)


def nesc08_shear_ned(alt_m):
    """NESC case 08: eastward air velocity −20 ft/s at 0 ft to +70 ft/s at 30 000 ft, linear."""
    return profile_ned(alt_m, NESC08_ALT_M, (0.0, 0.0), NESC08_EAST_MPS)


# -- first-order Gauss–Markov dispersions ------------------------------------------------------

def gm_step(x, xi, h_s, tau_s, sigma):
    """Exact discretisation of ẋ = −x/τ + w over h: x⁺ = e^{−h/τ} x + σ√(1−e^{−2h/τ}) ξ, ξ ~ N(0,1),
    σ the steady-state standard deviation.  Works per axis on vectors (τ, σ broadcast)."""
    phi = sm.exp(-h_s / tau_s)
    return phi * x + sigma * sm.sqrt(1.0 - phi * phi) * xi


def gm_step_altitude(x, xi, dalt_m, corr_alt_m, sigma):
    """Same process correlated in altitude: the "time" is |Δh|/L, L the correlation altitude."""
    d = sm.sqrt(dalt_m * dalt_m + 1e-30)   # |Δh|, smooth (the 1e-30 m² only guards Δh = 0 AD)
    phi = sm.exp(-d / corr_alt_m)
    return phi * x + sigma * sm.sqrt(1.0 - phi * phi) * xi


@dataclass(frozen=True)
class WindDensityDispersion:
    """Parameters of the wind and density Gauss–Markov error states (1σ, steady state).

    Defaults are chosen (docs/earth.md §5): 5 m/s horizontal and 0.5 m/s vertical wind, 2 km
    correlation altitude (order of the scale of the jet-stream shear layers); density 3 % with
    a 5 km correlation altitude (typical of seasonal/diurnal departures from US 1976 below 30 km)."""
    sigma_wind_ned_mps: tuple = (5.0, 5.0, 0.5)
    corr_alt_wind_m: float = 2000.0
    sigma_density_rel: float = 0.03
    corr_alt_density_m: float = 5000.0

    def step(self, dwind_ned, drho_rel, xi4, dalt_m):
        """Advance the 3 wind and 1 relative-density error states over an altitude change."""
        s = np.asarray(self.sigma_wind_ned_mps, dtype=float)
        w = sm.vec(*[gm_step_altitude(dwind_ned[k], xi4[k], dalt_m, self.corr_alt_wind_m, s[k])
                     for k in range(3)])
        r = gm_step_altitude(drho_rel, xi4[3], dalt_m, self.corr_alt_density_m,
                             self.sigma_density_rel)
        return w, r
