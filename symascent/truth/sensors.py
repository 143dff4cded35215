"""Truth models of the aiding sensors (issue 12) as pure functions (floats, numpy or CasADi via ``smath``).

What the sensor reports, from the true state, its own error parameters (Gauss–Markov states of the
truth catalogue, :func:`symascent.truth.errors.sensor_error_states`) and one white-noise sample per
measurement; and whether it reports at all (``*_available``: 1.0 or 0.0, a branch-free select, so the
same expression serves a numeric batch and its AD linearisation, where the flag is locally constant).

* star tracker: the attitude of the tracker frame, q̃_is = qexp(b_s + ν_s) ⊗ q_bs ⊗ qexp(ε_b) ⊗ q_ib,
  with q_bs the nominal mounting, ε_b the mounting misalignment (body axes), b_s the slowly varying
  error and ν_s the noise (tracker axes, boresight = tracker z); no fix above a true body rate;
* pad beacon: two-way range and range rate to a transponder at the pad (planet-fixed, so it moves in
  the inertial frame), each with a bias and white noise, light time neglected; no measurement while
  the vehicle is below an elevation mask seen from the pad (local vertical of the spherical planet);
* laser altimeter: height above the reference sphere, (1 + s) (|r| − R) + ν; no return above a
  maximum range.
"""
from __future__ import annotations

from symascent.math import quaternion as qt
from symascent.math import smath as sm


def star_tracker_measure(q_ib, q_bs, bias_s, misalign_b, noise_s):
    """Measured inertial-to-tracker attitude q̃_is (4)."""
    q_true_bs = qt.qmul(q_bs, qt.qexp(misalign_b))
    return qt.qmul(qt.qexp(bias_s + noise_s), qt.qmul(q_true_bs, q_ib))


def star_tracker_available(omega_b, max_rate_radps):
    """1.0 while the true body rate |ω_b| is within the tracking limit, else 0.0."""
    return sm.if_else(sm.sumsq(omega_b) <= max_rate_radps ** 2, 1.0, 0.0)


def pad_state_i(r_pad0_i, omega_p_i, t):
    """Inertial position and velocity of a planet-fixed point at time t (at r_pad0_i at t = 0): the
    planet turns about inertial z at ω_p, so r(t) = R_z(ω_p t) r(0) and v = ω_p × r."""
    ang = omega_p_i[2] * t
    c, s = sm.cos(ang), sm.sin(ang)
    r = sm.vec(c * r_pad0_i[0] - s * r_pad0_i[1], s * r_pad0_i[0] + c * r_pad0_i[1], r_pad0_i[2] + 0 * ang)
    return r, sm.cross(omega_p_i, r)


def beacon_measure(r_i, v_i, r_pad_i, v_pad_i, range_bias, rate_bias, noise):
    """Two-way range ρ and range rate ρ̇ (2) between the vehicle and the pad transponder."""
    d = r_i - r_pad_i
    rho = sm.norm(d)
    rate = sm.dot(d, v_i - v_pad_i) / rho
    return sm.vec(rho + range_bias + noise[0], rate + rate_bias + noise[1])


def elevation_sin(r_i, r_pad_i):
    """Sine of the vehicle's elevation above the pad's horizontal plane (spherical planet)."""
    d = r_i - r_pad_i
    return sm.dot(d, r_pad_i) / (sm.norm(d) * sm.norm(r_pad_i))


def beacon_available(r_i, r_pad_i, mask_rad):
    """1.0 while the vehicle is at or above the elevation mask seen from the pad, else 0.0."""
    return sm.if_else(elevation_sin(r_i, r_pad_i) >= sm.sin(mask_rad), 1.0, 0.0)


def altimeter_measure(r_i, radius_m, scale_factor, noise):
    """Measured height above the reference sphere (1)."""
    return (1 + scale_factor) * (sm.norm(r_i) - radius_m) + noise


def altimeter_available(r_i, radius_m, max_range_m):
    """1.0 while the height is within the maximum range, else 0.0."""
    return sm.if_else(sm.norm(r_i) - radius_m <= max_range_m, 1.0, 0.0)
