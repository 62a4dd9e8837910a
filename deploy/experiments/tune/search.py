"""The search: Optuna's seeded TPE sampler asks ``batch`` trials at a time, their cells run
as Dask tasks (:mod:`.evaluate`), the results are told in trial order — so a seed gives the
same trials, and the same best, whatever the number of workers.  Then the outputs: the tuned
controller as a sweep ``[[controllers]]`` table (``tomli-w``), a JSON report and its figure."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from zentrack.analysis.plots import plot_tune, save
from zentrack.deploy.experiments.tune.evaluate import aggregate, evaluate_many
from zentrack.deploy.experiments.tune.spec import TuneDef


@dataclass
class TuneResult:
    td: TuneDef
    trials: list[dict[str, Any]]
    best: dict[str, Any]
    sampler: dict[str, Any]


def _study(seed: int) -> Any:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    # TPE: built into Optuna (no other dependency), works for one parameter (CMA-ES does not:
    # Optuna's CmaEsSampler falls back to independent sampling below two dimensions), and is
    # deterministic for a seed when the asks and tells come in a fixed order
    sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True, n_startup_trials=10)
    return optuna.create_study(direction="minimize", sampler=sampler)


def run_tune(
    td: TuneDef,
    client: Any,
    trials: int | None = None,
    seed: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> TuneResult:
    """``trials`` (default the file's) trials, ``batch`` at a time, on ``client`` (None: in
    this process)."""
    import optuna

    n = td.trials if trials is None else trials
    seed = td.seed if seed is None else seed
    study = _study(seed)
    dists = {
        k: optuna.distributions.FloatDistribution(d.low, d.high, log=d.log)
        for k, d in td.search.items()
    }
    done: list[dict[str, Any]] = []
    while len(done) < n:
        asked = [study.ask(dists) for _ in range(min(td.batch, n - len(done)))]
        values = [dict(t.params) for t in asked]
        scores = evaluate_many(client, td, values)
        for t, v, sc in zip(asked, values, scores, strict=True):
            obj = aggregate(td, sc)
            if math.isfinite(obj):
                study.tell(t, obj)
            else:  # a diverged cell: the trial failed, the sampler avoids the region
                study.tell(t, state=optuna.trial.TrialState.FAIL)
            done.append({"number": t.number, "params": v, "objective": obj, "cells": sc})
        if progress is not None:
            best = min(done, key=lambda r: r["objective"])
            progress(
                f"{len(done)}/{n} trials, best {best['objective']:.6g} at "
                + ", ".join(f"{k} = {x:.6g}" for k, x in best["params"].items())
            )
    # the best trial: lowest objective, the earliest among equals
    best = min(done, key=lambda r: (r["objective"], r["number"]))
    return TuneResult(
        td,
        done,
        best,
        {"name": "TPESampler", "seed": seed, "multivariate": True, "batch": td.batch},
    )


def fragment(res: TuneResult) -> str:
    """The tuned controller as a sweep ``[[controllers]]`` table: paste it into a sweep file,
    or its name/law/params under a scenario's ``[[robots.controllers]]``."""
    td = res.td
    head = (
        f"# zentrack tune {td.name}: best of {len(res.trials)} trials (trial "
        f"{res.best['number']}), {td.aggregate} objective {res.best['objective']:.6g} over "
        f"{len(td.cells)} cells\n# a sweep [[controllers]] table; in a scenario, the same "
        "name, law and params go under [[robots.controllers]]\n"
    )
    table = {"label": f"{td.controller} (tuned)", **td.controller_table(res.best["params"])}
    return head + tomli_w.dumps({"controllers": [table]})


def report(res: TuneResult) -> dict[str, Any]:
    td = res.td

    def clean(x: Any) -> Any:  # JSON has no inf: a diverged objective is null
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list):
            return [clean(v) for v in x]
        return x

    return clean(
        {
            "name": td.name,
            "description": td.description,
            "law": td.law,
            "controller": td.controller,
            "fixed": td.fixed,
            "search": {
                k: {"low": d.low, "high": d.high, "log": d.log} for k, d in td.search.items()
            },
            "objective": {
                "aggregate": td.aggregate,
                "cell": "iae + saturation * sat_frac + tv * (tv_v + tv_w)",
                "penalties": {"saturation": td.penalties.saturation, "tv": td.penalties.tv},
                "cells": [
                    {"plant": c.plant, "trajectory": c.trajectory, "seed": c.seed} for c in td.cells
                ],
                "duration": td.cells[0].duration,
                "T": td.cells[0].T,
            },
            "sampler": res.sampler,
            "best": {**res.best, "law_params": td.law_params(res.best["params"])},
            "trials": res.trials,
        }
    )


def write_outputs(res: TuneResult, out: Path) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    frag, rep = out / "tuned.toml", out / "tune.json"
    frag.write_text(fragment(res))
    rep.write_text(json.dumps(report(res), indent=2) + "\n")
    return frag, rep


def write_figures(res: TuneResult, out: Path) -> list[Path]:
    """``tune.png`` and ``tune.svg`` beside ``tune.json``: the objective over the trials (and
    the best so far), then over each searched parameter (analysis/plots.py)."""
    return save(plot_tune(report(res)), out / "tune")


__all__ = ["TuneResult", "fragment", "report", "run_tune", "write_figures", "write_outputs"]
