"""The flight software's own design models of the aiding sensors (issue 12): what each sensor should
read given the navigation state and the filter's estimates of the sensor's errors, and the filter's
assumed measurement noise.  Nothing here imports :mod:`symascent.truth`; the values come from the
scenario's ``[sensors]`` keys (the filter's design assumptions; by default the truth's levels).

Filter-state names are those of the filter layout (:data:`symascent.fsw.filtercov.AIDED_FILTER`):
``r_i``, ``v_i``, ``q_ib`` and the modelled error parameters, e.g. ``st_bias``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symascent.config.geometry import geometry
from symascent.config.sensors import tracker_T_b2s
from symascent.config.units import ARCSEC, PPM
from symascent.math import quaternion as qt
from symascent.math import smath as sm

#: sensor → (residual kind, ambient size of a measurement, tangent size of its residual)
MEASUREMENTS = {"star_tracker": ("quat", 4, 3), "beacon": ("vec", 2, 2), "altimeter": ("vec", 1, 1)}


@dataclass(frozen=True)
class AidingParams:
    """Stored sensor data and the filter's design values (SI)."""
    enabled: tuple                 # sensor names switched on
    period_s: dict                 # sensor → measurement period
    q_bs: np.ndarray               # nominal body-to-tracker mounting
    r_pad0_i: np.ndarray           # stored pad position at lift-off, inertial
    omega_p_i: np.ndarray          # planet rate vector, inertial
    radius_m: float                # reference sphere of the altimeter
    noise_sigma: dict              # sensor → 1σ of each residual component (the filter's R = diag σ²)
    error_sigma: dict              # modelled error name → prior 1σ per component (P̂ at t0)
    error_tau_s: dict              # modelled error name → its correlation time
    gate_sigma: float              # residual gate (σ)


def aiding_params(sc) -> AidingParams:
    s = sc.sensors
    st, bc, al = s.star_tracker, s.beacon, s.altimeter
    g = geometry(sc)
    k = 1.0 / 3.0
    one = np.ones(3)
    return AidingParams(
        enabled=s.enabled,
        period_s={"star_tracker": st.period_s, "beacon": bc.period_s, "altimeter": al.period_s},
        q_bs=qt.dcm_to_q(tracker_T_b2s(st.boresight_b)), r_pad0_i=g.r0_i, omega_p_i=g.omega_p_i,
        radius_m=sc.planet.radius_m,
        noise_sigma={"star_tracker": k * ARCSEC * np.array([st.noise_cross_arcsec, st.noise_cross_arcsec,
                                                            st.noise_boresight_arcsec]),
                     "beacon": k * np.array([bc.range_noise_m, bc.range_rate_noise_mps]),
                     "altimeter": k * np.array([al.noise_m])},
        error_sigma={"st_bias": k * st.bias_arcsec * ARCSEC * one,
                     "st_misalign": k * st.misalignment_arcsec * ARCSEC * one,
                     "bcn_range_bias": k * np.array([bc.range_bias_m]),
                     "bcn_rate_bias": k * np.array([bc.range_rate_bias_mps]),
                     "alt_sf": k * np.array([al.scale_factor_ppm * PPM])},
        error_tau_s={"st_bias": st.bias_tau_s, "st_misalign": st.tau_s, "bcn_range_bias": bc.tau_s,
                     "bcn_rate_bias": bc.tau_s, "alt_sf": al.tau_s},
        gate_sigma=s.gate_sigma)


def noise_covariance(sensor: str, ap: AidingParams) -> np.ndarray:
    """The filter's assumed measurement-noise covariance R (residual coordinates)."""
    return np.diag(ap.noise_sigma[sensor] ** 2)


def stored_pad_state_i(ap: AidingParams, t):
    """The pad's inertial position and velocity at t from its stored lift-off position and the stored
    planet rate (rotation about inertial z)."""
    ang = ap.omega_p_i[2] * t
    c, s = sm.cos(ang), sm.sin(ang)
    r0 = ap.r_pad0_i
    r = sm.vec(c * r0[0] - s * r0[1], s * r0[0] + c * r0[1], r0[2] + 0 * ang)
    return r, sm.cross(ap.omega_p_i, r)


def predict(sensor: str, xh: dict, t, ap: AidingParams):
    """The predicted measurement ŷ (ambient: a quaternion for the star tracker) from the filter state."""
    if sensor == "star_tracker":
        q_bs = qt.qmul(ap.q_bs, qt.qexp(xh["st_misalign"]))
        return qt.qmul(qt.qexp(xh["st_bias"]), qt.qmul(q_bs, xh["q_ib"]))
    if sensor == "beacon":
        r_pad, v_pad = stored_pad_state_i(ap, t)
        d = xh["r_i"] - r_pad
        rho = sm.norm(d)
        return sm.vec(rho + xh["bcn_range_bias"], sm.dot(d, xh["v_i"] - v_pad) / rho + xh["bcn_rate_bias"])
    if sensor == "altimeter":
        return (1 + xh["alt_sf"]) * (sm.norm(xh["r_i"]) - ap.radius_m)
    raise ValueError(f"sensors: unknown sensor '{sensor}' (known: {', '.join(MEASUREMENTS)})")


def use_margin(sensor: str, xh: dict, t, ap: AidingParams, p):
    """The filter's condition for using a sensor's measurement, as a margin (≥ 0: use it), from its own
    estimate.  The beacon: predicted range minus a minimum range p[0] — near the pad the range is of the
    order of the position knowledge error, and the linearised update (H at the estimate; LinCov's, at the
    nominal) does not hold (docs/models.md §3.6)."""
    if sensor == "beacon":
        r_pad, _ = stored_pad_state_i(ap, t)
        return sm.norm(xh["r_i"] - r_pad) - p[0]
    raise ValueError(f"sensors: '{sensor}' has no use condition (known: beacon)")


def residual(sensor: str, y_meas, y_pred):
    """Measurement residual ỹ ⊖ ŷ: the rotation vector of q̃ ⊗ q̂⁻¹ (tracker axes) for the star
    tracker, the difference otherwise."""
    if MEASUREMENTS[sensor][0] == "quat":
        return qt.qlog(qt.qmul(y_meas, qt.qinv(y_pred)))
    return y_meas - y_pred
