"""``zentrack study [--out docs/reproduction.md] [--from DIR] [--runs DIR] [--jobs N]``.

Regenerates the reproduction report of Osmankovic & Velagic (2013) from logs it produces: it
runs the three sweeps of ``deploy/sweeps/`` through the real processes (``paper``: the
comparison across plant realism; ``translation``: the same scenarios moved by several metres;
``fixed_gains``: a scan of the fixed gain), or reads a folder of finished sweeps (``--from``),
then writes the Markdown report, its figures (``<out>/../reproduction/*.png``, from the
nominal runs' MCAP logs, with the figure code of ``zentrack analyze``) and a copy of each
sweep's table (``reproduction/<sweep>.csv``, every row naming its log and robot).  Every
number in the report is computed here from those tables and logs; nothing is typed in.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any

from zentrack.deploy import sweep as sweepmod
from zentrack.deploy.study.figures import write_study_figures
from zentrack.deploy.study.render import context, render
from zentrack.deploy.study.rows import SWEEPS, Sweep, log_rows


def sweep_file(name: str) -> Path:
    return Path(__file__).resolve().parent.parent / "sweeps" / f"{name}.toml"


def run_sweeps(folder: Path, jobs: int | None, progress: bool) -> None:
    for name in SWEEPS:
        src = sweep_file(name)
        sw, _ = sweepmod.load_sweep(src)
        print(f"== sweep {name}: {sw.n_runs} runs -> {folder / name}", flush=True)
        res = sweepmod.run_sweep(
            sw,
            folder / name,
            workers=jobs,
            through_processes=True,
            progress=progress,
            source=src,
            argv=[
                "zentrack",
                "sweep",
                str(src),
                "--through-processes",
                "--out",
                str(folder / name),
            ],
        )
        print(sweepmod.summary_text(res), flush=True)
        if res.interrupted:
            raise KeyboardInterrupt


def load_sweeps(folder: Path) -> dict[str, Sweep]:
    """The three finished sweeps of a study folder."""
    sweeps = {}
    for name in SWEEPS:
        if not (folder / name / "results.json").exists():
            raise SystemExit(
                f"zentrack study: {folder / name} is not a finished sweep (no results.json)"
            )
        rows, meta = sweepmod.load_results(folder / name)
        sweeps[name] = Sweep.of(name, str(folder / name), rows, meta)
    return sweeps


def read_results(sweeps: dict[str, Sweep]) -> dict[tuple[str, str, str], Any]:
    """The results of the runs whose logs the page reads (each log read once)."""
    from zentrack.analysis.align import to_result
    from zentrack.analysis.log import read_log

    logs: dict[Path, Any] = {}
    results: dict[tuple[str, str, str], Any] = {}
    for name, row in log_rows(sweeps["paper"], sweeps["translation"]):
        path = Path(sweeps[name].folder) / row["log"]
        if path not in logs:
            logs[path] = read_log(path)
        results[(name, row["log"], row["robot"])] = to_result(logs[path], row["robot"])
    return results


def write_report(folder: Path, out: Path) -> Path:
    sweeps = load_sweeps(folder)
    figdir = out.parent / out.stem
    results = read_results(sweeps)
    figures = write_study_figures(sweeps["paper"], sweeps["translation"], results, figdir)
    generated = datetime.now().astimezone().isoformat(timespec="seconds")
    text = render(context(sweeps, results, figures, str(folder), out, generated))
    for name in SWEEPS:
        shutil.copyfile(folder / name / "results.csv", figdir / f"{name}.csv")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="zentrack study",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--out", default="docs/reproduction.md", help="the report (Markdown)")
    ap.add_argument(
        "--from",
        dest="src",
        default=None,
        metavar="DIR",
        help="read finished sweeps DIR/{paper,translation,fixed_gains} instead of running them",
    )
    ap.add_argument(
        "--runs",
        default=None,
        metavar="DIR",
        help="where to run the sweeps (default runs/study-<YYYYmmdd-HHMMSS>/)",
    )
    ap.add_argument(
        "--jobs", "-j", type=int, default=None, help="launches at once (default: core count)"
    )
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    t0 = time.monotonic()
    if args.src:
        folder = Path(args.src)
    else:
        folder = Path(args.runs or f"runs/study-{datetime.now().strftime('%Y%m%d-%H%M%S')}")
        try:
            run_sweeps(folder, args.jobs, not args.no_progress)
        except KeyboardInterrupt:
            print("zentrack study: interrupted", file=sys.stderr)
            return 130
        except sweepmod.SweepError as e:
            print(f"zentrack study: {e}", file=sys.stderr)
            return 2
    out = write_report(folder, Path(args.out))
    print(
        f"zentrack study: wrote {out} and {out.parent / out.stem}/ ({time.monotonic() - t0:.0f} s)"
    )
    return 0
