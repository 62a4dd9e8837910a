"""``zentrack simulate SCENARIO.toml [--set k=v …] [--json]``: the in-process run, no Zenoh."""

from __future__ import annotations

import json
import sys
from typing import Any

from zentrack.analysis.metrics import format_table, tracking_metrics
from zentrack.config.backends import stepping
from zentrack.config.scenario import (
    RobotScenario,
    Scenario,
    ScenarioError,
    add_set_flag,
    load_scenario,
)
from zentrack.control.simulate import SimResult, simulate_robot
from zentrack.options import Parser

COLUMNS = [
    "robot",
    "controller",
    "trajectory",
    "iae",
    "ise",
    "itae",
    "rms",
    "max",
    "final",
    "tv_v",
    "tv_w",
    "sat_v",
    "sat_w",
    "kx",
    "ky",
]


def simulate_scenario(sc: Scenario) -> list[SimResult]:
    """Every robot of the scenario, in process."""
    return [simulate_one(sc, r) for r in sc.robots]


def simulate_one(sc: Scenario, r: RobotScenario) -> SimResult:
    """One robot in process, on the plant its backend steps (``sim``: control/plant.py's;
    ``mujoco``: its model)."""
    switches = tuple((s.t, s.controller) for s in r.switches)
    return simulate_robot(
        stepping(r), T=sc.T, duration=sc.duration, seed=sc.seed, switches=switches
    )


def controller_label(selected: list[str]) -> str:
    """The controller column: the selected controller, or 'a>b>c' when it was switched."""
    seq: list[str] = []
    for s in selected:
        if not seq or seq[-1] != s:
            seq.append(s)
    return ">".join(seq)


def result_metrics(res: SimResult) -> dict[str, Any]:
    """The metrics row of one simulated robot (same names as ``zentrack analyze --json``)."""
    last = res.selected[-1]
    ex = res.ref["x"] - res.h["x"]
    ey = res.ref["y"] - res.h["y"]
    m = tracking_metrics(
        res.t,
        ex,
        ey,
        res.applied["v"],
        res.applied["w"],
        res.applied["sat_v"],
        res.applied["sat_w"],
        res.cmd[last]["kx"],
        res.cmd[last]["ky"],
    )
    return {
        "robot": res.robot,
        "controller": controller_label(res.selected),
        "trajectory": res.trajectory,
        **m,
    }


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="zentrack simulate", description=__doc__)
    ap.add_argument("scenario", help="scenario TOML file (e.g. deploy/paper_circle.toml)")
    add_set_flag(ap, "a scenario field", "duration=10 or robots.0.trajectory.period=30")
    ap.add_argument("--json", action="store_true", help="print the metrics as a JSON list")
    args = ap.parse_args(argv)
    try:
        sc = load_scenario(args.scenario, args.overrides)
    except ScenarioError as e:
        print(f"zentrack simulate: {e}", file=sys.stderr)
        return 2
    rows = [result_metrics(r) for r in simulate_scenario(sc)]
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(f"scenario {sc.name}: {sc.duration:g} s, T = {sc.T:g} s, in process\n")
        print(format_table(rows, COLUMNS))
    return 0
