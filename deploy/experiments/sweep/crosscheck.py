"""The proof through processes of an in-process sweep: a sample of its cells run once more
through the real launcher, each launched row compared with its in-process row.

:func:`sample` chooses the cells: at least one per controller × trajectory, then more at
random up to the fraction; the choice is a function of the plan alone (a fixed seed,
:data:`SEED`), so a resumed sweep checks the same cells.  :func:`compare` is the check: the
status and every metric (``rows.METRICS``) and the per-run numbers of :data:`CHECKED` within
``rows.INPROC_TOLERANCE`` (``rows.max_deviation``'s rule: a number or finite in one and not the other is
an infinite difference).  A mismatch marks the row failed (and ``zentrack sweep`` exits 1).
"""

from __future__ import annotations

import math
import random
from dataclasses import replace
from typing import Any

from zentrack.deploy.experiments.sweep.grid import Case, Launch, pack
from zentrack.deploy.experiments.sweep.rows import INPROC_TOLERANCE, METRICS, max_deviation
from zentrack.deploy.experiments.sweep.spec import SweepDef

#: the seed of the sample's choice
SEED = 0
#: the columns compared besides METRICS and the status
CHECKED = ("rho0", "settle_5cm", "kx_min", "kx_max", "ky_min", "ky_max", "saturated")


def sample(cases: list[Case], fraction: float) -> list[Case]:
    """The cells to cross-check (in plan order): ``ceil(fraction × n)`` of them, and at least
    one of every controller × trajectory; none when ``fraction`` is 0."""
    if fraction <= 0 or not cases:
        return []
    rng = random.Random(SEED)
    groups: dict[tuple[str, str], list[Case]] = {}
    for c in cases:
        groups.setdefault((c.controller.name, c.trajectory.name), []).append(c)
    chosen = {rng.choice(g).run for _, g in sorted(groups.items())}
    want = min(len(cases), math.ceil(fraction * len(cases)))
    rest = [c.run for c in cases if c.run not in chosen]
    if want > len(chosen):
        chosen |= set(rng.sample(rest, want - len(chosen)))
    return [c for c in cases if c.run in chosen]


def launches(cases: list[Case], per_launch: int, shared: bool = False) -> list[Launch]:
    """The sample packed into launches of the launcher (per seed, ids ``x-s<seed>…``); the
    cases are copies naming their cross-check launch.  ``shared``: each launch's robots share
    their processes (``robots_per_process`` = its robots: one sim, one trajectory and one
    controller process per controller name, every message still over Zenoh between them)."""
    by_seed: dict[int, list[Case]] = {}
    for c in cases:
        by_seed.setdefault(c.seed, []).append(c)
    out: list[Launch] = []
    for seed, cs in sorted(by_seed.items()):
        for lc in pack([replace(c) for c in cs], seed, per_launch, f"x-s{seed}"):
            lc.robots_per_process = lc.n if shared else None
            out.append(lc)
    return out


def check_launches(sw: SweepDef, cases: list[Case], fraction: float) -> list[Launch]:
    """The cross-check launches of a sweep's ``cases``: the :func:`sample` of ``fraction``
    packed by :func:`launches`, each launch's robots sharing their processes unless the
    sweep's ``[scenario]`` sets ``robots_per_process`` itself (then that holds)."""
    shared = "robots_per_process" not in sw.scenario
    return launches(sample(cases, fraction), sw.robots_per_launch, shared)


def compare(
    inproc: dict[str, Any], launched: dict[str, Any], tol: float = INPROC_TOLERANCE
) -> tuple[float, str | None]:
    """(largest difference, why they disagree or None) of a cell's two rows."""
    dev = max_deviation(inproc, launched, (*METRICS, *CHECKED))
    if launched.get("status") != inproc.get("status"):
        return dev, (
            f"status {launched.get('status')} through processes"
            + (f" ({launched['note']})" if launched.get("note") else "")
            + f", {inproc.get('status')} in process"
        )
    if not dev <= tol:
        worst = max(
            (k for k in (*METRICS, *CHECKED) if max_deviation(inproc, launched, (k,)) == dev),
            key=str,
        )
        return dev, f"{worst} differs by {dev:.3g} (> {tol:g}) through processes"
    return dev, None


def merge(
    rows: dict[int, dict[str, Any]], checked: dict[int, dict[str, Any]]
) -> list[dict[str, Any]]:
    """The in-process rows with their cross-check: ``inproc_dev`` the difference to the
    launched row; a mismatch makes the row failed, its note says why.  Returns the
    mismatches (``run``, cell, why)."""
    bad = []
    for run, lrow in sorted(checked.items()):
        row = rows.get(run)
        if row is None:
            continue
        dev, why = compare(row, lrow)
        row["inproc_dev"] = dev
        if not row.get("log"):
            row["log"] = lrow.get("log", "")
        if why is not None:
            note = f"cross-check through processes failed: {why}"
            row["note"] = "; ".join(n for n in (row.get("note"), note) if n)
            row["status"] = "failed"
            bad.append(
                {"run": run, "robot": row.get("robot"), "launch": lrow.get("launch"), "why": why}
            )
    return bad


def compare_tables(
    a: list[dict[str, Any]], b: list[dict[str, Any]], tol: float = INPROC_TOLERANCE
) -> tuple[float, list[str]]:
    """Two tables of the same sweep, cell by cell (:func:`compare`): the largest difference
    and what disagrees (a cell missing from one, another status, a metric beyond ``tol``)."""
    by_b = {r["run"]: r for r in b}
    worst, bad = 0.0, []
    for r in a:
        o = by_b.pop(r["run"], None)
        if o is None:
            bad.append(f"run {r['run']}: only in the first table")
            continue
        dev, why = compare(r, o, tol)
        worst = max(worst, dev)
        if why is not None:
            bad.append(f"run {r['run']} ({r.get('robot')}, seed {r.get('seed')}): {why}")
    bad += [f"run {run}: only in the second table" for run in sorted(by_b)]
    return worst, bad


__all__ = [
    "CHECKED",
    "SEED",
    "check_launches",
    "compare",
    "compare_tables",
    "launches",
    "merge",
    "sample",
]
