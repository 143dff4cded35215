"""Ascent guidance and steering, seed §3.2.2 (open loop: Eqs. 3.95–3.99; steering: 3.103–3.108)."""
from __future__ import annotations

import numpy as np

from symascent.fsw.params import FswParams
from symascent.math import quaternion as qt
from symascent.math import smath as sm


def T_i2p(xi):
    c, s = sm.cos(xi), sm.sin(xi)
    return sm.mat([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def vertical_rise_command(t, fp: FswParams):
    """Attitude held fixed to the rotating planet, Eqs. (3.95)–(3.96): (q_cmd, ω_cmd_i)."""
    w = sm.norm(fp.omega_p_i)
    T = sm.mtimes(fp.pad_T_g2b, fp.pad_T_p2g, T_i2p(fp.xi0 + w * t))
    return qt.dcm_to_q(T), fp.omega_p_i + 0 * t


def slew_profile(tau, fp: FswParams):
    """Trapezoidal-rate eigenaxis slew angle and rate at time tau since the pitch-over start."""
    D = fp.t_peg_s - fp.t_vr_s
    ta = fp.slew_ramp_s
    wmax = fp.pitch_rad / (D - ta)
    a = wmax / ta
    tau = sm.fmin(sm.fmax(tau, 0.0), D)
    th1 = 0.5 * a * tau ** 2
    th2 = 0.5 * a * ta ** 2 + wmax * (tau - ta)
    th3 = fp.pitch_rad - 0.5 * a * (D - tau) ** 2
    th = sm.if_else(tau < ta, th1, sm.if_else(tau < D - ta, th2, th3))
    w = sm.if_else(tau < ta, a * tau, sm.if_else(tau < D - ta, wmax, a * (D - tau)))
    return th, w


def pitchover_command(t, fp: FswParams):
    """Eigenaxis slew from the vertical-rise command at t_vr, Eqs. (3.97)–(3.99)."""
    q0, _ = vertical_rise_command(fp.t_vr_s, fp)
    q0 = np.asarray(q0, dtype=float).ravel() if not sm.is_casadi(q0) else q0
    th, w = slew_profile(t - fp.t_vr_s, fp)
    q = qt.qmul(qt.qrot_axis(fp.slew_axis_b, th), q0)
    e_i = sm.mtimes(sm.T(qt.qdcm(q0)), fp.slew_axis_b)
    return q, w * e_i


def thrust_direction(lam_i, lamdot_i, t_lam, t):
    """Linear tangent steering law, Eq. (3.103)."""
    return sm.unit(lam_i + lamdot_i * (t - t_lam))


def attitude_from_thrust(u_f_i, rh_i):
    """Commanded attitude from the thrust direction, Eqs. (3.104)–(3.107)."""
    ux = u_f_i
    uy = sm.unit(sm.cross(u_f_i, rh_i))
    uz = sm.cross(ux, uy)
    T_b2i = sm.hcat(ux, uy, uz)
    return qt.dcm_to_q(sm.T(T_b2i))


def peg_command(lam_i, lamdot_i, t_lam, t, rh_i):
    """Steering: attitude and rate commands from the PEG steering parameters, Eqs. (3.103)–(3.108)."""
    u = thrust_direction(lam_i, lamdot_i, t_lam, t)
    return attitude_from_thrust(u, rh_i), sm.cross(lam_i, lamdot_i)
