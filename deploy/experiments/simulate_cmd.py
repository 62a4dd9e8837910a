"""``zentrack simulate SCENARIO.toml [--set k=v …] [--json]``: the in-process run, no Zenoh."""

from __future__ import annotations

import json
from typing import Any

from zentrack.analysis.metrics import TABLE_COLUMNS, format_table, tracking_metrics
from zentrack.analysis.style import Controllers, gain_heads, row_laws
from zentrack.config.backends import stepping
from zentrack.config.scenario import (
    RobotScenario,
    Scenario,
    ScenarioError,
    add_set_flag,
    load_scenario,
)
from zentrack.control.simulate import SimResult, simulate_robot
from zentrack.options import Parser, add_json, examples, fail

#: the table's columns (``zentrack analyze``'s, from the metric registry)
COLUMNS = TABLE_COLUMNS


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


def _gain_heads(sc: Scenario, rows: list[dict[str, Any]]) -> dict[str, str]:
    """The gain columns' heads: the names the rows' laws give their gains (FL: k1=k3, k2)."""
    laws: Controllers = {r.name: {c.name: (c.law, {}) for c in r.controllers} for r in sc.robots}
    return gain_heads(row_laws(rows, laws))


DESCRIPTION = """\
Run a scenario in process (no Zenoh, no processes: the robots stepped in
lockstep) and print each robot's tracking metrics.  What a launch in lockstep
gives, bit for bit.  Scenario fields: docs/runtime.md."""


def main(argv: list[str] | None = None) -> int:
    ap = Parser(
        prog="zentrack simulate",
        description=DESCRIPTION,
        epilog=examples(
            "zentrack simulate deploy/paper_circle.toml",
            "zentrack simulate deploy/hotswap.toml --set duration=10 --json",
        ),
    )
    ap.add_argument("scenario", help="scenario TOML file (e.g. deploy/paper_circle.toml)")
    add_set_flag(ap, "a scenario field", "duration=10 or robots.0.trajectory.period=30")
    add_json(ap, "the metrics (a list)")
    args = ap.parse_args(argv)
    try:
        sc = load_scenario(args.scenario, args.overrides)
    except ScenarioError as e:
        fail("zentrack simulate", str(e))
    rows = [result_metrics(r) for r in simulate_scenario(sc)]
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(f"scenario {sc.name}: {sc.duration:g} s, T = {sc.T:g} s, in process\n")
        print(format_table(rows, COLUMNS, _gain_heads(sc, rows)))
    return 0
