"""The navigation filter's measurement update as small pure functions (filterpy style; floats, numpy or
CasADi through ``smath``): innovation covariance, gain, Joseph-form covariance update and a residual
gate (per component, sequential scalar updates).  The Monte Carlo's update operation and LinCov's update
map are both built from :func:`update`
(through :func:`symascent.fsw.filtercov.update_function`), so they are one computation.

Conventions: the filter error state δx̂ is x ⊖ x̂ in the filter's tangent coordinates; a residual
r = ỹ ⊖ ŷ(x̂) ≈ H δx̂ + ν with ν ~ N(0, R); the correction is x̂⁺ = x̂ ⊕ K r.
"""
from __future__ import annotations

from symascent.math import smath as sm


def innovation_covariance(P, H, R):
    """S = H P Hᵀ + R."""
    return sm.mtimes(H, P, sm.T(H)) + R


def gain(P, H, S):
    """K = P Hᵀ S⁻¹."""
    return sm.mtimes(P, sm.T(H), sm.inv(S))


def joseph(P, K, H, R):
    """P⁺ = (I − K H) P (I − K H)ᵀ + K R Kᵀ: symmetric and positive semi-definite for any gain, and
    equal to (I − K H) P for the optimal one."""
    IKH = sm.eye(P.shape[0]) - sm.mtimes(K, H)
    return sm.mtimes(IKH, P, sm.T(IKH)) + sm.mtimes(K, R, sm.T(K))


def gate(res, S, n_sigma: float):
    """1.0 if every residual component is within ``n_sigma`` of its predicted standard deviation
    (|r_i| ≤ n √S_ii), else 0.0 (the measurement is rejected)."""
    lim = n_sigma ** 2 * sm.diag(S)
    out = 1.0
    for i in range(S.shape[0]):
        out = out * sm.if_else(res[i] ** 2 <= lim[i], 1.0, 0.0)
    return out


def update(P, H, R, res, valid, n_sigma: float):
    """One gated measurement update: (δx̂ correction, P̂⁺, accepted flag, S = H P̂ Hᵀ + R).

    The components of the measurement (R diagonal: independent noises) are processed one after the other
    as scalar updates, each with its own gate: a component whose residual — after the earlier components'
    corrections, r_i − H_i δx̂ — lies beyond ``n_sigma`` √s_i of its predicted innovation variance
    s_i = H_i P̂ H_iᵀ + R_ii is dropped and the others are used (a beacon range stays usable when its range
    rate is off).  With every component accepted this is the batch update K = P̂ Hᵀ S⁻¹ exactly (to
    round-off).  ``valid`` (1.0/0.0) says whether the sensor reported at all.  ``accepted`` is 1.0 when
    every component was used, else 0.0; the correction is zero and P̂ unchanged for dropped components."""
    S = innovation_covariance(P, H, R)
    dx = 0 * sm.mtimes(P, sm.T(H[0:1, :]))
    accepted = 1.0
    for i in range(H.shape[0]):
        h = H[i:i + 1, :]
        r = res[i] - sm.mtimes(h, dx)[0, 0]
        s = sm.mtimes(h, P, sm.T(h))[0, 0] + R[i, i]
        k = sm.mtimes(P, sm.T(h)) / s
        a = valid * sm.if_else(r * r <= n_sigma ** 2 * s, 1.0, 0.0)
        dx = dx + a * r * k
        P = sm.if_else(a > 0.5, joseph(P, k, h, R[i:i + 1, i:i + 1]), P)
        accepted = accepted * a
    return dx, P, accepted, S
