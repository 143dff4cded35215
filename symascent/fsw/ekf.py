"""The navigation filter's measurement update as small pure functions (filterpy style; floats, numpy or
CasADi through ``smath``): innovation covariance, gain, Joseph-form covariance update and a residual
gate (per component).  The Monte Carlo's update operation and LinCov's update
map are both built from :func:`update`
(through :func:`symascent.fsw.filtercov.update_function`), so they are one computation.

Conventions: the filter error state δx̂ is x ⊖ x̂ in the filter's tangent coordinates; a residual
r = ỹ ⊖ ŷ(x̂) ≈ H δx̂ + ν with ν ~ N(0, R); the correction is x̂⁺ = x̂ ⊕ K r.
"""
from __future__ import annotations

import numpy as np

from symascent.math import smath as sm


def innovation_covariance(P, H, R):
    """S = H P Hᵀ + R."""
    return sm.mtimes(H, P, sm.T(H)) + R


def gain(P, H, S):
    """K = P Hᵀ S⁻¹."""
    return sm.mtimes(P, sm.T(H), sm.inv(S))


def joseph(P, K, H, R):
    """P⁺ = (I − K H) P (I − K H)ᵀ + K R Kᵀ: symmetric and positive semi-definite for any gain, and
    equal to (I − K H) P for the optimal one.

    Evaluated in its low-rank form (the same expression, only regrouped): with P_a = (I − K H) P =
    P − K (H P), (I − K H) P (I − K H)ᵀ = P_a − (P_a Hᵀ) Kᵀ, so P⁺ = P_a + (K R − P_a Hᵀ) Kᵀ — products
    with the m measurement rows, O(m n²) instead of the two n × n products' O(n³) (m = 1–3, n = 57 in
    the aided filter: 44 028 symbolic instructions instead of 200 739 for the star tracker, 27 046
    instead of 152 618 for the beacon).  Only the lower triangle is formed and mirrored
    (:func:`~symascent.math.smath.symm_lower`), so P⁺ is symmetric exactly, for any P."""
    Pa = P - sm.mtimes(K, sm.mtimes(H, P))
    G = sm.mtimes(K, R) - sm.mtimes(Pa, sm.T(H))
    return sm.symm_lower(Pa + sm.mtimes(G, sm.T(K)))


def gain_tangent(P, H, R, K, dP, dR):
    """dK of K = P Hᵀ S⁻¹ along (dP, dR): (dP Hᵀ − K (H dP Hᵀ + dR)) S⁻¹ (the design sensitivities of
    aided sizing, :mod:`symascent.lincov.aided_sens`)."""
    S = innovation_covariance(P, H, R)
    return sm.mtimes(sm.mtimes(dP, sm.T(H)) - sm.mtimes(K, sm.mtimes(H, dP, sm.T(H)) + dR), sm.inv(S))


def joseph_tangent(P, K, H, R, dP, dK, dR):
    """The differential of :func:`joseph` along (dP, dK, dR): with I − K H = J,
    J dP Jᵀ + K dR Kᵀ + (dK (R Kᵀ − H P Jᵀ) + its transpose); the bracket vanishes for the optimal gain."""
    J = sm.eye(P.shape[0]) - sm.mtimes(K, H)
    X = sm.mtimes(dK, sm.mtimes(R, sm.T(K)) - sm.mtimes(H, P, sm.T(J)))
    return sm.mtimes(J, dP, sm.T(J)) + sm.mtimes(K, dR, sm.T(K)) + X + sm.T(X)


def gate(res, S, n_sigma: float):
    """1.0 if every residual component is within ``n_sigma`` of its predicted standard deviation
    (|r_i| ≤ n √S_ii), else 0.0 (the measurement is rejected)."""
    lim = n_sigma ** 2 * sm.diag(S)
    out = 1.0
    for i in range(S.shape[0]):
        out = out * sm.if_else(res[i] ** 2 <= lim[i], 1.0, 0.0)
    return out


def gate_mask(res, S, valid, n_sigma: float, force=None) -> tuple:
    """The per-component masks of the residual gate: (used, passed), lists of 1.0/0.0 —
    passed_i = valid · [|r_i| ≤ ``n_sigma`` √S_ii], the gate's own verdict, and used_i = valid · [passed or
    force_i], what the update applies.  ``force`` (per component, 1.0/0.0; None: none) is the
    gate-recovery rule's forced acceptance (:func:`recovery_force`): a forced component is used whatever
    its residual (its gate threshold is infinite)."""
    used, passed = [], []
    for i in range(S.shape[0]):
        ok = sm.if_else(res[i] * res[i] <= n_sigma ** 2 * S[i, i], 1.0, 0.0)
        passed.append(valid * ok)
        if force is not None:
            ok = sm.if_else(force[i] > 0.5, 1.0, ok)
        used.append(valid * ok)
    return used, passed


def update(P, H, R, res, valid, n_sigma: float, force=None):
    """One gated measurement update: (δx̂ correction K r, P̂⁺, accepted flag, S = H P̂ Hᵀ + R, the
    per-component use mask m, the gate's own per-component verdict without the force).

    The gate acts per component: component i is used when |r_i| ≤ ``n_sigma`` √S_ii (or when it is
    forced: ``force``, :func:`gate_mask`), and the update
    is the one of the used components alone (R diagonal: independent noises; with the mask M = diag(m),
    K = P̂ Hᵀ M (M S M + I − M)⁻¹ M, i.e. P̂ H_aᵀ S_aa⁻¹ on the accepted block and zero columns for the
    others), so a beacon range stays usable when its range rate is off.  With every component used this
    is the usual K = P̂ Hᵀ S⁻¹; with none, K = 0 and P̂⁺ = P̂ exactly.  ``valid`` (1.0/0.0) says whether
    the sensor reported at all.  ``accepted`` is 1.0 when every component was used, else 0.0."""
    S = innovation_covariance(P, H, R)
    m, passed = gate_mask(res, S, valid, n_sigma, force)
    mv = sm.vec(*m)
    M = sm.diag(mv)
    K = sm.mtimes(P, sm.T(H), M, sm.inv(sm.mtimes(M, S, M) + sm.diag(1 - mv)), M)
    accepted = 1.0
    for mi in m:
        accepted = accepted * mi
    return sm.mtimes(K, res), joseph(P, K, H, R), accepted, S, mv, sm.vec(*passed)


def recovery_force(rejected, after: int):
    """The gate-recovery rule (``sensors.gate_recovery_after``): the force input of the next fix from the
    consecutive rejections counted so far per component — 1.0 where ``after`` ≥ 1 fixes in a row were
    rejected, else 0.0 (``after`` = 0: never).  numpy, any shape."""
    r = np.asarray(rejected)
    return (r >= after).astype(float) if after > 0 else np.zeros(r.shape)


def count_rejections(rejected, delivered, used):
    """The consecutive-rejection counts after a fix: a delivered component the filter used (passed the gate
    or forced) resets its count, a delivered one it rejected adds one, an undelivered fix (no data, the use
    condition not met) leaves it.  ``rejected`` (…, m) ints, ``delivered`` (…,) bool, ``used`` (…, m)."""
    rej, d, u = np.asarray(rejected), np.asarray(delivered, bool)[..., None], np.asarray(used) > 0.5
    return np.where(d, np.where(u, 0, rej + 1), rej)
