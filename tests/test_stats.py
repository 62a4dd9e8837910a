"""deploy/experiments/study/stats.py against answers worked out by hand."""

from __future__ import annotations

import math

import pytest

from zentrack.deploy.experiments.study.stats import (
    bootstrap_mean_ci,
    mean_ci,
    paired,
    sign_flip_p,
    sign_test_p,
    t_cdf,
    t_ppf,
)


def test_t_quantiles_by_hand():
    # ν = 1 is the Cauchy distribution: F⁻¹(q) = tan(π(q − ½))
    assert t_ppf(0.975, 1) == pytest.approx(math.tan(0.475 * math.pi), rel=1e-12)
    # ν = 2: F(t) = ½ + t/(2√(2 + t²))  ⇒  t = (2q − 1)·√(2/(1 − (2q − 1)²))
    for q in (0.6, 0.9, 0.975, 0.995):
        u = 2 * q - 1
        assert t_ppf(q, 2) == pytest.approx(u * math.sqrt(2 / (1 - u * u)), rel=1e-12)
    # symmetry, and towards the normal limit 1.959964 (tables: t(0.975, 1000) = 1.962339)
    assert t_ppf(0.025, 5) == pytest.approx(-t_ppf(0.975, 5), rel=1e-14)
    assert t_ppf(0.975, 1000) == pytest.approx(1.962339, abs=1e-6)


def test_t_cdf_by_hand():
    # ν = 3 at t = √3: θ = atan(t/√3) = π/4, A = (2/π)(θ + sinθ cosθ) = ½ + 1/π
    assert t_cdf(math.sqrt(3), 3) == pytest.approx(0.75 + 0.5 / math.pi, rel=1e-14)
    # ν = 4 at t = 2: θ = π/4, A = sinθ(1 + ½cos²θ) = (√2/2)(5/4)
    assert t_cdf(2.0, 4) == pytest.approx(0.5 + 0.5 * (math.sqrt(2) / 2) * 1.25, rel=1e-14)
    assert t_cdf(0.0, 7) == 0.5
    assert t_cdf(-1.0, 6) == pytest.approx(1.0 - t_cdf(1.0, 6), rel=1e-14)
    assert t_cdf(math.inf, 3) == 1.0 and t_cdf(-math.inf, 3) == 0.0
    with pytest.raises(ValueError):
        t_cdf(1.0, 0)


def test_mean_ci_by_hand():
    # x = 1, 2, 3: mean 2, s = 1, half = t(0.975, 2)/√3, t(0.975, 2) = 0.95·√(2/0.0975)
    ci = mean_ci([1.0, 2.0, 3.0])
    half = 0.95 * math.sqrt(2 / 0.0975) / math.sqrt(3)
    assert (ci.n, ci.mean, ci.std) == (3, 2.0, 1.0)
    assert ci.half == pytest.approx(half, rel=1e-12)
    assert (ci.lo, ci.hi) == pytest.approx((2 - half, 2 + half), rel=1e-12)
    # a 90 % interval is narrower
    assert mean_ci([1.0, 2.0, 3.0], level=0.9).half < ci.half
    one = mean_ci([4.0])
    assert one.mean == 4.0 and math.isnan(one.half)
    assert mean_ci([2.5, 2.5, 2.5]).half == 0.0
    with pytest.raises(ValueError):
        mean_ci([1.0, math.nan])
    with pytest.raises(ValueError):
        mean_ci([])


def test_bootstrap_is_seeded_and_brackets_the_mean():
    x = [1.0, 2.0, 4.0, 8.0, 3.0, 5.0]
    a, b = bootstrap_mean_ci(x, seed=1), bootstrap_mean_ci(x, seed=1)
    assert a == b
    assert a.lo < a.mean < a.hi
    assert a.lo >= min(x) and a.hi <= max(x)  # a percentile bootstrap never leaves the range
    c = bootstrap_mean_ci([3.0, 3.0, 3.0])
    assert c.lo == c.hi == 3.0


def test_sign_tests_by_hand():
    # 5 of 5 one way: P = 2·(½)⁵
    assert sign_test_p(5, 0) == pytest.approx(2 / 32)
    assert sign_test_p(0, 5) == pytest.approx(2 / 32)
    # 4 vs 1: 2·(C(5,0) + C(5,1))/32 = 12/32
    assert sign_test_p(4, 1) == pytest.approx(12 / 32)
    assert sign_test_p(3, 3) == 1.0
    assert sign_test_p(0, 0) == 1.0
    # sign flips of (1, 1, 1, 1): |sum| = 4 only for all + or all −: 2/16
    assert sign_flip_p([1.0, 1.0, 1.0, 1.0]) == pytest.approx(2 / 16)
    # (1, −1): every pattern has |sum| ≥ 0 = observed
    assert sign_flip_p([1.0, -1.0]) == 1.0
    # (2, 3, 1): |sum| = 6 only for all + / all −: 2/8
    assert sign_flip_p([2.0, 3.0, 1.0]) == pytest.approx(0.25)


def test_paired_by_hand():
    # d = A − B = (2, 3, 1): mean 2, s = 1; A higher in all three pairs
    pr = paired([3.0, 5.0, 4.0], [1.0, 2.0, 3.0])
    assert pr.n == 3 and pr.diff.mean == 2.0
    assert pr.diff.half == pytest.approx(0.95 * math.sqrt(2 / 0.0975) / math.sqrt(3), rel=1e-12)
    assert (pr.a_lower, pr.a_higher, pr.ties) == (0, 3, 0)
    assert pr.p_sign == pytest.approx(0.25) and pr.p_flip == pytest.approx(0.25)
    assert pr.rel == pytest.approx(2.0 / 2.0)
    # ties: |d| ≤ tie counts as a tie and leaves the sign test
    pt = paired([1.0, 2.0, 3.0], [1.0, 2.5, 2.0], tie=0.1)
    assert (pt.a_lower, pt.a_higher, pt.ties) == (1, 1, 1)
    with pytest.raises(ValueError):
        paired([1.0], [1.0, 2.0])


def test_sampled_sign_flip_agrees_with_the_exact_one():
    d = [0.3, -0.1, 0.4, 0.2, -0.05, 0.25, 0.1, 0.35, -0.2, 0.15, 0.05, 0.3]
    exact = sign_flip_p(d)
    sampled = sign_flip_p(d, n_max_exact=0, n_samples=20_000)
    assert sampled == pytest.approx(exact, abs=0.01)
    # never 0: (hits + 1)/(samples + 1); all 20 one way is 2/2²⁰ exactly, 1/1001 sampled
    assert sign_flip_p([1.0] * 20, n_samples=1000) == pytest.approx(1 / 1001)
