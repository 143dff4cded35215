"""Unaided inertial navigation, seed §3.2.1 (Eqs. 3.56–3.63).

The navigation state is (r̂_i, v̂_i, q̂_ib, p̂); the compensated IMU measurements drive it.
"""
from __future__ import annotations

from .. import smath as sm
from .. import quaternion as qt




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
