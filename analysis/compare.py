"""``zentrack compare A.mcap B.mcap … [--json] [--metrics iae,rms,…] [--out DIR] [--no-figures]``: the metrics of several
runs side by side, per robot, with each run's difference to the first.

Each run is a log file or a run folder (a split run's pieces are read as one run).  Runs are
matched by robot name (a robot missing from a run shows ``–``).  Columns are named after the
logs (file stem, or the run folder's name for ``…/run.mcap`` and a folder); differences are
``<name> - <first>``.

Figures (unless ``--no-figures``), PNG and SVG, in ``--out DIR`` (default
``runs/compare-<YYYYmmdd-HHMMSS>/``, the rule of ``sweep`` and ``tune``): ``compare_rho`` (the
error norm ρ(t) of every run overlaid, an axis per robot) and ``compare_paths`` (the paths of
the point h, the reference on top).
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from zentrack.analysis import style
from zentrack.analysis.log import NotALog, read_log
from zentrack.analysis.metrics import EXTRA_METRIC_NAMES, LOG_COUNT_NAMES, METRIC_NAMES
from zentrack.analysis.plots import plot_compare_paths, plot_compare_rho, save
from zentrack.analysis.report import command_out, jsonable, run_rows
from zentrack.analysis.table import cell, left_of, text
from zentrack.options import Parser, add_json, add_out, examples, existing, fail

DEFAULT_METRICS = (
    *METRIC_NAMES,
    "settle_5cm",
    "effort_v",
    "effort_w",
    "seq_gaps",
    "logger_dropped",
)


def run_label(path: Path, taken: set[str]) -> str:
    if path.is_dir():
        name = path.resolve().name
    else:
        name = path.parent.name if path.stem == "run" and path.parent.name else path.stem
    base, i = name, 2
    while name in taken:
        name = f"{base}#{i}"
        i += 1
    taken.add(name)
    return name


@dataclass
class Run:
    """One compared run: its column name, its log, and per robot its metrics row and its
    arrays (:class:`~zentrack.control.simulate.SimResult`, the figures' data)."""

    label: str
    log: Any
    rows: dict[str, dict[str, Any]]
    results: dict[str, Any]


def read_runs(paths: list[str | Path]) -> list[Run]:
    taken: set[str] = set()
    runs = []
    for p in paths:
        log = read_log(p)
        rows, results = run_rows(log)
        runs.append(
            Run(
                run_label(Path(p), taken),
                log,
                {r["robot"]: r for r in rows},
                {r["robot"]: res for r, res in zip(rows, results, strict=True)},
            )
        )
    return runs


def compare_rows(
    paths: list[str | Path], metrics: tuple[str, ...] = DEFAULT_METRICS
) -> list[dict[str, Any]]:
    """One row per (robot, metric): a value per run and each run's difference to the first."""
    return rows_of(read_runs(paths), metrics)


def rows_of(read: list[Run], metrics: tuple[str, ...] = DEFAULT_METRICS) -> list[dict[str, Any]]:
    """:func:`compare_rows` of runs already read."""
    labels = [r.label for r in read]
    per_run = [r.rows for r in read]
    robots: list[str] = []
    for runs in per_run:
        robots += [r for r in runs if r not in robots]
    out: list[dict[str, Any]] = []
    first = labels[0]
    for robot in robots:
        ctl = {
            lab: runs[robot]["controller"]
            for lab, runs in zip(labels, per_run, strict=True)
            if robot in runs
        }
        out.append({"robot": robot, "metric": "controller", **ctl})
        for m in metrics:
            row: dict[str, Any] = {"robot": robot, "metric": m}
            for lab, runs in zip(labels, per_run, strict=True):
                row[lab] = runs[robot].get(m) if robot in runs else None
            a = row[first]
            for lab in labels[1:]:
                b = row[lab]
                row[f"{lab} - {first}"] = b - a if _known(a) and _known(b) else None
            out.append(row)
    return out


def _known(v: Any) -> bool:
    """A number to take a difference of (not a text, None or NaN: a count the log lacks)."""
    return isinstance(v, int | float) and not (isinstance(v, float) and math.isnan(v))


def _cell(v: Any) -> str:
    """A compare cell: 6 significant digits (a difference of two close runs shows), an empty
    value (None, NaN) as :data:`~zentrack.analysis.table.EMPTY`."""
    return f"{v:.6g}" if isinstance(v, float) and not math.isnan(v) else cell(v)


def format_compare(rows: list[dict[str, Any]]) -> str:
    """The rows as a plain-text table (``analysis/table.py``): robot and metric left, the
    runs and differences right, an empty line between robots."""
    if not rows:
        return "(no robots)"
    cols = list(dict.fromkeys(c for r in rows for c in r))
    gaps = {i for i in range(1, len(rows)) if rows[i]["robot"] != rows[i - 1]["robot"]}
    return text(cols, [[_cell(r.get(c)) for c in cols] for r in rows], left_of(2), breaks=gaps)


def write_figures(runs: list[Run], out: Path) -> list[Path]:
    """``compare_rho`` (ρ(t) of every run, an axis per robot) and ``compare_paths`` (the
    paths, the reference on top) in ``out``, PNG and SVG; a curve's colour is its law's, its
    line style the run's rank among the runs of that law, its legend the run and the
    controller with its parameters (analysis/style.py)."""
    series = [(r.label, r.results) for r in runs]
    labels: dict[tuple[str, str], str] = {}
    styles: dict[tuple[str, str], dict[str, Any]] = {}
    robots = [name for r in runs for name in r.results]
    ctls = {r.label: style.scenario_controllers(r.log.scenario) for r in runs}
    for robot in dict.fromkeys(robots):
        have = [r for r in runs if robot in r.results]
        laws = []
        for r in have:
            selected, controllers = list(r.results[robot].selected), ctls[r.label].get(robot)
            labels[r.label, robot] = f"{r.label}: {style.run_label(selected, controllers)}"
            laws.append(style.main_law(selected, controllers))
        for r, st in zip(have, style.series_styles(laws), strict=True):
            styles[r.label, robot] = st
    return [
        *save(plot_compare_rho(series, labels, styles), out / "compare_rho"),
        *save(plot_compare_paths(series, labels, styles), out / "compare_paths"),
    ]


PROG = "zentrack compare"
DESCRIPTION = """\
The metrics of several runs side by side, per robot (matched by name), with
each run's difference to the first; figures of the error norm and the paths
of every run overlaid.  Each run is a log file or a run folder.
Details: docs/logging.md."""


def main(argv: list[str] | None = None) -> int:
    ap = Parser(
        prog=PROG,
        description=DESCRIPTION,
        epilog=examples(
            "zentrack compare runs/a/run.mcap runs/b/run.mcap",
            "zentrack compare runs/a runs/b --metrics iae,rms --no-figures --json",
        ),
    )
    ap.add_argument(
        "logs", nargs="+", help="two or more zentrack MCAP logs (a file or a run folder each)"
    )
    add_json(ap, "the rows (a list)")
    add_out(
        ap,
        "DIR",
        "figures folder: compare_rho, compare_paths (.png, .svg) "
        "(default runs/compare-<YYYYmmdd-HHMMSS>/)",
    )
    ap.add_argument("--no-figures", action="store_true", help="print the table only")
    ap.add_argument(
        "--metrics",
        default=",".join(DEFAULT_METRICS),
        help="comma-separated metric names (any of "
        f"{', '.join((*METRIC_NAMES, *EXTRA_METRIC_NAMES, *LOG_COUNT_NAMES))})",
    )
    args = ap.parse_args(argv)
    if len(args.logs) < 2:
        fail(PROG, "give at least two logs")
    known = {*METRIC_NAMES, *EXTRA_METRIC_NAMES, *LOG_COUNT_NAMES}
    metrics = tuple(m.strip() for m in args.metrics.split(",") if m.strip())
    bad = [m for m in metrics if m not in known]
    if bad:
        fail(PROG, f"unknown metric(s) {bad}")
    for p in args.logs:
        existing(PROG, p)

    try:
        runs = read_runs(args.logs)
        rows = rows_of(runs, metrics)
    except NotALog as e:
        fail(PROG, str(e))
    except Exception as e:
        print(f"zentrack compare: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    print(json.dumps(jsonable(rows), indent=2) if args.json else format_compare(rows))
    if args.no_figures:
        return 0
    out = Path(args.out) if args.out else command_out("compare")
    try:
        figs = write_figures(runs, out)
    except Exception as e:
        print(f"zentrack compare: figures: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    if not args.json:
        print(f"\nfigures: {', '.join(str(p) for p in figs)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
