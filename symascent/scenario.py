"""Scenario → SI model parameters (the unit edge) and launch geometry.

Everything downstream of this module is SI (m, s, kg, rad, N).  The error catalogue (which
Gauss–Markov error parameters exist, their 1σ and time constants, which white noises drive the
plant and sensors) is defined here once; the state layout, the initial covariance, the Monte Carlo
sampler and the error budget all derive from it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import Scenario
from . import quaternion as qt

DEG = np.pi / 180.0
ARCSEC = DEG / 3600.0
PPM = 1e-6


@dataclass(frozen=True)
class ErrorState:
    """A block of Gauss–Markov error parameters (seed §3.1.5)."""
    name: str
    group: str            # budget group, e.g. "gyro.scale_factor"
    sigma: np.ndarray     # 1σ per component, SI
    tau_s: float

    @property
    def size(self) -> int:
        return len(self.sigma)


@dataclass(frozen=True)
class WhiteNoise:
    """A white-noise input held over a step: w_k ~ N(0, psd/dt) (design note §1)."""
    name: str
    group: str
    psd: np.ndarray       # power spectral density per component, SI


def error_states(sc: Scenario) -> list[ErrorState]:
    """Truth error parameters p of Tables 7.1 in state order (1σ, SI, scaled by errors.scale)."""
    e = sc.errors
    k = e.scale / 3.0
    g0 = sc.vehicle.g0_mps2
    one = np.ones(3)
    out = [
        ErrorState("gyro_sf", "gyro.scale_factor", k * e.gyro.scale_factor_ppm * PPM * one, e.gyro.tau_s),
        ErrorState("gyro_nonortho", "gyro.misalignment", k * e.gyro.misalignment_arcsec * ARCSEC * np.ones(6), e.gyro.tau_s),
        ErrorState("gyro_ortho", "gyro.misalignment", k * e.gyro.misalignment_arcsec * ARCSEC * one, e.gyro.tau_s),
        ErrorState("gyro_bias", "gyro.bias", k * e.gyro.bias_dph * DEG / 3600.0 * one, e.gyro.tau_s),
        ErrorState("acc_sf", "accelerometer.scale_factor", k * e.accelerometer.scale_factor_ppm * PPM * one, e.accelerometer.tau_s),
        ErrorState("acc_nonortho", "accelerometer.misalignment", k * e.accelerometer.misalignment_arcsec * ARCSEC * np.ones(6), e.accelerometer.tau_s),
        ErrorState("acc_ortho", "accelerometer.misalignment", k * e.accelerometer.misalignment_arcsec * ARCSEC * one, e.accelerometer.tau_s),
        ErrorState("acc_bias", "accelerometer.bias", k * e.accelerometer.bias_ug * 1e-6 * g0 * one, e.accelerometer.tau_s),
        ErrorState("thr_sf", "thruster.scale_factor", k * e.thruster.scale_factor_ppm * PPM * one, e.thruster.tau_s),
        ErrorState("thr_ma", "thruster.misalignment", k * e.thruster.misalignment_rad * one, e.thruster.misalignment_tau_s),
        ErrorState("thr_bias", "thruster.bias", k * np.array(e.thruster.bias_n), e.thruster.tau_s),
        ErrorState("acs_sf", "acs.scale_factor", k * e.acs.scale_factor_ppm * PPM * one, e.acs.tau_s),
        ErrorState("acs_ma", "acs.misalignment", k * e.acs.misalignment_rad * one, e.acs.tau_s),
        ErrorState("acs_bias", "acs.bias", k * e.acs.bias_nm * one, e.acs.tau_s),
        ErrorState("slosh_c1", "slosh.translational", k * e.slosh.translational_mps2 * one, e.slosh.tau_s),
        ErrorState("slosh_c2", "slosh.translational", k * e.slosh.translational_mps2 * one, e.slosh.tau_s),
        ErrorState("slosh_d1", "slosh.rotational", k * e.slosh.rotational_radps2 * one, e.slosh.tau_s),
        ErrorState("slosh_d2", "slosh.rotational", k * e.slosh.rotational_radps2 * one, e.slosh.tau_s),
    ]
    return out


#: the error parameters the navigation filter models (seed §3.2.1: p̂ = (p̂_ã, p̂_ω, p̂_acs))
NAV_MODELED = ("gyro_sf", "gyro_nonortho", "gyro_ortho", "gyro_bias",
               "acc_sf", "acc_nonortho", "acc_ortho", "acc_bias",
               "acs_sf", "acs_ma", "acs_bias")

#: sizes of every error block (independent of the error level)
ERROR_SIZES = {"gyro_sf": 3, "gyro_nonortho": 6, "gyro_ortho": 3, "gyro_bias": 3,
               "acc_sf": 3, "acc_nonortho": 6, "acc_ortho": 3, "acc_bias": 3,
               "thr_sf": 3, "thr_ma": 3, "thr_bias": 3,
               "acs_sf": 3, "acs_ma": 3, "acs_bias": 3,
               "slosh_c1": 3, "slosh_c2": 3, "slosh_d1": 3, "slosh_d2": 3}


def white_noises(sc: Scenario) -> list[WhiteNoise]:
    """White noises of the truth and sensor models (PSD, SI), in map-input order."""
    e = sc.errors
    k = e.scale / 3.0
    one = np.ones(3)
    return [
        WhiteNoise("eta_gyro", "gyro.noise", (k * e.gyro.noise_deg_rtsec * DEG) ** 2 * one),
        WhiteNoise("eta_acc", "accelerometer.noise", (k * e.accelerometer.noise_mps_rtsec) ** 2 * one),
        WhiteNoise("w_thr", "thruster.noise", (k * e.thruster.noise_n_rtsec) ** 2 * one),
        WhiteNoise("w_acs", "acs.noise", (k * e.acs.noise_nm_rtsec) ** 2 * one),
    ]


NOISE_SIZES = {"eta_gyro": 3, "eta_acc": 3, "w_thr": 3, "w_acs": 3}


# ------------------------------------------------------------------------------------------------
# geometry (Appendix A)

def T_i2p(xi):
    """Inertial-to-planet transformation, Eq. (A.1)."""
    c, s = np.cos(xi), np.sin(xi)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def T_p2g(lat, lon):
    """Planet-to-planetographic (north-east-down), Eq. (A.3)."""
    sp, cp, sl, cl = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    return np.array([[-sp * cl, -sp * sl, cp], [-sl, cl, 0.0], [-cp * cl, -cp * sl, -sp]])


def T_g2b_pad(azimuth):
    """Planetographic-to-body on the pad: body x up, body z toward the azimuth, y = z × x."""
    ca, sa = np.cos(azimuth), np.sin(azimuth)
    return np.array([[0.0, 0.0, -1.0], [-sa, ca, 0.0], [ca, sa, 0.0]])


def plane_normal(inc, raan):
    """Unit angular-momentum vector of the orbit (i, Ω) in the inertial frame."""
    return np.array([np.sin(inc) * np.sin(raan), -np.sin(inc) * np.cos(raan), np.cos(inc)])


@dataclass(frozen=True)
class Geometry:
    omega_p_i: np.ndarray     # planet angular velocity, inertial, rad/s
    xi0: float                # planet rotation angle at lift-off, rad
    T_p2g: np.ndarray
    T_g2b: np.ndarray         # pad attitude relative to local NED
    r0_i: np.ndarray          # nominal pad position, inertial, m
    v0_i: np.ndarray
    q0_ib: np.ndarray         # nominal pad attitude
    omega0_b: np.ndarray
    T_g2i: np.ndarray         # NED-to-inertial at lift-off


def geometry(sc: Scenario) -> Geometry:
    w = sc.planet.rate_dps * DEG
    om = np.array([0.0, 0.0, w])
    xi0 = sc.site.rotation_angle_deg * DEG
    lat, lon = sc.site.latitude_deg * DEG, sc.site.longitude_deg * DEG
    Tpg = T_p2g(lat, lon)
    Tgb = T_g2b_pad(sc.profile.azimuth_deg * DEG)
    R = sc.planet.radius_m + sc.site.altitude_m
    r_p = R * np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
    Tip = T_i2p(xi0)
    r0 = Tip.T @ r_p
    Tib = Tgb @ Tpg @ Tip
    q0 = np.asarray(qt.dcm_to_q(Tib), dtype=float)
    return Geometry(om, xi0, Tpg, Tgb, r0, np.cross(om, r0), q0, Tib @ om, (Tpg @ Tip).T)


def in_plane_azimuth_deg(sc: Scenario) -> float:
    """Heading (deg from north through east) of the target plane's along-track direction at the pad,
    on the pass the orbit makes over the site in its direction of motion."""
    g = geometry(sc)
    h = plane_normal(sc.target.inclination_deg * DEG, sc.target.raan_deg * DEG)
    along = np.cross(h, g.r0_i / np.linalg.norm(g.r0_i))
    ned = g.T_g2i.T @ along
    return float(np.degrees(np.arctan2(ned[1], ned[0])) % 360.0)


def plane_offset_m(sc: Scenario) -> float:
    """Distance of the pad from the target plane at lift-off, m."""
    g = geometry(sc)
    h = plane_normal(sc.target.inclination_deg * DEG, sc.target.raan_deg * DEG)
    return float(g.r0_i @ h)
