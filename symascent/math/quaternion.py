"""Quaternion algebra in the seed's convention (Rose 2012, Eq. 3.6 and Appendix B.2).

* Storage: ``q = [v1, v2, v3, s]``: vector part first, scalar last.
* ``q_a^b = [-u sin(θ/2), cos(θ/2)]`` is the transformation from frame a to frame b, where b is a
  rotated by +θ about the unit axis u (note the minus sign on the vector part).
* Products are in the "natural order" of DCMs: ``T(q_b^c ⊗ q_a^b) = T(q_b^c) T(q_a^b)``.
* Kinematics (Eq. 3.3): ``q̇_i^b = -½ [ω_ib^b; 0] ⊗ q_i^b``.
* Small rotations: ``δq(δθ) ≈ [-δθ/2, 1]`` so ``T(δq) ≈ I - [δθ×]``; the retraction applies an error
  on the body side: ``q = δq(δθ) ⊗ q̄``.

All functions go through :mod:`symascent.math.smath`, so they work on numpy and CasADi alike.
"""
from __future__ import annotations

from symascent.math import smath as sm

_SMALL = 1e-16  # threshold on |θ|² (rad²) below which series expansions are used


def qmul(p, q):
    """Natural-order product p ⊗ q (T(p⊗q) = T(p) T(q))."""
    pv, ps = p[0:3], p[3]
    qv, qs = q[0:3], q[3]
    v = ps * qv + qs * pv + sm.cross(pv, qv)
    s = ps * qs - sm.dot(pv, qv)
    return sm.vec(v, s)


def qinv(q):
    """Inverse of a unit quaternion (its conjugate): q_b^a from q_a^b."""
    return sm.vec(-q[0:3], q[3])


def qdcm(q):
    """Transformation matrix T(q) (a-to-b coordinates for q = q_a^b)."""
    v, s = q[0:3], q[3]
    vv = sm.dot(v, v)
    x, y, z = v[0], v[1], v[2]
    # (s² − v·v) I + 2 v vᵀ + 2 s [v×]
    return sm.mat([
        [s * s - vv + 2 * x * x, 2 * x * y - 2 * s * z, 2 * x * z + 2 * s * y],
        [2 * y * x + 2 * s * z, s * s - vv + 2 * y * y, 2 * y * z - 2 * s * x],
        [2 * z * x - 2 * s * y, 2 * z * y + 2 * s * x, s * s - vv + 2 * z * z],
    ])


def dcm_to_q(Tm):
    """Unit quaternion of a transformation matrix (Shepperd's method, branch-free select).

    The returned quaternion has the sign with the largest-magnitude component positive; callers
    that need continuity fix the sign themselves (see :func:`qalign`)."""
    t11, t22, t33 = Tm[0, 0], Tm[1, 1], Tm[2, 2]
    tr = t11 + t22 + t33
    # four candidate 4·q_k² values
    c0 = 1 + 2 * t11 - tr
    c1 = 1 + 2 * t22 - tr
    c2 = 1 + 2 * t33 - tr
    c3 = 1 + tr
    # with T = (s²−v·v)I + 2vvᵀ + 2s[v×]:  T32−T23 = 4 s x, T13−T31 = 4 s y, T21−T12 = 4 s z
    d_x = Tm[2, 1] - Tm[1, 2]
    d_y = Tm[0, 2] - Tm[2, 0]
    d_z = Tm[1, 0] - Tm[0, 1]
    s_xy = Tm[0, 1] + Tm[1, 0]
    s_xz = Tm[0, 2] + Tm[2, 0]
    s_yz = Tm[1, 2] + Tm[2, 1]

    def cand(c, parts):
        # parts: numerators of the 4 components except the pivot, given as functions of 4·|q_k|
        cs = sm.sqrt(sm.fmax(c, 1e-30))  # = 2|q_k|
        return cs, parts(cs)

    s0, q0 = cand(c0, lambda w: sm.vec(w / 2, s_xy / (2 * w), s_xz / (2 * w), d_x / (2 * w)))
    s1, q1 = cand(c1, lambda w: sm.vec(s_xy / (2 * w), w / 2, s_yz / (2 * w), d_y / (2 * w)))
    s2, q2 = cand(c2, lambda w: sm.vec(s_xz / (2 * w), s_yz / (2 * w), w / 2, d_z / (2 * w)))
    s3, q3 = cand(c3, lambda w: sm.vec(d_x / (2 * w), d_y / (2 * w), d_z / (2 * w), w / 2))
    best01 = sm.if_else(c0 >= c1, q0, q1)
    c01 = sm.fmax(c0, c1)
    best23 = sm.if_else(c2 >= c3, q2, q3)
    c23 = sm.fmax(c2, c3)
    return sm.if_else(c01 >= c23, best01, best23)


def qalign(q, ref):
    """q or −q, whichever is closer to ref (same rotation; keeps histories continuous)."""
    return sm.if_else(sm.dot(q, ref) >= 0, q, -q)


def _sinc_half(th2):
    """sin(θ/2)/θ as a smooth function of θ² (series near zero)."""
    safe = sm.if_else(th2 < _SMALL, 1.0, th2)
    th = sm.sqrt(safe)
    return sm.if_else(th2 < _SMALL, 0.5 - th2 / 48.0, sm.sin(th / 2) / th)


def qexp(theta):
    """Quaternion of the rotation vector θ = θ u (seed sign): [-u sin(θ/2), cos(θ/2)].

    Used as the retraction: q = qexp(δθ) ⊗ q̄ applies a body-side rotation error δθ."""
    th2 = sm.dot(theta, theta)
    safe = sm.if_else(th2 < _SMALL, 1.0, th2)
    c = sm.if_else(th2 < _SMALL, 1.0 - th2 / 8.0, sm.cos(sm.sqrt(safe) / 2))
    return sm.vec(-_sinc_half(th2) * theta, c)


def qlog(q):
    """Rotation vector θ u of a unit quaternion (inverse of :func:`qexp`), shortest rotation.

    Seed Eqs. (3.110)–(3.111).  Smooth at the identity."""
    s = q[3]
    sg = sm.if_else(s >= 0, 1.0, -1.0)
    v = sg * q[0:3]
    s = sg * s
    vv = sm.dot(v, v)
    safe = sm.if_else(vv < _SMALL, 1.0, vv)
    n = sm.sqrt(safe)
    # θ = 2 atan2(|v|, s);  θu = −v θ/|v|
    k = sm.if_else(vv < _SMALL, 2.0 / s * (1.0 - vv / (3.0 * s * s)), 2.0 * sm.atan2(n, s) / n)
    return -k * v


def qrate(q, omega):
    """Quaternion kinematics q̇ = −½ [ω; 0] ⊗ q (seed Eq. 3.3)."""
    return -0.5 * qmul(sm.vec(omega, 0.0), q)


def qnormalize(q):
    return q / sm.norm(q)


def qrot_axis(axis, angle):
    """q_a^b for frame b rotated by +angle about the unit axis (a coordinates)."""
    return sm.vec(-axis * sm.sin(angle / 2), sm.cos(angle / 2))
