"""The numbers of the fair comparison (the page's "A fair comparison" section): per plant ×
path the IAE of each law over the seeds with its 95 % t-interval, and each adaptive law paired
with the tuned fixed gain over the (plant × path) cells, by kind of plant.  Pure: a finished
fair sweep's rows in, plain values out (statistics from :mod:`.stats`).

The unit of a paired comparison is a (plant, path) cell, its IAE the mean over the seeds both
laws have (paired by seed): on a noiseless plant the seeds are the same run, so counting them
as pairs would count one comparison five times.  A cell where one law diverged (a non-finite
IAE on a shared seed) counts as that law higher; the comparison says how many cells were
counted so and how many were left out (:class:`Comparison`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from zentrack.deploy.experiments.study import stats
from zentrack.deploy.experiments.study.rows import Sweep, finite, sel

#: kinds of plant, in the page's order
KINDS = (
    "no mismatch",
    "actuator-gain error",
    "delay",
    "noise",
    "delay + noise",
    "changes during the run",
)
ALL = "all plants"
#: the confidence level of the intervals, the significance level of the verdict
LEVEL, ALPHA = 0.95, 0.05


def plant_kind(fields: Mapping[str, Any]) -> str:
    """What a plant variant adds to the nominal model: scheduled events (it changes during the
    run), an actuator-gain error, a command delay, odometry noise — or nothing (the nominal
    kinematic plant and the P3-DX model as identified)."""
    if fields.get("events"):
        return KINDS[5]
    if any(float(fields.get(g, 1.0)) != 1.0 for g in ("gain_v", "gain_w")):
        return KINDS[1]
    delay = int(fields.get("delay_ticks", 0) or 0) > 0
    noise = any(float(fields.get(f, 0) or 0) > 0 for f in ("noise_xy", "noise_theta"))
    return KINDS[4] if delay and noise else KINDS[2] if delay else KINDS[3] if noise else KINDS[0]


def iae_ci(sw: Sweep, controller: str, trajectory: str, plant: str) -> stats.MeanCI | None:
    """IAE of a cell over its seeds (finite values): mean and 95 % t-interval (half-width 0
    when the seeds agree, NaN with one seed); None when no seed is finite."""
    vs = [
        r["iae"]
        for r in sel(sw, controller=controller, trajectory=trajectory, plant=plant)
        if finite(r.get("iae"))
    ]
    return stats.mean_ci(vs, LEVEL) if vs else None


def seeds_differ(ci: stats.MeanCI | None, rel: float = 1e-9) -> bool:
    return (
        ci is not None
        and ci.n > 1
        and math.isfinite(ci.std)
        and ci.std > rel * max(abs(ci.mean), 1.0)
    )


@dataclass(frozen=True)
class Comparison:
    """Law A against law B over n (plant × path) cells: A lower / higher / equal, the median
    of (A − B)/B, the exact two-sided sign test.  Of the n cells, ``a_diverged`` count as A
    higher and ``b_diverged`` as A lower because that side's IAE is not finite on some of
    the shared seeds (it diverged); ``left_out`` cells are not among the n (no shared seed,
    or both sides not finite)."""

    a: str
    b: str
    group: str
    n: int
    lower: int
    higher: int
    ties: int
    median_rel: float
    p_sign: float
    a_diverged: int = 0
    b_diverged: int = 0
    left_out: int = 0


def _iae_by_seed(sw: Sweep, controller: str, trajectory: str, plant: str) -> dict[Any, float]:
    out: dict[Any, float] = {}
    for r in sel(sw, controller=controller, trajectory=trajectory, plant=plant):
        v = r.get("iae")
        out[r["seed"]] = float(v) if isinstance(v, int | float) and finite(v) else math.inf
    return out


def paired_cell(sw: Sweep, a: str, b: str, trajectory: str, plant: str) -> tuple[float, float]:
    """A's and B's IAE on one cell, each the mean over the seeds both have (paired by seed);
    inf for a side whose IAE is not finite on one of those seeds; (NaN, NaN) with no shared
    seed."""
    sa, sb = _iae_by_seed(sw, a, trajectory, plant), _iae_by_seed(sw, b, trajectory, plant)
    seeds = sorted(set(sa) & set(sb), key=str)
    if not seeds:
        return math.nan, math.nan
    return (
        float(np.mean([sa[s] for s in seeds])),
        float(np.mean([sb[s] for s in seeds])),
    )


def compare(sw: Sweep, a: str, b: str, plants: Sequence[str], group: str) -> Comparison:
    """A against B on every (plant, path) cell of ``plants``, paired by seed
    (:func:`paired_cell`); |A − B| ≤ 1e-9·B counts as a tie.  A cell where exactly one side
    is not finite (diverged) counts as that side higher (relative difference ±inf); a cell
    with no shared seed or neither side finite is left out (counted in ``left_out``)."""
    xa, xb = [], []
    left_out = 0
    for pl in plants:
        for t in sw.trajectories:
            va, vb = paired_cell(sw, a, b, t, pl)
            if math.isnan(va) or (math.isinf(va) and math.isinf(vb)):
                left_out += 1
                continue
            xa.append(va)
            xb.append(vb)
    if not xa:
        return Comparison(a, b, group, 0, 0, 0, 0, math.nan, 1.0, left_out=left_out)
    aa, bb = np.asarray(xa), np.asarray(xb)
    a_div, b_div = np.isinf(aa), np.isinf(bb)
    both = ~a_div & ~b_div
    d = np.where(both, aa - bb, 0.0)
    tie = 1e-9 * np.abs(np.where(both, bb, 1.0))
    lower = int(np.count_nonzero(both & (d < -tie))) + int(np.count_nonzero(b_div))
    higher = int(np.count_nonzero(both & (d > tie))) + int(np.count_nonzero(a_div))
    # a tie is no difference, not rounding; a diverged side is an infinite difference
    rel = np.where(np.abs(d) <= tie, 0.0, d / np.where(both, bb, 1.0))
    rel = np.where(a_div, math.inf, np.where(b_div, -math.inf, rel))
    return Comparison(
        a,
        b,
        group,
        len(d),
        lower,
        higher,
        len(d) - lower - higher,
        float(np.median(rel)),
        stats.sign_test_p(higher, lower),
        int(np.count_nonzero(a_div)),
        int(np.count_nonzero(b_div)),
        left_out,
    )


def kinds_of(sw: Sweep) -> dict[str, list[str]]:
    """The sweep's plants by :func:`plant_kind`, in :data:`KINDS` order (kinds it has)."""
    out: dict[str, list[str]] = {}
    for k in KINDS:
        ps = [p for p in sw.plants if plant_kind(sw.plant_fields.get(p, {})) == k]
        if ps:
            out[k] = ps
    return out


def comparisons(sw: Sweep, laws: Sequence[str], ref: str) -> dict[str, list[Comparison]]:
    """Per law, its comparison with ``ref`` on each kind of plant and then on all plants."""
    kinds = kinds_of(sw)
    return {
        a: [compare(sw, a, ref, ps, k) for k, ps in kinds.items()]
        + [compare(sw, a, ref, sw.plants, ALL)]
        for a in laws
    }


def verdict(cs: Sequence[Comparison]) -> dict[str, list[Comparison]]:
    """A law's kinds of plant (not "all plants") sorted into ``wins`` (lower IAE on most cells
    and a negative median difference), ``losses`` (higher on most, positive median) and
    ``even`` (the rest)."""
    out: dict[str, list[Comparison]] = {"wins": [], "losses": [], "even": []}
    for c in cs:
        if c.group == ALL or c.n == 0:
            continue
        if c.lower > c.higher and c.median_rel < 0:
            out["wins"].append(c)
        elif c.higher > c.lower and c.median_rel > 0:
            out["losses"].append(c)
        else:
            out["even"].append(c)
    return out


def overall(cs: Sequence[Comparison]) -> Comparison:
    return next(c for c in cs if c.group == ALL)


def n_seeds_differ(sw: Sweep, controllers: Sequence[str]) -> int:
    """(plant × path) cells where the seeds of at least one of the controllers differ."""
    return sum(
        any(seeds_differ(iae_ci(sw, c, t, pl)) for c in controllers)
        for pl in sw.plants
        for t in sw.trajectories
    )


def plants_seeds_differ(sw: Sweep, controllers: Sequence[str]) -> list[str]:
    """The plants on which the seeds of some controller on some path differ."""
    return [
        pl
        for pl in sw.plants
        if any(seeds_differ(iae_ci(sw, c, t, pl)) for c in controllers for t in sw.trajectories)
    ]


def largest(cs: Sequence[Comparison]) -> float:
    """The largest |median relative difference| of some comparisons (0 if none)."""
    return max((abs(c.median_rel) for c in cs if math.isfinite(c.median_rel)), default=0.0)


__all__ = [
    "ALL",
    "ALPHA",
    "KINDS",
    "LEVEL",
    "Comparison",
    "compare",
    "comparisons",
    "iae_ci",
    "kinds_of",
    "largest",
    "n_seeds_differ",
    "overall",
    "paired_cell",
    "plant_kind",
    "plants_seeds_differ",
    "seeds_differ",
    "verdict",
]
