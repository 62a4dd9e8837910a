"""The objective of a tune: a trial's parameters × the cells (plants × paths × seeds), each
cell one in-process run of the pure core (:func:`~zentrack.control.simulate.simulate_robot`
on the plant the robot's backend steps, :func:`~zentrack.components.backend.stepping`: a
``mujoco`` cell steps its MuJoCo model, as ``zentrack simulate`` does),
scored with the metrics every tool uses (:mod:`zentrack.analysis.metrics`), as Dask tasks on
the sweep engine's client (:func:`zentrack.deploy.experiments.sweep.engine.open_client`: a local cluster,
or a running one)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from zentrack.analysis.metrics import result_row
from zentrack.config.backends import stepping
from zentrack.control.simulate import simulate_robot
from zentrack.deploy.experiments.sweep.engine import compute_resources
from zentrack.deploy.experiments.tune.spec import Cell, Penalties, TuneDef, controller_scenario


def cell_score(cell: Cell, td: TuneDef, values: dict[str, float]) -> dict[str, Any]:
    """One cell under one trial's values: IAE, saturation fraction, TV of the applied command,
    and the cell's objective IAE + w_sat·sat + w_tv·tv (non-finite: ``inf``, a diverged run).
    Pure; runs where the task runs (a Dask worker)."""
    robot = replace(cell.robot, controllers=(controller_scenario(td, values),))
    res = simulate_robot(stepping(robot), T=cell.T, duration=cell.duration, seed=cell.seed)
    row = result_row(res)
    sat = np.logical_or(res.applied["sat_v"], res.applied["sat_w"])
    sat_frac = float(np.count_nonzero(sat)) / max(1, len(sat))
    tv = float(row["tv_v"] + row["tv_w"])
    return {
        "plant": cell.plant,
        "trajectory": cell.trajectory,
        "seed": cell.seed,
        "iae": float(row["iae"]),
        "sat_frac": sat_frac,
        "tv": tv,
        "objective": objective_of(float(row["iae"]), sat_frac, tv, td.penalties),
    }


def objective_of(iae: float, sat_frac: float, tv: float, pen: Penalties) -> float:
    value = iae + pen.saturation * sat_frac + pen.tv * tv
    return value if math.isfinite(value) else math.inf


def aggregate(td: TuneDef, scores: Sequence[dict[str, Any]]) -> float:
    """The trial's objective: the mean, or the worst (largest), of its cells'."""
    values = [s["objective"] for s in scores]
    return max(values) if td.aggregate == "worst" else float(sum(values) / len(values))


def evaluate_many(
    client: Any, td: TuneDef, trials: Sequence[dict[str, float]]
) -> list[list[dict[str, Any]]]:
    """Every cell of every trial as one task each, submitted at once, gathered in order: the
    scores of each trial, cell by cell (``client`` None: in this process, one by one)."""
    if client is None:
        return [[cell_score(c, td, v) for c in td.cells] for v in trials]
    # the definition once to each worker (a fresh key: one of an earlier call may be going)
    tdf = client.scatter(td, broadcast=True, hash=False)
    cpu = compute_resources(client)
    futures = [
        [client.submit(cell_score, c, tdf, v, pure=False, resources=cpu) for c in td.cells]
        for v in trials
    ]
    return [client.gather(fs) for fs in futures]


def evaluate(
    values: dict[str, float], td: TuneDef, client: Any = None
) -> tuple[float, list[dict[str, Any]]]:
    """One trial: its objective and the cells' breakdown."""
    scores = evaluate_many(client, td, [values])[0]
    return aggregate(td, scores), scores


__all__ = ["aggregate", "cell_score", "evaluate", "evaluate_many", "objective_of"]
