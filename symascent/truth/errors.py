"""The truth error catalogue: which Gauss–Markov error parameters and white noises exist, their 1σ,
PSD and time constants (seed Tables 7.1–7.2), from the scenario.  The state layout, the initial
covariance, the Monte Carlo sampler and the error budget all derive from it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symascent.config.scenario import Scenario
from symascent.config.units import ARCSEC, DEG, PPM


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


# -- aiding sensors (issue 12) ---------------------------------------------------------------------

#: sizes of the aiding sensors' Gauss–Markov error blocks (the truth's; the filter models each)
SENSOR_ERROR_SIZES = {"st_bias": 3, "st_misalign": 3, "bcn_range_bias": 1, "bcn_rate_bias": 1, "alt_sf": 1}

#: sizes of the white noise of one measurement of each sensor
MEASUREMENT_NOISE_SIZES = {"nu_st": 3, "nu_bcn": 2, "nu_alt": 1}


@dataclass(frozen=True)
class MeasurementNoise:
    """White noise of one measurement: ν ~ N(0, diag(σ²)), one draw per measurement (not per step)."""
    name: str
    group: str
    sigma: np.ndarray     # 1σ per component, SI


def sensor_error_states(sc: Scenario) -> list[ErrorState]:
    """The aiding sensors' error parameters (1σ SI from the 3σ keys of ``[sensors]``), in
    :data:`SENSOR_ERROR_SIZES` order.  A sensor switched off has zero 1σ: its errors are then no
    uncertainty source of any analysis."""
    s = sc.sensors
    st, bc, al = s.star_tracker, s.beacon, s.altimeter
    on = {n: float(getattr(s, n).enabled) for n in ("star_tracker", "beacon", "altimeter")}
    k = 1.0 / 3.0
    one = np.ones(3)
    return [
        ErrorState("st_bias", "star_tracker.bias", on["star_tracker"] * k * st.bias_arcsec * ARCSEC * one,
                   st.bias_tau_s),
        ErrorState("st_misalign", "star_tracker.misalignment",
                   on["star_tracker"] * k * st.misalignment_arcsec * ARCSEC * one, st.tau_s),
        ErrorState("bcn_range_bias", "beacon.range_bias", on["beacon"] * k * np.array([bc.range_bias_m]), bc.tau_s),
        ErrorState("bcn_rate_bias", "beacon.range_rate_bias", on["beacon"] * k * np.array([bc.range_rate_bias_mps]),
                   bc.tau_s),
        ErrorState("alt_sf", "altimeter.scale_factor", on["altimeter"] * k * np.array([al.scale_factor_ppm * PPM]),
                   al.tau_s),
    ]


def measurement_noises(sc: Scenario) -> list[MeasurementNoise]:
    """The white noise of one measurement of each aiding sensor (1σ SI), in
    :data:`MEASUREMENT_NOISE_SIZES` order; tracker noise in tracker axes (boresight = z)."""
    s = sc.sensors
    st, bc, al = s.star_tracker, s.beacon, s.altimeter
    k = 1.0 / 3.0
    return [
        MeasurementNoise("nu_st", "star_tracker.noise",
                         k * ARCSEC * np.array([st.noise_cross_arcsec, st.noise_cross_arcsec, st.noise_boresight_arcsec])),
        MeasurementNoise("nu_bcn", "beacon.noise", k * np.array([bc.range_noise_m, bc.range_rate_noise_mps])),
        MeasurementNoise("nu_alt", "altimeter.noise", k * np.array([al.noise_m])),
    ]
