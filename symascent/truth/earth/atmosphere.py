"""Atmosphere models: US Standard Atmosphere 1976 (to 86 km, with an extension) and exponential.

US 1976 (NOAA/NASA/USAF, 1976, §1.2–1.3): below 86 km geometric altitude the temperature is
piecewise linear in *geopotential* altitude H = r0 z / (r0 + z) over seven layers; pressure follows
from the hydrostatic equation in each layer,

    gradient layer (L ≠ 0):  p = p_b (T_b / T)^(g0 M0 / (R* L)),   T = T_b + L (H − H_b)
    isothermal layer:        p = p_b exp(−g0 M0 (H − H_b) / (R* T_b)),

density from the ideal-gas law ρ = p M0 / (R* T) and the speed of sound a = √(γ R* T / M0).
The layer base pressures p_b are computed here from those equations (not tabulated), so the
profile is continuous across every boundary by construction.

Above H = 84.852 km (z ≈ 86 km) the 1976 standard switches to a different formulation
(molecular-weight change, diffusion).  We extend the top layer *isothermally* at T = 186.946 K
with the same hydrostatic law: it keeps T, p, ρ and a continuous at the boundary, the 1976 table
itself is isothermal (186.87 K) from 86 to 91 km, and density above 100 km is below 1e-6 kg/m³,
where drag on an ascent vehicle is negligible (documented in docs/earth.md).

Layer selection is an ``sm.if_else`` chain on H; each layer's formula is evaluated at H clamped
into that layer, so no branch ever produces NaN and the whole model is a smooth function of
altitude inside each layer (C⁰ in T, C¹ in p and ρ at the boundaries).
"""
from __future__ import annotations

from dataclasses import dataclass

from symascent.math import smath as sm

# US 1976 constants (Table 2 / §1.2 of the standard)
G0_MPS2 = 9.80665            # standard gravity
R_STAR = 8.31432e3           # universal gas constant, J/(kmol·K) (the 1976 value)
M0_KGPKMOL = 28.9644         # sea-level mean molecular weight, kg/kmol
R_AIR = R_STAR / M0_KGPKMOL  # specific gas constant, J/(kg·K)
GAMMA = 1.4                  # ratio of specific heats
R0_M = 6356766.0             # effective Earth radius for geopotential altitude
T0_K = 288.15
P0_PA = 101325.0

# layer base geopotential altitude (m) and lapse rate (K/m); last entry is the 84.852 km top
_H_B_M = (0.0, 11000.0, 20000.0, 32000.0, 47000.0, 51000.0, 71000.0, 84852.0)
_L_KPM = (-6.5e-3, 0.0, 1.0e-3, 2.8e-3, 0.0, -2.8e-3, -2.0e-3, 0.0)   # last: isothermal extension
_GMR = G0_MPS2 * M0_KGPKMOL / R_STAR   # g0 M0 / R*  (K/m)


def _layer_p(h, hb, tb, pb, lapse):
    """Temperature and pressure inside one layer (h already inside the layer)."""
    if lapse == 0.0:
        return tb + 0.0 * h, pb * sm.exp(-_GMR * (h - hb) / tb)
    t = tb + lapse * (h - hb)
    return t, pb * sm.exp(_GMR / lapse * sm.log(tb / t))


def _base_values():
    """(H_b, T_b, p_b) of every layer, integrated upward from sea level with floats."""
    out, tb, pb = [], T0_K, P0_PA
    for k, hb in enumerate(_H_B_M):
        out.append((hb, tb, pb))
        if k + 1 < len(_H_B_M):
            tb, pb = _layer_p(_H_B_M[k + 1], hb, tb, pb, _L_KPM[k])
            tb, pb = float(tb), float(pb)
    return tuple(out)


LAYERS = _base_values()   # ((H_b_m, T_b_K, p_b_Pa), ...) incl. the extension base at 84.852 km


@dataclass(frozen=True)
class AirState:
    temperature_k: object
    pressure_pa: object
    density_kgpm3: object
    sound_speed_mps: object


def geopotential_m(alt_m):
    """Geopotential altitude H (m') from geometric altitude z (m), US 1976 Eq. 18."""
    return R0_M * alt_m / (R0_M + alt_m)


def us76(alt_m) -> AirState:
    """US Standard Atmosphere 1976 at geometric altitude ``alt_m`` (float, numpy or CasADi).

    Valid from −5 km upward (the lowest layer is extended downward, as the standard does to
    −5 km); above 86 km the documented isothermal extension applies."""
    h = geopotential_m(alt_m)
    t_sel, p_sel = None, None
    for k in reversed(range(len(LAYERS))):
        hb, tb, pb = LAYERS[k]
        lo = hb if k > 0 else -1e5
        hk = sm.fmax(h, lo)
        if k + 1 < len(LAYERS):
            hk = sm.fmin(hk, LAYERS[k + 1][0])
        t_k, p_k = _layer_p(hk, hb, tb, pb, _L_KPM[k])
        if t_sel is None:
            t_sel, p_sel = t_k, p_k
        else:
            inside = h < LAYERS[k + 1][0]
            t_sel, p_sel = sm.if_else(inside, t_k, t_sel), sm.if_else(inside, p_k, p_sel)
    rho = p_sel / (R_AIR * t_sel)
    return AirState(t_sel, p_sel, rho, sm.sqrt(GAMMA * R_AIR * t_sel))


def exponential(alt_m, rho0_kgpm3=1.225, scale_height_m=7200.0, t_k=288.15) -> AirState:
    """Isothermal exponential atmosphere ρ = ρ0 exp(−h/H_s) (documented defaults: ρ0 = US 1976 sea
    level, H_s = 7.2 km, a compromise scale height: measured −27 % / +19 % of the US 1976 density
    from 0 to 40 km); temperature is constant and the pressure follows from the gas law."""
    rho = rho0_kgpm3 * sm.exp(-alt_m / scale_height_m)
    t = t_k + 0.0 * alt_m
    return AirState(t, rho * R_AIR * t, rho, sm.sqrt(GAMMA * R_AIR * t))


def top_of_standard_m() -> float:
    """Geometric altitude of the 84.852 km geopotential top of the US 1976 layers (≈ 86 km)."""
    hb = _H_B_M[-1]
    return R0_M * hb / (R0_M - hb)


__all__ = [
    "G0_MPS2",
    "GAMMA",
    "LAYERS",
    "R_AIR",
    "AirState",
    "exponential",
    "geopotential_m",
    "top_of_standard_m",
    "us76",
]
