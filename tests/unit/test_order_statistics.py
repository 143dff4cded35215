"""Order statistics (Hanson & Beard, NASA/TP-2010-216447): published sample sizes and a brute-force
binomial check of the k-failure plans and the verdict."""
import math

import pytest

from symascent.analysis import order_statistics as vs


@pytest.mark.parametrize("p,c,n", [(0.95, 0.95, 59), (0.9973, 0.90, 852), (0.9973, 0.95, 1109),
                                   (0.99, 0.95, 299), (0.999, 0.90, 2302)])
def test_published_zero_failure_sample_sizes(p, c, n):
    assert vs.zero_failure_n(p, c) == n
    assert vs.plan_n(0, p, c) == n


def test_wilks_95_95_plans_for_one_to_four_failures():
    # the classic one-sided 95 %/95 % tolerance-limit sizes (Wilks 1941; Hanson & Beard Table 1)
    assert [vs.plan_n(k, 0.95, 0.95) for k in range(5)] == [59, 93, 124, 153, 181]


def brute_cdf(k, n, q):
    return sum(math.comb(n, j) * q ** j * (1 - q) ** (n - j) for j in range(k + 1))


@pytest.mark.parametrize("p,c", [(0.95, 0.95), (0.9973, 0.90), (0.99, 0.99)])
def test_one_failure_plan_is_the_brute_force_binomial_minimum(p, c):
    n = vs.plan_n(1, p, c)
    assert brute_cdf(1, n, 1 - p) <= 1 - c < brute_cdf(1, n - 1, 1 - p)
    assert abs(vs.binom_cdf(1, n, 1 - p) - brute_cdf(1, n, 1 - p)) < 1e-12


def test_k_max_and_verdicts_against_brute_force():
    p, c = 0.95, 0.95
    for n in (40, 59, 92, 93, 130):
        k = vs.k_max(n, p, c)
        assert k == max([j for j in range(n + 1) if brute_cdf(j, n, 1 - p) <= 1 - c], default=-1)
        for f in range(15):
            v = vs.verdict(n, f, p, c)
            if brute_cdf(f, n, 1 - p) <= 1 - c:
                assert v == vs.PASS
            elif 1 - brute_cdf(f - 1, n, 1 - p) <= 1 - c:
                assert v == vs.FAIL
            else:
                assert v == vs.MORE
    assert vs.verdict(58, 0, p, c) == vs.MORE and vs.verdict(59, 0, p, c) == vs.PASS
    assert vs.verdict(59, 1, p, c) == vs.MORE and vs.verdict(59, 8, p, c) == vs.FAIL


def test_verdict_agrees_with_clopper_pearson_bounds():
    p, c = 0.99, 0.90
    for n, f in ((230, 0), (229, 0), (500, 2), (500, 10), (300, 7), (100, 1)):
        lo, hi = vs.clopper_pearson(n, f, c)
        v = vs.verdict(n, f, p, c)
        assert (v == vs.PASS) == (lo >= p)
        assert (v == vs.FAIL) == (hi < p)


@pytest.mark.parametrize("p,c", [(1.0, 0.9), (0.0, 0.9), (0.9, 1.0), (0.9, 0.3)])
def test_bad_probability_or_confidence_is_rejected(p, c):
    with pytest.raises(ValueError, match="probability|confidence"):
        vs.zero_failure_n(p, c)
