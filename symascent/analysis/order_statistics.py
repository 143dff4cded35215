"""Order statistics for verifying probabilistic requirements from Monte Carlo samples.

A requirement "the output meets its limit with probability at least p, shown with confidence c" is
verified by counting failures among N independent samples (Hanson, J. M. and Beard, B. B., *Applying
Monte Carlo Simulation to Launch Vehicle Design and Requirements Verification*, NASA/TP-2010-216447,
2010; J. Spacecraft and Rockets 49(1), 2012).  With X the number of failures, X ~ Binomial(N, 1 − p)
when the true success probability is exactly p.

* Zero-failure plan: N₀ = ⌈ln(1 − c) / ln p⌉ (59 for 95 %/95 %, 852 for 99.73 %/90 %, 1109 for
  99.73 %/95 %): if the success probability were only p, N₀ straight successes would happen with
  probability pᴺ⁰ ≤ 1 − c.
* k-failure plan: the smallest N with P(X ≤ k | N, 1 − p) ≤ 1 − c.
* Verdict for N samples with f failures (:func:`verdict`):
  ``pass``  iff P(X ≤ f | N, 1 − p) ≤ 1 − c, i.e. f ≤ k_max(N, p, c) — equivalently the one-sided
            Clopper–Pearson lower confidence bound (level c) on the success probability is ≥ p;
  ``fail``  iff P(X ≥ f | N, 1 − p) ≤ 1 − c, i.e. the one-sided Clopper–Pearson upper bound on the
            success probability is < p: so many failures would be unlikely even at success
            probability p (and less likely still at any higher one), so more samples cannot be
            expected to rescue the claim;
  ``not-enough-samples`` otherwise (in particular f = 0 with N < N₀).
  For c > 0.5 the two tests cannot both hold.

Pure standard library (log-space binomial sums via ``math.lgamma``).
"""
from __future__ import annotations

import math

PASS, FAIL, MORE = "pass", "fail", "not-enough-samples"
N_LIMIT = 10_000_000          # search cap for the k-failure plan


def _check(p: float, c: float) -> None:
    if not (isinstance(p, (int, float)) and 0.0 < p < 1.0):
        raise ValueError(f"probability: expected a number in (0, 1), got {p!r}")
    if not (isinstance(c, (int, float)) and 0.5 <= c < 1.0):
        raise ValueError(f"confidence: expected a number in [0.5, 1), got {c!r}")


def _logpmf(k: int, n: int, q: float) -> float:
    """log P(X = k), X ~ Binomial(n, q), 0 < q < 1."""
    return (math.lgamma(n + 1) - math.lgamma(k + 1) - math.lgamma(n - k + 1)
            + k * math.log(q) + (n - k) * math.log1p(-q))


def binom_cdf(k: int, n: int, q: float) -> float:
    """P(X ≤ k) for X ~ Binomial(n, q)."""
    if k < 0:
        return 0.0
    if k >= n:
        return 1.0
    return min(1.0, math.fsum(math.exp(_logpmf(j, n, q)) for j in range(k + 1)))


def binom_sf(k: int, n: int, q: float) -> float:
    """P(X ≥ k) for X ~ Binomial(n, q), summed directly (no 1 − cdf cancellation)."""
    if k <= 0:
        return 1.0
    if k > n:
        return 0.0
    return min(1.0, math.fsum(math.exp(_logpmf(j, n, q)) for j in range(k, n + 1)))


def zero_failure_n(p: float, c: float) -> int:
    """N₀ = ⌈ln(1 − c)/ln p⌉: samples needed, all successful, to show P(success) ≥ p at confidence c."""
    _check(p, c)
    x = math.log1p(-c) / math.log(p)
    n = math.ceil(x - 1e-12)              # guard against x = integer + rounding
    return n if p ** n <= 1 - c else n + 1


def plan_n(k: int, p: float, c: float) -> int:
    """Smallest N such that P(X ≤ k | N, 1 − p) ≤ 1 − c (k allowed failures)."""
    _check(p, c)
    if k < 0:
        raise ValueError(f"failures: expected k >= 0, got {k}")
    q = 1.0 - p
    lo = zero_failure_n(p, c) if k == 0 else plan_n(k - 1, p, c) + 1
    if k == 0:
        return lo
    hi = lo
    while binom_cdf(k, hi, q) > 1 - c:   # the cdf decreases with N: bracket, then bisect
        lo, hi = hi, hi * 2
        if hi > N_LIMIT:
            raise ValueError(f"plan: more than {N_LIMIT} samples needed for {k} failures")
    while lo < hi:
        mid = (lo + hi) // 2
        if binom_cdf(k, mid, q) <= 1 - c:
            hi = mid
        else:
            lo = mid + 1
    return lo


def k_max(n: int, p: float, c: float) -> int:
    """Largest number of failures in n samples that still demonstrates (p, c); −1 if none (n < N₀)."""
    _check(p, c)
    q = 1.0 - p
    k = -1
    while k + 1 <= n and binom_cdf(k + 1, n, q) <= 1 - c:
        k += 1
    return k


def clopper_pearson(n: int, f: int, c: float) -> tuple[float, float]:
    """One-sided Clopper–Pearson bounds (each at level c) on the success probability from f failures
    in n samples: (lower, upper)."""
    from scipy.stats import beta
    s = n - f
    lo = 0.0 if s == 0 else float(beta.ppf(1 - c, s, f + 1))
    hi = 1.0 if f == 0 else float(beta.ppf(c, s + 1, f))
    return lo, hi


def verdict(n: int, f: int, p: float, c: float) -> str:
    """``pass`` / ``fail`` / ``not-enough-samples`` for f failures in n samples (module docstring)."""
    _check(p, c)
    if not 0 <= f <= n:
        raise ValueError(f"failures: expected 0 <= f <= n, got f = {f}, n = {n}")
    q = 1.0 - p
    if binom_cdf(f, n, q) <= 1 - c:
        return PASS
    if binom_sf(f, n, q) <= 1 - c:
        return FAIL
    return MORE


def needed_n(f: int, p: float, c: float) -> int:
    """Samples needed to pass if no further failure occurs beyond the f already seen."""
    return plan_n(f, p, c)
