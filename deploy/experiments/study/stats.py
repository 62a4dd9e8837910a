"""Statistics for the fair study: means over seeds with confidence intervals, paired comparisons.

Pure functions on sequences of floats (numpy and ``math`` only).

Why hand-written: scipy is not a dependency of zentrack (it is not installed), and what is
needed is small and exact.  The Student-t distribution is only ever needed here for an
integer number of degrees of freedom (n − 1 seeds), for which its CDF has a closed form
(Abramowitz & Stegun 26.7.3/26.7.4, a finite sum in θ = atan(t/√ν)); its quantile is found
by bisection to machine precision.  The tests check it against values worked out by hand
(ν = 1: the Cauchy quantile tan(π(q − ½)); ν = 2: t = (2q − 1)·√(2 / (1 − (2q − 1)²))).

Choices:

- **Mean over seeds, CI**: the t-interval mean ± t(1 − α/2, n − 1)·s/√n.  With the 3–10
  seeds of a sweep a bootstrap percentile interval is too narrow (it cannot see beyond the
  sample's range); the t-interval is the standard small-sample answer, exact for normal
  errors.  :func:`bootstrap_mean_ci` is there for larger samples or skewed metrics.
- **Paired comparison** (:func:`paired`): per seed (or per cell), d = A − B.  Reported:
  the mean of d with its t-interval, the sign counts (A lower / higher / equal), the exact
  two-sided sign test and the exact sign-flip permutation test of the mean of d (both
  distribution-free; the permutation test is exact by enumerating all 2ⁿ sign patterns for
  n ≤ 16, and beyond that sampled, (hits + 1)/(samples + 1)).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def t_cdf(t: float, dof: int) -> float:
    """P(T ≤ t) for Student's t with an integer number of degrees of freedom ``dof`` ≥ 1."""
    if dof < 1 or int(dof) != dof:
        raise ValueError(f"t_cdf: dof must be a positive integer, got {dof!r}")
    if math.isnan(t):
        return math.nan
    if math.isinf(t):
        return 1.0 if t > 0 else 0.0
    th = math.atan(abs(t) / math.sqrt(dof))
    c2 = math.cos(th) ** 2
    s = math.sin(th)
    if dof % 2 == 1:
        # A&S 26.7.4: A = (2/π)(θ + sinθ·cosθ·[1 + (2/3)cos²θ + (2·4)/(3·5)cos⁴θ + …])
        total, term = 0.0, 1.0
        for j in range(1, (dof - 1) // 2 + 1):
            total += term
            term *= c2 * (2 * j) / (2 * j + 1)
        a = (2.0 / math.pi) * (th + s * math.cos(th) * total) if dof > 1 else 2.0 * th / math.pi
    else:
        # A&S 26.7.3: A = sinθ·[1 + (1/2)cos²θ + (1·3)/(2·4)cos⁴θ + …]
        total, term = 0.0, 1.0
        for j in range(1, dof // 2 + 1):
            total += term
            term *= c2 * (2 * j - 1) / (2 * j)
        a = s * total
    return 0.5 + 0.5 * a if t >= 0 else 0.5 - 0.5 * a


def t_ppf(q: float, dof: int) -> float:
    """The q-quantile of Student's t with integer ``dof`` (bisection on :func:`t_cdf`)."""
    if not 0.0 < q < 1.0:
        raise ValueError(f"t_ppf: q must be in (0, 1), got {q!r}")
    if q < 0.5:
        return -t_ppf(1.0 - q, dof)
    lo, hi = 0.0, 1.0
    while t_cdf(hi, dof) < q:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, dof) < q:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-15 * hi:
            break
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class MeanCI:
    """Mean of n values with a two-sided confidence interval [lo, hi] (``half`` = half-width;
    nan for n = 1, 0 when every value is equal)."""

    n: int
    mean: float
    lo: float
    hi: float
    half: float
    std: float


def _finite(x: Sequence[float]) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim != 1:
        raise ValueError("expected a 1-D sequence of numbers")
    if not np.all(np.isfinite(a)):
        raise ValueError("non-finite value in the sample")
    return a


def mean_ci(x: Sequence[float], level: float = 0.95) -> MeanCI:
    """Mean ± t(1 − α/2, n − 1)·s/√n (s: sample standard deviation, ddof = 1)."""
    a = _finite(x)
    n = len(a)
    if n == 0:
        raise ValueError("mean_ci: empty sample")
    m = float(np.mean(a))
    if n == 1:
        return MeanCI(1, m, math.nan, math.nan, math.nan, math.nan)
    sd = float(np.std(a, ddof=1))
    half = t_ppf(0.5 + level / 2.0, n - 1) * sd / math.sqrt(n)
    return MeanCI(n, m, m - half, m + half, half, sd)


def bootstrap_mean_ci(
    x: Sequence[float], level: float = 0.95, n_boot: int = 10_000, seed: int = 0
) -> MeanCI:
    """Percentile bootstrap interval of the mean (seeded, so reproducible)."""
    a = _finite(x)
    n = len(a)
    if n == 0:
        raise ValueError("bootstrap_mean_ci: empty sample")
    rng = np.random.default_rng(seed)
    means = a[rng.integers(0, n, size=(n_boot, n))].mean(axis=1)
    lo, hi = np.quantile(means, [0.5 - level / 2.0, 0.5 + level / 2.0])
    m = float(np.mean(a))
    sd = float(np.std(a, ddof=1)) if n > 1 else math.nan
    return MeanCI(n, m, float(lo), float(hi), float(hi - lo) / 2.0, sd)


def sign_test_p(n_pos: int, n_neg: int) -> float:
    """Exact two-sided sign test: P(a split at least this uneven | p = ½); ties excluded."""
    n = n_pos + n_neg
    if n == 0:
        return 1.0
    k = min(n_pos, n_neg)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def sign_flip_p(d: Sequence[float], n_max_exact: int = 16, n_samples: int = 100_000) -> float:
    """Two-sided sign-flip permutation test of mean(d) = 0: the fraction of sign patterns whose
    |mean| is at least the observed (exact enumeration for n ≤ ``n_max_exact``)."""
    a = _finite(d)
    n = len(a)
    if n == 0:
        return 1.0
    obs = abs(float(np.sum(a)))
    tol = 1e-12 * max(1.0, float(np.sum(np.abs(a))))
    if n <= n_max_exact:
        signs = np.array(list(itertools.product((1.0, -1.0), repeat=n)))
        return float(np.mean(np.abs(signs @ a) >= obs - tol))
    # sampled: (hits + 1)/(samples + 1), the Monte-Carlo p-value that is never 0 (the
    # observed pattern counts as one of the samples)
    rng = np.random.default_rng(0)
    signs = rng.choice((1.0, -1.0), size=(n_samples, n))
    hits = int(np.count_nonzero(np.abs(signs @ a) >= obs - tol))
    return (hits + 1) / (n_samples + 1)


@dataclass(frozen=True)
class Paired:
    """A − B per pair: ``a_lower`` pairs with A < B, ``a_higher`` with A > B, ``ties``."""

    n: int
    diff: MeanCI
    a_lower: int
    a_higher: int
    ties: int
    p_sign: float
    p_flip: float
    #: mean of d relative to mean of B
    rel: float


def paired(a: Sequence[float], b: Sequence[float], level: float = 0.95, tie: float = 0.0) -> Paired:
    """Paired comparison of A and B (same cells/seeds, same order); |d| ≤ ``tie`` is a tie."""
    aa, bb = _finite(a), _finite(b)
    if len(aa) != len(bb):
        raise ValueError(f"paired: {len(aa)} values of A, {len(bb)} of B")
    d = aa - bb
    lower = int(np.count_nonzero(d < -tie))
    higher = int(np.count_nonzero(d > tie))
    mb = float(np.mean(bb)) if len(bb) else math.nan
    return Paired(
        n=len(d),
        diff=mean_ci(d, level),
        a_lower=lower,
        a_higher=higher,
        ties=len(d) - lower - higher,
        p_sign=sign_test_p(higher, lower),
        p_flip=sign_flip_p(d),
        rel=float(np.mean(d)) / mb if mb else math.nan,
    )


__all__ = [
    "MeanCI",
    "Paired",
    "bootstrap_mean_ci",
    "mean_ci",
    "paired",
    "sign_flip_p",
    "sign_test_p",
    "t_cdf",
    "t_ppf",
]
