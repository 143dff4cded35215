"""Quaternion PD attitude control with inertia-scheduled gains and ACS error compensation,
seed §3.2.3 (Eqs. 3.109–3.116)."""
from __future__ import annotations

from symascent.fsw.params import FswParams
from symascent.math import quaternion as qt
from symascent.math import smath as sm


def stored_inertia(t, fp: FswParams):
    """Principal inertia stored onboard as a function of time (from the nominal mass history)."""
    m = fp.wet_mass_kg - fp.mdot_kgps * t
    f = (m - fp.dry_mass_kg) / (fp.wet_mass_kg - fp.dry_mass_kg)
    return fp.inertia_dry_kgm2 + f * (fp.inertia_wet_kgm2 - fp.inertia_dry_kgm2)


def attitude_errors(q_cmd, omega_cmd_i, qh_ib, omega_hat_b):
    """θ_err (3.109–3.111) and ω_err (3.112)."""
    dq = qt.qmul(q_cmd, qt.qinv(qh_ib))
    th = qt.qlog(dq)
    werr = sm.mtimes(qt.qdcm(qh_ib), omega_cmd_i) - omega_hat_b
    return th, werr


def acs_command(q_cmd, omega_cmd_i, qh_ib, omega_hat_b, t, acs_sf, acs_ma, acs_bias,
                omega_n, zeta, fp: FswParams):
    """Commanded ACS moment m̂_com (3.113–3.116); gains K_θ = ω² J, K_ω = 2ζω J."""
    th, werr = attitude_errors(q_cmd, omega_cmd_i, qh_ib, omega_hat_b)
    J = stored_inertia(t, fp)
    m_err = omega_n ** 2 * J * th + 2 * zeta * omega_n * J * werr
    m = m_err + sm.cross(acs_ma, m_err) - acs_bias
    return (1 - acs_sf) * m
