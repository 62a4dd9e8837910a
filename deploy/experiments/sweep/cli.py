"""``zentrack sweep``: the command line (flags, exit codes); the job itself is
:func:`~zentrack.deploy.experiments.sweep.run.run_sweep`."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from zentrack.analysis.report import command_out
from zentrack.config.scenario import add_set_flag
from zentrack.deploy.experiments.sweep.grid import check_plan, plan, plan_text
from zentrack.deploy.experiments.sweep.outputs import summary_text, write_figures
from zentrack.deploy.experiments.sweep.run import run_sweep
from zentrack.deploy.experiments.sweep.spec import SweepError, load_sweep
from zentrack.options import Parser, add_out, add_quiet, add_workers, examples, fail


def _add_mode_flags(ap: argparse.ArgumentParser) -> None:
    """How the cells run: in process with a cross-checked fraction, or through the launcher."""
    ap.add_argument(
        "--cross-check",
        type=float,
        default=0.05,
        metavar="F",
        help="fraction of the cells also run through the launcher and compared (default 0.05; "
        "at least one per controller × trajectory; 0: none)",
    )
    ap.add_argument(
        "--through-processes",
        action="store_true",
        help="run every cell through the launcher (zentrack launch --lockstep), not in process",
    )
    ap.add_argument(
        "--logs",
        action="store_true",
        help="write an MCAP log of every in-process cell (cells/<launch>/<robot>.mcap)",
    )
    ap.add_argument(
        "--no-verify",
        action="store_true",
        help="--through-processes: skip the in-process re-run of each launch (inproc_dev)",
    )
    ap.add_argument(
        "--retries",
        type=int,
        default=1,
        help="re-run a launch whose launcher exits non-zero (default 1)",
    )


PROG = "zentrack sweep"
DESCRIPTION = """\
Run a grid of scenarios (controllers x trajectories x plants x seeds) in
lockstep on a Dask cluster and write one table (results.csv/.json/.md), with
a fraction of the cells cross-checked through the launcher and a figure of
the IAE over the grid.  Journaled: --resume goes on with a sweep killed at any
point.  Exit 1 when a row failed or a cross-check differs, 130 when
interrupted.  Details: docs/performance.md (Sweeps on Dask)."""


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(
        prog=PROG,
        description=DESCRIPTION,
        epilog=examples(
            "zentrack sweep deploy/sweeps/paper.toml -j 2",
            "zentrack sweep deploy/sweeps/paper.toml --set seeds=[0] --plan",
            "zentrack sweep deploy/sweeps/paper.toml --resume runs/sweep-paper-20260101-120000",
        ),
    )
    ap.add_argument("sweep", help="sweep TOML file, e.g. deploy/sweeps/paper.toml")
    add_workers(
        ap,
        "local Dask cluster of N process workers (default: the core count); with "
        "--cluster: wait until N workers are connected",
    )
    ap.add_argument(
        "--cluster",
        default=None,
        metavar="ADDRESS",
        help="a running Dask scheduler (tcp://host:port, dask scheduler) instead of a "
        "local cluster",
    )
    add_out(ap, "DIR", "sweep folder (default runs/sweep-<name>-<YYYYmmdd-HHMMSS>/)")
    ap.add_argument(
        "--resume",
        default=None,
        metavar="DIR",
        help="go on with the sweep journaled in DIR (same definition and options): the cells "
        "already journaled are not run again",
    )
    add_set_flag(ap, "a field of the sweep file", "duration=10 or seeds=[0]")
    _add_mode_flags(ap)
    add_quiet(ap, "no progress bar on stderr")
    ap.add_argument(
        "--no-figures",
        action="store_true",
        help="no results_iae.png/.svg (the IAE over the grid; nor matplotlib)",
    )
    ap.add_argument(
        "--verbose",
        "-v",
        action="store_true",
        help="off a terminal, a progress line per finished task (and its worker), not one "
        "now and then",
    )
    ap.add_argument(
        "--plan", action="store_true", help="print the launches and their robots, run nothing"
    )
    return ap


def say(text: str) -> None:
    """The summary on stdout, flushed here: a reader gone away (``| head``) is a quiet end —
    the tables are written — not a traceback at the interpreter's exit."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        # what Python's docs advise: stdout onto /dev/null, so the exit's flush cannot fail
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    for flag, least in (("workers", 1), ("retries", 0)):
        if getattr(args, flag) is not None and getattr(args, flag) < least:
            fail(PROG, f"--{flag}: must be >= {least}")
    try:
        sw, raw = load_sweep(args.sweep, args.overrides)
        launches = plan(sw)
        check_plan(sw, launches)
    except SweepError as e:
        fail(PROG, str(e))
    if args.plan:
        print(plan_text(sw, launches), end="")
        return 0
    if args.resume and args.out and Path(args.out) != Path(args.resume):
        fail(PROG, "--resume DIR is the sweep's folder; do not give another --out")
    if not 0 <= args.cross_check <= 1:
        fail(PROG, "--cross-check: a fraction in [0, 1]")
    out = Path(args.resume or args.out or command_out("sweep", sw.name))
    src = None if args.overrides else Path(args.sweep)
    try:
        res = run_sweep(
            sw,
            out,
            workers=args.workers,
            cluster=args.cluster,
            progress=not args.quiet,
            verify=not args.no_verify,
            retries=args.retries,
            through_processes=args.through_processes,
            cross_check=args.cross_check,
            logs=args.logs,
            resume=bool(args.resume),
            source=src,
            raw=raw,
            argv=["zentrack", "sweep", *argv],
            verbose=args.verbose,
        )
    except SweepError as e:
        fail(PROG, str(e))
    figs = [] if args.no_figures or not res.rows else write_figures(sw, res.rows, out)
    say(summary_text(res) + (f"\n  figure: {figs[0]} (.svg)" if figs else ""))
    if res.interrupted:
        return 130
    bad = res.meta["status"]["failed"] or res.meta["cross_check"]["mismatches"]
    return 1 if bad else 0


__all__ = ["build_parser", "main"]
