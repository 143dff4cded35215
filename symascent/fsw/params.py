"""Flight-software constants: stored vehicle data, targets, profile and gains (SI)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symascent.config.geometry import geometry, plane_normal
from symascent.config.units import DEG


@dataclass(frozen=True)
class FswParams:
    mu_m3ps2: float
    omega_p_i: np.ndarray          # planet rate vector, inertial
    # stored vehicle data (nominal)
    thrust_n: float
    ve_mps: float                  # effective exhaust velocity Isp g0
    mdot_kgps: float
    wet_mass_kg: float
    dry_mass_kg: float
    inertia_wet_kgm2: np.ndarray
    inertia_dry_kgm2: np.ndarray
    # open-loop profile
    t_vr_s: float
    t_peg_s: float
    pitch_rad: float
    slew_ramp_s: float
    pad_T_g2b: np.ndarray
    pad_T_p2g: np.ndarray
    xi0: float
    slew_axis_b: np.ndarray        # eigenaxis of the pitch-over, body coordinates
    # PEG targets
    R_d_m: float
    V_d_mps: float
    gamma_d_rad: float
    iy_i: np.ndarray               # −(unit orbit normal)
    # PEG settings
    period_s: float
    cold_passes: int
    limiter_passes: int
    limiter_rad: float
    kepler_iters: int
    cold_angle_rad: float
    t_fc_s: float
    # gyro-noise-free nav/ filter model noise strengths are in the LinCov module


def fsw_params(sc) -> FswParams:
    v = sc.vehicle
    g = geometry(sc)
    ve = v.isp_s * v.g0_mps2
    h = plane_normal(sc.target.inclination_deg * DEG, sc.target.raan_deg * DEG)
    return FswParams(
        mu_m3ps2=sc.planet.mu_m3ps2, omega_p_i=g.omega_p_i,
        thrust_n=v.thrust_n, ve_mps=ve, mdot_kgps=v.thrust_n / ve,
        wet_mass_kg=v.wet_mass_kg, dry_mass_kg=v.dry_mass_kg,
        inertia_wet_kgm2=np.array(v.inertia_wet_kgm2), inertia_dry_kgm2=np.array(v.inertia_dry_kgm2),
        t_vr_s=sc.profile.vertical_rise_s, t_peg_s=sc.profile.peg_start_s,
        pitch_rad=sc.profile.pitch_angle_deg * DEG, slew_ramp_s=sc.profile.slew_ramp_s,
        pad_T_g2b=g.T_g2b, pad_T_p2g=g.T_p2g, xi0=g.xi0,
        slew_axis_b=np.array([0.0, -1.0, 0.0]),
        R_d_m=sc.planet.radius_m + sc.target.altitude_m, V_d_mps=sc.target.speed_mps,
        gamma_d_rad=sc.target.fpa_deg * DEG, iy_i=-h,
        period_s=sc.guidance.period_s, cold_passes=sc.guidance.cold_start_passes,
        limiter_passes=sc.guidance.limiter_passes, limiter_rad=sc.guidance.limiter_deg * DEG,
        kepler_iters=sc.guidance.kepler_iterations, cold_angle_rad=sc.guidance.cold_start_angle_deg * DEG,
        t_fc_s=sc.profile.fine_count_s,
    )
