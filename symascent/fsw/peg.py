"""Shuttle Powered Explicit Guidance (UPFG form), unrolled for a fixed symbolic graph.

Follows ``shared/reference/peg-upfg-notes.md`` §6: r_bias "variant B" (added before the range-to-go
projection), the PEG-4 (Jaggers) second-order thrust-effect form (a polynomial in λ̇, smooth for AD),
a smooth λ̇ limiter only in the first cold-start passes, and the coast-arc gravity integrals from a
fixed number of elliptic Kepler Newton steps.  Thrust-only sensed Δv decrements v_go (notes §2.0);
r_grav is rescaled with the un-decremented t_go of the previous pass (§2.4).

Carried memory (the PEG state of the closed-loop map): v_go, r_d, r_bias, r_grav, t_go_prev.
"""
from __future__ import annotations

from dataclasses import dataclass

from symascent.fsw.params import FswParams
from symascent.math import smath as sm


@dataclass
class PegMemory:
    vgo_i: object
    rd_i: object
    rbias_i: object
    rgrav_i: object
    tgo_prev: object


def thrust_integrals(L, tau, ve):
    """Closed-form thrust integrals of one constant-thrust stage (notes §2.2)."""
    T = tau * (1 - sm.exp(-L / ve))
    J = tau * L - ve * T
    S = L * T - J
    Q = tau * S - 0.5 * ve * T ** 2
    P = tau * Q - ve * T ** 3 / 6.0
    H = J * T - Q
    return T, J, S, Q, P, H


def kepler(r0, v0, dt, mu, iters):
    """Elliptic two-body propagation by ``iters`` Newton steps on ΔE (notes §5.2 option 1)."""
    rn = sm.norm(r0)
    a = 1.0 / (2.0 / rn - sm.dot(v0, v0) / mu)
    n = sm.sqrt(mu / a ** 3)
    c1 = sm.dot(r0, v0) / sm.sqrt(mu * a)
    c2 = 1.0 - rn / a
    M = n * dt
    E = M
    for _ in range(iters):
        f = E + c1 * (1 - sm.cos(E)) - c2 * sm.sin(E) - M
        fp = 1 + c1 * sm.sin(E) - c2 * sm.cos(E)
        E = E - f / fp
    f = 1 - a * (1 - sm.cos(E)) / rn
    g = dt - (E - sm.sin(E)) / n
    r1 = f * r0 + g * v0
    r1n = sm.norm(r1)
    fd = -sm.sqrt(mu * a) * sm.sin(E) / (rn * r1n)
    gd = 1 - a * (1 - sm.cos(E)) / r1n
    return r1, fd * r0 + gd * v0


def peg_pass(r_i, v_i, m, mem: PegMemory, fp: FswParams, limit: bool = False):
    """One UPFG pass.  Returns the new memory and the steering outputs (λ, λ̇, K, T)."""
    ve, F, mu, iy = fp.ve_mps, fp.thrust_n, fp.mu_m3ps2, fp.iy_i
    tau = ve * m / F
    vgo = mem.vgo_i
    L = sm.norm(vgo)
    T, J, S, Q, P, H = thrust_integrals(L, tau, ve)
    K = J / L
    Qp = Q - S * K
    lam = vgo / L
    rgrav = mem.rgrav_i * (T / mem.tgo_prev) ** 2
    rgo0 = mem.rd_i - (r_i + v_i * T + rgrav) + mem.rbias_i
    iz = sm.unit(sm.cross(mem.rd_i, iy))
    rgoxy = rgo0 - sm.dot(iz, rgo0) * iz
    rgo = rgoxy + ((S - sm.dot(lam, rgoxy)) / sm.dot(lam, iz)) * iz
    ldot = (rgo - S * lam) / Qp
    if limit:
        ldot = ldot / sm.sqrt(1 + K ** 2 * sm.dot(ldot, ldot) / fp.limiter_rad ** 2)
        rgo = S * lam + Qp * ldot
    l2 = sm.dot(ldot, ldot)
    vthr = (L - 0.5 * l2 * (H - J * K)) * lam
    rthr = (S - 0.5 * l2 * (P - 2 * Q * K + S * K ** 2)) * lam + Qp * ldot
    vbias = vgo - vthr
    rbias = rgo - rthr
    rc1 = r_i - 0.1 * rthr - (T / 30.0) * vthr
    vc1 = v_i + 1.2 * rthr / T - 0.1 * vthr
    rc2, vc2 = kepler(rc1, vc1, T, mu, fp.kepler_iters)
    vgrav = vc2 - vc1
    rgrav = rc2 - rc1 - vc1 * T
    rp = r_i + v_i * T + rgrav + rthr
    rp = rp - sm.dot(rp, iy) * iy
    ix = sm.unit(rp)
    rd = fp.R_d_m * ix
    izd = sm.cross(ix, iy)
    vd = fp.V_d_mps * (sm.sin(fp.gamma_d_rad) * ix + sm.cos(fp.gamma_d_rad) * izd)
    vgo_new = vd - v_i - vgrav + vbias
    return PegMemory(vgo_new, rd, rbias, rgrav, T), (lam, ldot, K, T)


def cold_start(r_i, v_i, m, fp: FswParams):
    """Initial guess (notes §3.3) followed by the frozen-state cold-start passes."""
    mu, iy = fp.mu_m3ps2, fp.iy_i
    rp = r_i - sm.dot(r_i, iy) * iy
    u = sm.unit(rp)
    k = -iy                                     # orbit normal: rotation axis of the prograde guess
    c, s = sm.cos(fp.cold_angle_rad), sm.sin(fp.cold_angle_rad)
    u = u * c + sm.cross(k, u) * s + k * sm.dot(k, u) * (1 - c)
    rd = fp.R_d_m * u
    vd = fp.V_d_mps * sm.unit(sm.cross(k, rd))
    mem = PegMemory(vd - v_i, rd, 0 * r_i, -0.5 * mu * r_i / sm.norm(r_i) ** 3, 1.0 + 0 * m)
    out = None
    for k_pass in range(fp.cold_passes):
        mem, out = peg_pass(r_i, v_i, m, mem, fp, limit=k_pass < fp.limiter_passes)
    return mem, out


def onboard_mass(t, fp: FswParams):
    """Stored mass history used by guidance and control: m̂(t) = m_wet − β t."""
    return fp.wet_mass_kg - fp.mdot_kgps * t
