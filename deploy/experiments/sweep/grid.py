"""The plan of a sweep, as data: grid points (:class:`Case`) packed into launches
(:class:`Launch`), the scenario table of each launch, checked with the scenario loader before
anything starts, and written as TOML (``tomli-w``: the launcher takes a TOML file)."""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass
from typing import Any

import tomli_w

from zentrack.config.scenario import ScenarioError, load_scenario
from zentrack.deploy.experiments.sweep.spec import (
    ControllerVariant,
    SweepDef,
    SweepError,
    Variant,
    deep_merge,
    robot_fields,
)


@dataclass
class Case:
    """One grid point: one robot with one controller in one launch."""

    run: int
    controller: ControllerVariant
    trajectory: Variant
    plant: Variant
    offset: Variant
    seed: int
    robot: str
    launch: str = ""

    def ident(self) -> dict[str, Any]:
        return {
            "run": self.run,
            "controller": self.controller.label,
            "law": self.controller.law,
            "params": json.dumps(self.controller.params, sort_keys=True),
            "trajectory": self.trajectory.label,
            "offset": self.offset.label,
            "plant": self.plant.label,
            "seed": self.seed,
        }


@dataclass
class Launch:
    id: str
    seed: int
    cases: list[Case]
    #: robots that share a sim, a trajectory and a controller process (the scenario's
    #: ``robots_per_process``); None: the sweep's ``[scenario]`` says (default 1)
    robots_per_process: int | None = None

    @property
    def n(self) -> int:
        return len(self.cases)


def plan(sw: SweepDef) -> list[Launch]:
    """Every grid point, packed into launches (per seed, at most ``robots_per_launch`` each,
    balanced; trajectory-major order so that a launch mostly holds one trajectory)."""
    multi_offset = len(sw.offsets) > 1
    launches: list[Launch] = []
    run = 0
    for seed in sw.seeds:
        cases: list[Case] = []
        for t in sw.trajectories:
            for o in sw.offsets:
                for p in sw.plants:
                    for c in sw.controllers:
                        parts = [t.name, *([o.name] if multi_offset else []), p.name, c.name]
                        cases.append(Case(run, c, t, p, o, seed, "-".join(parts)))
                        run += 1
        launches += pack(cases, seed, sw.robots_per_launch, f"s{seed}")
    return launches


def pack(cases: list[Case], seed: int, per_launch: int, prefix: str) -> list[Launch]:
    """Cells of one seed in launches of at most ``per_launch`` (balanced), named
    ``<prefix>-01``, … (``<prefix>`` when one is enough); sets each case's ``launch``."""
    launches: list[Launch] = []
    n_l = max(1, math.ceil(len(cases) / per_launch))
    size = math.ceil(len(cases) / n_l)
    for j in range(n_l):
        chunk = cases[j * size : (j + 1) * size]
        if not chunk:
            continue
        lid = f"{prefix}-{j + 1:02d}" if n_l > 1 else prefix
        for case in chunk:
            case.launch = lid
        launches.append(Launch(lid, seed, chunk))
    return launches


def robot_table(sw: SweepDef, c: Case) -> dict[str, Any]:
    """The ``[[robots]]`` table of one grid point (the sweep's ``defaults`` merged under)."""
    traj = dict(c.trajectory.fields)
    dx = float(c.offset.fields.get("dx", 0.0))
    dy = float(c.offset.fields.get("dy", 0.0))
    if dx or dy:
        traj["cx"] = float(traj.get("cx", 0.0)) + dx
        traj["cy"] = float(traj.get("cy", 0.0)) + dy
    own = {
        "name": c.robot,
        "trajectory": traj,
        **robot_fields(c.plant.fields),  # plant, or a world's backend and options
        "controllers": [
            {"name": c.controller.name, "law": c.controller.law, "params": c.controller.params}
        ],
    }
    return deep_merge(sw.defaults, own)


def scenario_doc(sw: SweepDef, launch: Launch) -> dict[str, Any]:
    """The scenario table of one launch."""
    doc: dict[str, Any] = {
        "name": f"{sw.name}-{launch.id}",
        "description": f"sweep {sw.name}, launch {launch.id}: {launch.n} robots",
        "duration": sw.duration,
        "T": sw.T,
        "timing": "lockstep",
        "seed": launch.seed,
        "lockstep_timeout": sw.lockstep_timeout,
        **copy.deepcopy(sw.scenario),
    }
    if launch.robots_per_process is not None:
        doc["robots_per_process"] = launch.robots_per_process
    # launches run beside each other and the in-process cells: no CPU placement (each
    # would put its tick on CPU 0) unless the sweep's [scenario] asks for it
    doc.setdefault("pin_cpus", "off")
    doc["robots"] = [robot_table(sw, c) for c in launch.cases]
    return doc


def check_plan(sw: SweepDef, launches: list[Launch]) -> None:
    """Type every generated scenario with the scenario loader before anything starts."""
    for lc in launches:
        try:
            load_scenario(scenario_doc(sw, lc))
        except ScenarioError as e:
            raise SweepError(f"launch {lc.id}: {e}") from None


def plan_rows(launches: list[Launch]) -> list[dict[str, Any]]:
    """``plan.json``: every grid point, its robot and its launch."""
    return [
        {**c.ident(), "robot": c.robot, "launch": c.launch} for lc in launches for c in lc.cases
    ]


def plan_text(sw: SweepDef, launches: list[Launch]) -> str:
    """``zentrack sweep --plan``: the launches and their robots."""
    lines = [f"sweep {sw.name}: {sw.n_runs} runs in {len(launches)} launches"]
    lines += [
        f"  {lc.id}: seed {lc.seed}, {lc.n} robots: " + ", ".join(c.robot for c in lc.cases)
        for lc in launches
    ]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------
# TOML output (the launcher takes a TOML file)
# ---------------------------------------------------------------------------------------------


def _check_finite(v: Any) -> None:
    if isinstance(v, float) and not math.isfinite(v):
        raise SweepError(f"cannot write a non-finite number ({v}) to a scenario")
    if isinstance(v, dict):
        for x in v.values():
            _check_finite(x)
    elif isinstance(v, list | tuple):
        for x in v:
            _check_finite(x)


def to_toml(doc: dict[str, Any]) -> str:
    """A table as TOML (``tomli-w``; ``tomllib`` reads it back to the same table).  A scenario
    never holds a non-finite number: refused here, with the sweep's own error."""
    _check_finite(doc)
    try:
        return tomli_w.dumps(doc)
    except TypeError as e:
        raise SweepError(f"cannot write to a scenario: {e}") from None


__all__ = [
    "Case",
    "Launch",
    "check_plan",
    "pack",
    "plan",
    "plan_rows",
    "plan_text",
    "robot_table",
    "scenario_doc",
    "to_toml",
]
