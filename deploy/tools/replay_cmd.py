"""``zentrack replay LOG [--robot R] [--controller C] [--law L] [--param k=v …] [--closed-loop]
[--plant scenario|nominal|identified|TABLE.toml] [--out DIR] [--no-figures] [--json] [--check]``: replay
and what-if from a log.

Open loop (always): the logged poses and references through the law, its commands diffed tick
by tick against the logged controller's (max |Δv|, |Δω|, the first tick beyond ``--tol``).
``--check`` exits 1 when a tick differs: a field log as a regression test of a law.
``--closed-loop``: the robot re-simulated from the log's first pose with the chosen plant and
law; the report compares the logged, open-loop and closed-loop runs.  ``--out DIR`` (default
``runs/replay-<YYYYmmdd-HHMMSS>/``) gets it (``replay.md``, ``replay.json``) and its figure
(``replay.png``, ``replay.svg``: ρ over time, Δv and Δω each on its own axis); ``--no-figures``:
no figure, and without ``--out`` nothing written.  The work is
``analysis/replay.py``; docs/replay.md.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from zentrack.analysis.identify import identify
from zentrack.analysis.log import NotALog, read_log
from zentrack.analysis.replay import (
    TOL,
    ReplayError,
    closed_loop,
    load_plant_table,
    open_loop,
    pick_controller,
    pick_robot,
    robot_spec,
)
from zentrack.analysis.replay_report import figure, report
from zentrack.analysis.report import command_out
from zentrack.config.backends import backends, stepping
from zentrack.config.scenario import ScenarioError, load_scenario, parse_param, read_toml
from zentrack.control.plant import Plant, PlantParams
from zentrack.options import Parser, add_out, examples, existing, fail

PROG = "zentrack replay"


def scenario_plant(log: Any, robot: str) -> tuple[Plant, str]:
    """The log's own plant: the robot's backend's when it steps one (``mujoco``: the MuJoCo
    model with the log's world — the closed loop is the physics run again), else its plant
    table (``sim``; a real robot's log: the table, as the scenario says)."""
    backend = next(
        (
            r.get("backend", "sim")
            for r in (log.scenario or {}).get("robots", []) or []
            if isinstance(r, dict) and r.get("name") == robot
        ),
        "sim",
    )
    kind = backends().get(backend)
    if backend == "sim" or kind is None or kind.plant is None:
        return robot_spec(log, robot).plant, "scenario"
    try:
        sc = load_scenario(log.scenario)
    except ScenarioError as e:
        raise ReplayError(f"{log.path}: the log's scenario does not load: {e}") from None
    (cfg,) = (r for r in sc.robots if r.name == robot)
    try:
        return stepping(cfg).plant, f"scenario ({backend})"
    except ValueError as e:
        raise ReplayError(f"{log.path}: robot {robot!r}: backend_options.{e}") from None


def choose_plant(log: Any, robot: str, which: str) -> tuple[Plant, str]:
    """The closed loop's plant: ``scenario`` (the log's: :func:`scenario_plant`), ``nominal``
    (the ideal kinematic plant), ``identified`` (``zentrack identify`` of this log) or a plant
    table file."""
    if which == "scenario":
        return scenario_plant(log, robot)
    if which == "nominal":
        return PlantParams(), "nominal"
    if which == "identified":
        return identify(log, robot).plant(), "identified"
    path = Path(which)
    doc = read_toml(
        path, ReplayError, "no such file (or: scenario, nominal, identified)", f"--plant {which}"
    )
    return load_plant_table(doc, where=path.name), f"table {path.name}"


DESCRIPTION = """\
Replay a log through a law: its commands diffed tick by tick against the
logged controller's (open loop, always); with --closed-loop the robot also
re-simulated from the log's first pose (what-if: another law, other
parameters, another plant).  --check: exit 1 when a tick differs.
Details: docs/replay.md."""


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(
        prog="zentrack replay",
        description=DESCRIPTION,
        epilog=examples(
            "zentrack replay runs/hotswap-20260101-120000 --check",
            "zentrack replay run.mcap --law mit --param kx0=0.3 --closed-loop --plant nominal",
        ),
    )
    ap.add_argument("log", help="a zentrack MCAP log, or a run folder")
    ap.add_argument("--robot", help="the robot (default: the log's only one)")
    ap.add_argument("--controller", help="the logged controller to diff against")
    ap.add_argument("--law", help="the law to replay (default: the logged controller's)")
    ap.add_argument(
        "--param", action="append", default=[], metavar="K=V", help="law parameter (repeatable)"
    )
    ap.add_argument(
        "--tol", type=float, default=TOL, help="command tolerance (default %(default)g)"
    )
    ap.add_argument("--closed-loop", action="store_true", help="also re-simulate the run")
    ap.add_argument(
        "--plant",
        default="scenario",
        metavar="scenario|nominal|identified|TABLE.toml",
        help="the closed loop's plant (default: the log's scenario plant)",
    )
    add_out(
        ap,
        "DIR",
        "write replay.md, replay.json and the figure replay.png/.svg (ρ(t), Δv, Δω) there "
        "(default runs/replay-<YYYYmmdd-HHMMSS>/)",
    )
    ap.add_argument(
        "--no-figures",
        action="store_true",
        help="no replay.png/.svg (nor matplotlib); without --out: nothing written",
    )
    ap.add_argument("--figure", action="store_true", help=argparse.SUPPRESS)  # now the default
    ap.add_argument("--json", action="store_true", help="print the report as JSON")
    ap.add_argument("--check", action="store_true", help="exit 1 when a command differs")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    path = existing(PROG, args.log)
    try:
        log = read_log(path)
        params = dict(parse_param(p) for p in args.param)
        robot = pick_robot(log, args.robot)
        controller = pick_controller(log, robot, args.controller, args.law)
        ol = open_loop(log, robot, args.law, params, controller, args.tol)
        cl = plant = None
        source = ""
        if args.closed_loop:
            plant, source = choose_plant(log, robot, args.plant)
            cl = closed_loop(log, robot, ol.law, params, controller, plant)
        rep = report(log, ol, cl, plant, source)
    except (ReplayError, ScenarioError, NotALog) as e:
        fail(PROG, str(e))
    out = Path(args.out) if args.out else None if args.no_figures else command_out("replay")
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "replay.md").write_text(rep.markdown())
        (out / "replay.json").write_text(json.dumps(rep.data, indent=1) + "\n")
        if not args.no_figures:
            figure(rep, out / "replay.png")
    if args.json:
        print(json.dumps(rep.data))
    else:
        print(rep.markdown(), end="")
        if out is not None:
            extra = "" if args.no_figures else ", replay.png, replay.svg"
            print(f"\nwritten: {out / 'replay.md'}, replay.json{extra}")
    s = rep.data["open_loop"]
    return 1 if args.check and not s["reproduced"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
