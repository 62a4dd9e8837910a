"""``zentrack tune``: the command line (flags, exit codes); the job is
:func:`~zentrack.deploy.experiments.tune.search.run_tune`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from zentrack.analysis.report import command_out
from zentrack.config.scenario import add_set_flag
from zentrack.deploy.experiments.sweep.engine import open_client
from zentrack.deploy.experiments.sweep.spec import SweepError
from zentrack.deploy.experiments.tune.search import run_tune, write_figures, write_outputs
from zentrack.deploy.experiments.tune.spec import TuneError, load_tune
from zentrack.options import Parser, add_out, add_quiet, add_workers, examples, fail

PROG = "zentrack tune"
DESCRIPTION = """\
Search a controller's parameters (Optuna, seeded: reproducible) for the
tune file's objective over its cells (trajectories x plants x seeds, each run
in process on a Dask cluster); writes the best parameters (tuned.toml, a
sweep's [[controllers]] table), every trial and a figure.  Details:
docs/tuning.md."""


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(
        prog=PROG,
        description=DESCRIPTION,
        epilog=examples(
            "zentrack tune deploy/tunes/fixed_circle.toml -j 2",
            "zentrack tune deploy/tunes/fixed_circle.toml --trials 20 --seed 1 --out runs/t",
        ),
    )
    ap.add_argument("tune", help="tune TOML file, e.g. deploy/tunes/fixed_circle.toml")
    ap.add_argument("--trials", type=int, default=None, help="trials (default: the file's)")
    ap.add_argument("--seed", type=int, default=None, help="sampler seed (default: the file's)")
    ap.add_argument(
        "--cluster", default=None, metavar="ADDRESS", help="a Dask scheduler (tcp://host:8786)"
    )
    add_workers(ap, "local cluster processes (default: core count)")
    add_out(ap, "DIR", "output folder (default runs/tune-<name>-<YYYYmmdd-HHMMSS>/)")
    add_set_flag(ap, "a field of the tune file", "duration=10 or seeds=[0,1]")
    add_quiet(ap, "no progress lines on stderr")
    ap.add_argument(
        "--no-figures", action="store_true", help="no tune.png/.svg (nor matplotlib)"
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    for flag in ("trials", "workers"):
        if getattr(args, flag) is not None and getattr(args, flag) < 1:
            fail(PROG, f"--{flag}: must be >= 1")
    try:
        td, _ = load_tune(args.tune, args.overrides)
    except TuneError as e:
        fail(PROG, str(e))

    out = Path(args.out) if args.out else command_out("tune", td.name)

    def say(line: str) -> None:
        if not args.quiet:
            print(f"{PROG}: {line}", file=sys.stderr, flush=True)

    try:
        with open_client(args.cluster, args.workers) as client:
            res = run_tune(td, client, trials=args.trials, seed=args.seed, progress=say)
    except SweepError as e:  # the cluster named by --cluster cannot be reached
        fail(PROG, str(e))
    frag, rep = write_outputs(res, out)
    figs = [] if args.no_figures else write_figures(res, out)
    best = res.best
    params = ", ".join(f"{k} = {v:.6g}" for k, v in best["params"].items())
    print(
        f"tune {td.name}: best {params}: {td.aggregate} objective {best['objective']:.6g} "
        f"(trial {best['number']} of {len(res.trials)}, {len(td.cells)} cells)"
    )
    print(f"wrote {', '.join(str(p) for p in (frag, rep, *figs))}")
    return 0


__all__ = ["build_parser", "main"]
