"""``zentrack sweep``: the command line (flags, exit codes); the job itself is
:func:`~zentrack.deploy.sweep.run.run_sweep`."""

from __future__ import annotations

import argparse
import sys
from datetime import datetime
from pathlib import Path

from zentrack.deploy.scenario import add_set_flag
from zentrack.deploy.sweep.grid import check_plan, plan, plan_text
from zentrack.deploy.sweep.outputs import summary_text
from zentrack.deploy.sweep.run import run_sweep
from zentrack.deploy.sweep.spec import SweepError, load_sweep


def build_parser() -> argparse.ArgumentParser:
    from zentrack.deploy import sweep as package  # its doc is the user doc of a sweep

    ap = argparse.ArgumentParser(
        prog="zentrack sweep",
        description=package.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("sweep", help="sweep TOML file, e.g. deploy/sweeps/paper.toml")
    ap.add_argument(
        "--jobs", "-j", type=int, default=None, help="launches at once (default: core count)"
    )
    ap.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="sweep folder (default runs/sweep-<name>-<YYYYmmdd-HHMMSS>/)",
    )
    add_set_flag(ap, "a field of the sweep file", "duration=10 or seeds=[0]")
    ap.add_argument(
        "--no-verify",
        action="store_true",
        help="skip the in-process re-run of each launch (inproc_dev column)",
    )
    ap.add_argument(
        "--retries",
        type=int,
        default=1,
        help="re-run a launch whose launcher exits non-zero (default 1)",
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    ap.add_argument(
        "--plan", action="store_true", help="print the launches and their robots, run nothing"
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    try:
        sw, raw = load_sweep(args.sweep, args.overrides)
        launches = plan(sw)
        check_plan(sw, launches)
    except SweepError as e:
        print(f"zentrack sweep: {e}", file=sys.stderr)
        return 2
    if args.plan:
        print(plan_text(sw, launches), end="")
        return 0
    out = Path(args.out or f"runs/sweep-{sw.name}-{datetime.now().strftime('%Y%m%d-%H%M%S')}")
    src = None if args.overrides else Path(args.sweep)
    res = run_sweep(
        sw,
        out,
        jobs=args.jobs,
        progress=not args.no_progress,
        verify=not args.no_verify,
        retries=args.retries,
        source=src,
        raw=raw,
        argv=["zentrack", "sweep", *argv],
    )
    print(summary_text(res))
    if res.interrupted:
        return 130
    return 1 if res.meta["status"]["failed"] else 0


__all__ = ["build_parser", "main"]
