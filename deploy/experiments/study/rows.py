"""The sweeps' rows: a finished sweep as :class:`Sweep`, selection and per-cell aggregation
(mean over the seeds, spread, worst status), the comparisons of two controllers over the paper
sweep's (trajectory, plant) cells, which runs' logs the page reads and the numbers read from
them (gains over time, the reference's extent).  Pure: rows in, plain
values out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from zentrack.deploy.experiments.sweep import STATUSES

SWEEPS = ("paper", "translation", "fixed_gains", "fair", "physics")
#: controller labels of deploy/sweeps/paper.toml that the claims refer to
BASE, FIX1, PAPER, MIT, FL, MITK1 = "fixed k=0.1", "fixed k=1", "paper", "mit", "fl", "mit k0=1"
MAIN_CTLS = (BASE, FIX1, PAPER, MIT, FL, MITK1)
ADAPTIVE = (PAPER, MIT)
#: the laws whose gains the page follows over time
GAIN_CTLS = (PAPER, MIT, MITK1)
NOMINAL = "nominal"
#: the gain axis of the paper's Figs. 5, 9, 13 (its gain plots)
PAPER_AXIS = (0.0, 5.0)
#: a gain has settled once it stays within this fraction of its total change of its final value
SETTLE_FRAC = 0.1
#: plant fields that make a run depend on its seed
STOCHASTIC_FIELDS = ("noise_xy", "noise_theta", "slip_std", "dropout")

Row = dict[str, Any]
Cells = list[tuple[str, str]]
#: the results of the runs' logs, keyed by (sweep name, row's log, row's robot)
Results = Mapping[tuple[str, str, str], Any]


@dataclass(frozen=True)
class Sweep:
    """The rows of one finished sweep and the axes of its definition."""

    name: str
    folder: str
    rows: list[Row]
    meta: dict[str, Any]
    plants: list[str] = field(default_factory=list)
    trajectories: list[str] = field(default_factory=list)
    controllers: list[str] = field(default_factory=list)
    offsets: list[str] = field(default_factory=list)
    seeds: list[Any] = field(default_factory=list)
    stochastic: frozenset[str] = frozenset()
    plant_fields: dict[str, dict[str, Any]] = field(default_factory=dict)
    ctl_defs: dict[str, dict[str, Any]] = field(default_factory=dict)

    @classmethod
    def of(cls, name: str, folder: str, rows: list[Row], meta: dict[str, Any]) -> Sweep:
        d = meta.get("definition", {})
        return cls(
            name=name,
            folder=folder,
            rows=rows,
            meta=meta,
            plants=[p["label"] for p in d.get("plants", [])],
            trajectories=[t["label"] for t in d.get("trajectories", [])],
            controllers=[c["label"] for c in d.get("controllers", [])],
            offsets=[o["label"] for o in d.get("offsets", [])],
            seeds=list(d.get("seeds", [])),
            stochastic=frozenset(
                p["label"]
                for p in d.get("plants", [])
                if any(float(p["fields"].get(f, 0) or 0) > 0 for f in STOCHASTIC_FIELDS)
            ),
            plant_fields={p["label"]: p["fields"] for p in d.get("plants", [])},
            ctl_defs={c["label"]: c for c in d.get("controllers", [])},
        )

    @property
    def definition(self) -> dict[str, Any]:
        d: dict[str, Any] = self.meta["definition"]
        return d


def finite(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def sel(sw: Sweep, **kw: Any) -> list[Row]:
    """The rows whose fields equal the given values (or are in a given list/tuple/set)."""
    out = sw.rows
    for k, v in kw.items():
        if isinstance(v, list | tuple | set):
            out = [r for r in out if r[k] in v]
        else:
            out = [r for r in out if r[k] == v]
    return out


def _values(sw: Sweep, key: str, kw: dict[str, Any]) -> list[float]:
    return [r[key] for r in sel(sw, **kw) if finite(r.get(key))]


def val(sw: Sweep, key: str, **kw: Any) -> float:
    """Mean of ``key`` over the selected rows (the seeds of a cell); NaN if none is finite."""
    vs = _values(sw, key, kw)
    return float(np.mean(vs)) if vs else math.nan


def spread(sw: Sweep, key: str, **kw: Any) -> float:
    """max − min of ``key`` over the selected rows."""
    vs = _values(sw, key, kw)
    return float(max(vs) - min(vs)) if vs else math.nan


def worst(sw: Sweep, **kw: Any) -> str:
    """The worst status over the selected rows (``missing`` if none)."""
    order = {s: i for i, s in enumerate(STATUSES)}
    sts = [r["status"] for r in sel(sw, **kw)]
    return max(sts, key=lambda s: order[s]) if sts else "missing"


@dataclass(frozen=True)
class Cell:
    """A table cell: the mean over the seeds, the spread (max − min) and the worst status."""

    mean: float
    spread: float
    worst: str


def cell(sw: Sweep, key: str, **kw: Any) -> Cell:
    return Cell(val(sw, key, **kw), spread(sw, key, **kw), worst(sw, **kw))


def source(sw: Sweep, **kw: Any) -> tuple[list[int], list[str]]:
    """The run numbers and the launches of the selected rows (the page's source lines)."""
    rows = sel(sw, **kw)
    return [r["run"] for r in rows], sorted({r["launch"] for r in rows})


def mean(xs: Sequence[float]) -> float:
    return float(np.mean(xs)) if xs else math.nan


# ---------------------------------------------------------------------------------------------
# comparisons over the paper sweep's (trajectory, plant) cells
# ---------------------------------------------------------------------------------------------


def cells(p: Sweep) -> Cells:
    return [(t, pl) for pl in p.plants for t in p.trajectories]


def beats(p: Sweep, a: str, b: str, key: str = "iae", among: Cells | None = None) -> Cells:
    """Cells (trajectory, plant) where controller a has a lower mean ``key`` than b and did not
    diverge (nor fail)."""
    out = []
    for t, pl in among or cells(p):
        va = val(p, key, controller=a, trajectory=t, plant=pl)
        vb = val(p, key, controller=b, trajectory=t, plant=pl)
        if worst(p, controller=a, trajectory=t, plant=pl) in ("diverged", "failed"):
            continue
        if finite(va) and finite(vb) and va < vb:
            out.append((t, pl))
    return out


def more(p: Sweep, a: str, b: str, key: str, among: Cells | None = None) -> Cells:
    """Cells where controller a has a larger mean ``key`` than b."""
    out = []
    for t, pl in among or cells(p):
        va = val(p, key, controller=a, trajectory=t, plant=pl)
        vb = val(p, key, controller=b, trajectory=t, plant=pl)
        if finite(va) and finite(vb) and va > vb:
            out.append((t, pl))
    return out


def rank(p: Sweep, t: str, pl: str) -> list[str]:
    """The main controllers by mean IAE on a cell, best first (missing values last)."""
    vals = [(val(p, "iae", controller=c, trajectory=t, plant=pl), c) for c in MAIN_CTLS]
    return [c for _, c in sorted(vals, key=lambda x: (not finite(x[0]), x[0]))]


def per_traj(p: Sweep, c: str, key: str = "iae", plant: str = NOMINAL) -> list[tuple[float, str]]:
    """(mean, worst status) of a controller on each trajectory of a plant."""
    return [
        (
            val(p, key, controller=c, trajectory=t, plant=plant),
            worst(p, controller=c, trajectory=t, plant=plant),
        )
        for t in p.trajectories
    ]


def n_ticks(sw: Sweep) -> int:
    """Ticks of a run: duration / T, plus the one at t = 0."""
    return round(sw.definition["duration"] / sw.definition["T"]) + 1


# ---------------------------------------------------------------------------------------------
# the logs the page reads, and the numbers read from them
# ---------------------------------------------------------------------------------------------


def figure_rows(p: Sweep, t: Sweep) -> tuple[list[Row], dict[tuple[str, str], list[Row]]]:
    """The runs the figures show: the main controllers on the nominal plant (first seed), and
    per translated offset every controller on the nominal plant on the last trajectory."""
    nominal = []
    for tr in p.trajectories:
        for c in MAIN_CTLS:
            nominal += sel(p, controller=c, trajectory=tr, plant=NOMINAL, seed=p.seeds[0])[:1]
    moved: dict[tuple[str, str], list[Row]] = {}
    for tr in t.trajectories[-1:]:
        for o in t.offsets[1:]:
            rs = [
                r[0]
                for c in t.controllers
                if (r := sel(t, controller=c, trajectory=tr, plant=NOMINAL, offset=o))
            ]
            if rs:
                moved[(tr, o)] = rs
    return nominal, moved


def log_rows(p: Sweep, t: Sweep) -> list[tuple[str, Row]]:
    """(sweep name, row) of every run whose log the page reads."""
    need = [
        (p.name, r[0])
        for tr in p.trajectories
        for c in (*GAIN_CTLS, BASE)
        if (r := sel(p, controller=c, trajectory=tr, plant=NOMINAL, seed=p.seeds[0]))
    ]
    nominal, moved = figure_rows(p, t)
    need += [(p.name, r) for r in nominal]
    need += [(t.name, r) for rs in moved.values() for r in rs]
    return need


def settle_time(t: np.ndarray, k: np.ndarray, frac: float = SETTLE_FRAC) -> float:
    """First time after which k stays within ``frac`` of its total change of its final value."""
    k = np.asarray(k, dtype=float)
    ok = np.isfinite(k)
    if not ok.any():
        return math.nan
    t, k = np.asarray(t, dtype=float)[ok], k[ok]
    change = abs(k[-1] - k[0])
    if change == 0:
        return float(t[0])
    out = np.nonzero(np.abs(k - k[-1]) > frac * change)[0]
    if len(out) == 0:
        return float(t[0])
    return float(t[min(out[-1] + 1, len(t) - 1)])


def gain_stats(t: np.ndarray, k: np.ndarray) -> dict[str, float]:
    """First, largest, smallest and final value of a gain series, and its settle time."""
    k = np.asarray(k, dtype=float)
    return {
        "first": float(k[0]),
        "max": float(np.nanmax(k)),
        "min": float(np.nanmin(k)),
        "final": float(k[-1]),
        "settle": settle_time(t, k),
    }


def gain_rows(p: Sweep, results: Results) -> list[dict[str, Any]]:
    """Per trajectory, adaptive controller and gain axis, the :func:`gain_stats` of the
    nominal run of the first seed (from its log)."""
    out = []
    for t in p.trajectories:
        for c in GAIN_CTLS:
            r = sel(p, controller=c, trajectory=t, plant=NOMINAL, seed=p.seeds[0])
            if not r:
                continue
            res = results[(p.name, r[0]["log"], r[0]["robot"])]
            ctl = next(iter(res.cmd))
            for ax in ("kx", "ky"):
                out.append(
                    {
                        "trajectory": t,
                        "controller": c,
                        "gain": ax,
                        **gain_stats(res.t, res.cmd[ctl][ax]),
                    }
                )
    return out


def ref_extent(p: Sweep, results: Results, traj: str, what: str) -> float:
    """max |yd − cy| (what = 'y') or max |ωd| ('w') of a trajectory, from the log of the
    nominal k = 0.1 run of the first seed."""
    r = sel(p, controller=BASE, trajectory=traj, plant=NOMINAL, seed=p.seeds[0])
    if not r:
        return math.nan
    res = results[(p.name, r[0]["log"], r[0]["robot"])]
    return float(np.nanmax(np.abs(res.ref[what])))
