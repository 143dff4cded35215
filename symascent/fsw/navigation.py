"""Unaided inertial navigation, seed §3.2.1 (Eqs. 3.56–3.63).

The navigation state is (r̂_i, v̂_i, q̂_ib, p̂); the compensated IMU measurements drive it.
"""
from __future__ import annotations

from symascent.math import quaternion as qt
from symascent.math import smath as sm


def compensate(y_s, sf, nonortho_g, ortho_e, bias):
    """First-order inverse of the IMU model, Eqs. (3.61)/(3.63):
    (I + [ε̂×])(I + Γ(γ̂)) {(I − [ŝ\\]) ỹ − b̂}."""
    x = (1 - sf) * y_s - bias
    x = x + sm.mtimes(sm.nonortho(nonortho_g), x)
    return x + sm.cross(ortho_e, x)


def gravity_model(r_i, mu):
    """Onboard point-mass gravity, Eq. (3.60)."""
    return -mu / sm.norm(r_i) ** 3 * r_i


def nav_rates(rh_i, vh_i, qh_ib, a_ng_hat_b, omega_hat_b, mu):
    """Navigation state derivatives, Eqs. (3.56)–(3.58), and the sensed (thrust-only) acceleration
    in inertial coordinates, which PEG's v_go update integrates."""
    a_sensed_i = sm.mtimes(sm.T(qt.qdcm(qh_ib)), a_ng_hat_b)
    return vh_i, gravity_model(rh_i, mu) + a_sensed_i, qt.qrate(qh_ib, omega_hat_b), a_sensed_i


def filter_step(xh: dict, acc_s, gyr_s, eta_acc, eta_gyro, h, mu, taus: dict):
    """The filter design model's one-step propagation (seed §3.2.1, Eqs. 3.53–3.59) with the IMU
    measurements held over the step: x = (r, v, q, p̂) driven by the compensated measurements,
    measurement noise entering through the compensation (−B η in Eq. 3.53), p̂ decaying (3.59).
    Its AD Jacobian propagates the onboard covariance P̂ (:func:`filter_covariance_function`)."""
    def rates(x, _t):
        a = compensate(acc_s, xh["acc_sf"], xh["acc_nonortho"], xh["acc_ortho"], xh["acc_bias"]) - eta_acc
        w = compensate(gyr_s, xh["gyro_sf"], xh["gyro_nonortho"], xh["gyro_ortho"], xh["gyro_bias"]) - eta_gyro
        rd, vd, qd, _ = nav_rates(x[0:3], x[3:6], x[6:10], a, w, mu)
        return sm.vec(rd, vd, qd)

    x = sm.rk4(rates, sm.vec(xh["r_i"], xh["v_i"], xh["q_ib"]), 0.0, h)
    out = {"r_i": x[0:3], "v_i": x[3:6], "q_ib": qt.qnormalize(x[6:10])}
    for n, tau in taus.items():
        out[n] = sm.exp(-h / tau) * xh[n]
    return out
