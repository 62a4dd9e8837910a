"""The physics section (issue 26): the paper's comparison and the fair one on MuJoCo robots.

The study writes the physics sweep (:func:`physics_doc` → ``<runs>/physics.toml``, shipped as
``deploy/sweeps/physics.toml`` when the study writes the docs) from the worlds of
``deploy/sweeps/worlds.toml`` — the analytic nominal and P3-DX plants and the MuJoCo worlds
(``[[plants]]`` with ``backend = "mujoco"``) — with the laws :data:`PHYS_CTLS`, the tuned ones
at the values of the study's tunes.  Its numbers are pure functions of the finished sweep's
rows: each law against a reference (the paper's claims: against k = 0.1 and against FL; §5's:
against the tuned fixed gain), paired by seed over the (plant × path) cells of a group of
plants (:func:`groups`: the analytic plants, each world, all worlds), with the verdict of
:func:`verdict_of` on each; a verdict that differs between the analytic plants and a world is a
*change* (:func:`changes`).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from zentrack.control.trajectories import default_trajectory, sample
from zentrack.deploy.experiments.study import comparison as cmp
from zentrack.deploy.experiments.study.fair import FAIR_SEEDS, FIXED_T, GAIN_T, tuned_controllers
from zentrack.deploy.experiments.study.rows import BASE, FL, MIT, PAPER, Sweep, sel
from zentrack.physics.options import parse_options

#: the physics sweep's controllers (labels): the paper's comparison and §5's tuned laws
PHYS_CTLS = (BASE, PAPER, MIT, FL, FIXED_T, GAIN_T)
#: the hand-written worlds the physics sweep is made of (deploy/sweeps/<name>.toml)
WORLDS = "worlds"
#: the comparisons: (law, reference) — the paper's two claims, then §5's against the tuned
#: fixed gain
PAIRS = (
    (PAPER, BASE),
    (MIT, BASE),
    (PAPER, FL),
    (MIT, FL),
    (MIT, FIXED_T),
    (GAIN_T, FIXED_T),
    (FL, FIXED_T),
)
ANALYTIC, ALL_WORLDS = "analytic plants", "all MuJoCo worlds"
#: a change whose median differences are both below this (relative) is a small one: a tie
#: in all but name, listed apart
SMALL = 0.01


def physics_doc(worlds: Mapping[str, Any], tunes: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The physics sweep (a self-contained sweep document): the worlds file's settings,
    paths and plants, §5's seeds (:data:`~.fair.FAIR_SEEDS`), and :data:`PHYS_CTLS` — the
    worlds file's controllers by label and the tuned ones with ``tunes``' values."""
    doc = {k: copy.deepcopy(v) for k, v in worlds.items() if k != "base"}
    doc["name"] = "physics"
    doc["description"] = (
        "The paper's comparison and the fair one on physics plants: fixed k = 0.1, the printed "
        "law, mit, fl, the tuned fixed gain and gainadapt (tuned on the analytic nominal plant) "
        "on MuJoCo robots and worlds, beside the analytic nominal and P3-DX plants."
    )
    doc["seeds"] = list(FAIR_SEEDS)
    doc["controllers"] = tuned_controllers(PHYS_CTLS, worlds["controllers"], tunes)
    return doc


def physics_header(tunes: Mapping[str, Mapping[str, Any]]) -> str:
    lines = [
        "# The physics sweep (issue 26) — WRITTEN BY `zentrack study`: do not edit.  The worlds",
        "# of deploy/sweeps/worlds.toml with the laws of the study's physics section, the tuned",
        "# ones at the values the study tuned (deploy/tunes/study_*.toml):",
    ]
    for law in ("fixed", "gainadapt"):
        if law in tunes:
            b = tunes[law]["best"]
            ps = ", ".join(f"{k} = {v:.6g}" for k, v in b["params"].items())
            lines.append(f"#   {law}: {ps}")
    lines.append("# Run alone:  zentrack sweep deploy/sweeps/physics.toml")
    return "\n".join(lines) + "\n"


def is_world(fields: Mapping[str, Any]) -> bool:
    """A plant variant stepped by a physics backend (not the analytic plant)."""
    return str(fields.get("backend", "sim")) != "sim"


def worlds_of(sw: Sweep) -> list[str]:
    return [p for p in sw.plants if is_world(sw.plant_fields.get(p, {}))]


def groups(sw: Sweep) -> dict[str, list[str]]:
    """The plants of each comparison: the analytic ones, each world alone, all worlds."""
    ws = worlds_of(sw)
    out = {ANALYTIC: [p for p in sw.plants if p not in ws]}
    out.update({w: [w] for w in ws})
    out[ALL_WORLDS] = ws
    return {k: v for k, v in out.items() if v}


def verdict_of(c: cmp.Comparison) -> str:
    """``lower`` (lower IAE on more cells and a negative median difference), ``higher`` (the
    reverse), ``even`` (otherwise), ``–`` (no cell) — the rule of :func:`.comparison.verdict`."""
    if c.n == 0:
        return "–"
    if c.lower > c.higher and c.median_rel < 0:
        return "lower"
    if c.higher > c.lower and c.median_rel > 0:
        return "higher"
    return "even"


@dataclass(frozen=True)
class PairResult:
    """One law against one reference on every group of plants."""

    law: str
    ref: str
    by_group: dict[str, cmp.Comparison]

    def verdict(self, group: str) -> str:
        return verdict_of(self.by_group[group])


def pair_results(sw: Sweep, pairs: Sequence[tuple[str, str]] = PAIRS) -> list[PairResult]:
    gs = groups(sw)
    return [
        PairResult(a, b, {g: cmp.compare(sw, a, b, ps, g) for g, ps in gs.items()})
        for a, b in pairs
        if a in sw.controllers and b in sw.controllers
    ]


@dataclass(frozen=True)
class Change:
    """A verdict on a world that differs from the verdict on the analytic plants."""

    law: str
    ref: str
    world: str
    analytic: str
    physics: str
    #: both median differences below :data:`SMALL`
    small: bool = False


def changes(results: Sequence[PairResult]) -> list[Change]:
    out = []
    for r in results:
        if ANALYTIC not in r.by_group:
            continue
        va = r.verdict(ANALYTIC)
        for g in r.by_group:
            if g in (ANALYTIC,):
                continue
            vg = r.verdict(g)
            if vg != va and "–" not in (va, vg):
                meds = (r.by_group[ANALYTIC].median_rel, r.by_group[g].median_rel)
                out.append(Change(r.law, r.ref, g, va, vg, all(abs(m) < SMALL for m in meds)))
    return out


def status_counts(sw: Sweep, controller: str, plants: Sequence[str]) -> dict[str, int]:
    """Runs of a law on some plants by status (over every path and seed)."""
    out: dict[str, int] = {}
    for r in sel(sw, controller=controller, plant=list(plants)):
        out[r["status"]] = out.get(r["status"], 0) + 1
    return out


def diverged_worlds(sw: Sweep, controller: str) -> dict[str, int]:
    """Per world, how many runs of ``controller`` diverged there (worlds with none left out)."""
    out = {}
    for p in worlds_of(sw):
        n = len(sel(sw, controller=controller, plant=p, status="diverged"))
        if n:
            out[p] = n
    return out


def odometry_twins(sw: Sweep) -> list[tuple[str, str]]:
    """(world, the same world with ``odometry = "wheels"``) pairs of the sweep: the same robot
    and floor, the controllers seeing the chassis pose in one and the wheel odometry in the
    other."""

    def opts(w: str) -> dict[str, Any]:
        return dict(sw.plant_fields[w].get("backend_options") or {})

    out = []
    ws = worlds_of(sw)
    for wo in ws:
        o = opts(wo)
        if o.pop("odometry", "truth") != "wheels":
            continue
        for wt in ws:
            t = opts(wt)
            if wt != wo and t.pop("odometry", "truth") == "truth" and t == o:
                out.append((wt, wo))
    return out


def top_speed(fields: Mapping[str, Any]) -> float:
    """The forward speed a world's robot can reach: its wheels' speed limit (the actuators'
    control range) × the wheel radius (with ``wheel_radius_scale``), read from the model."""
    import math

    # imported here, not at the top: mujoco only when this runs
    from zentrack.physics.mujoco_plant import load_model

    opts = parse_options(dict(fields.get("backend_options") or {}))
    md = load_model(opts)
    m = md.m
    lim = min(
        float(max(abs(m.actuator_ctrlrange[a, 0]), abs(m.actuator_ctrlrange[a, 1])))
        if m.actuator_ctrllimited[a]
        else math.inf
        for a in md.act
    )
    return lim * md.wheel_radius * opts.wheel_radius_scale


def path_speeds(sw: Sweep) -> dict[str, float]:
    """Per path of the sweep, the largest feed-forward speed |vd| over its run (every tick)."""
    d = sw.definition
    n = round(float(d["duration"]) / float(d["T"]))
    out = {}
    for t in d["trajectories"]:
        f = dict(t["fields"])
        p = default_trajectory(f.pop("shape"), **f)
        out[t["label"]] = max(abs(sample(p, k * float(d["T"])).v) for k in range(n + 1))
    return out


def too_slow(sw: Sweep) -> list[dict[str, Any]]:
    """The worlds whose robot cannot reach the speed some path asks: label, top speed, the
    paths (and their speed) beyond it."""
    speeds = path_speeds(sw)
    out = []
    for w in worlds_of(sw):
        top = top_speed(sw.plant_fields[w])
        over = {t: v for t, v in speeds.items() if v > top}
        if over:
            out.append({"world": w, "top": top, "paths": over})
    return out


__all__ = [
    "ALL_WORLDS",
    "ANALYTIC",
    "PAIRS",
    "PHYS_CTLS",
    "WORLDS",
    "Change",
    "PairResult",
    "changes",
    "diverged_worlds",
    "groups",
    "is_world",
    "odometry_twins",
    "pair_results",
    "path_speeds",
    "physics_doc",
    "physics_header",
    "status_counts",
    "too_slow",
    "top_speed",
    "verdict_of",
    "worlds_of",
]
