"""``zentrack analyze RUN.mcap|RUN_DIR [MORE.mcap …] [--out DIR] [--json]``: metrics, the
paper's figures, a report.

Reads a zentrack log with the mcap library and msgpack, aligns every robot's messages on its
ticks and prints the metrics (the names and values of ``zentrack simulate``).  The log is one
file, a run folder, or several files of one run (the pieces of a split, a restarted logger's
files), read as one run in the order they were written (analysis/pieces.py).  It writes the
run's report (figures as PNG and SVG, ``metrics.json``, ``report.md``, ``report.html``) to
``--out`` (default: ``report/`` in the run folder; ``<stem>.report/`` beside a log of another
name), and refuses a folder that holds another log's report; ``--no-figures`` only prints.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from zentrack.analysis.log import NotALog, read_log
from zentrack.analysis.metrics import format_table
from zentrack.analysis.pieces import NotOneRun
from zentrack.analysis.report import (
    AXIS_COLUMNS,
    EXTRA_COLUMNS,
    TRUTH_COLUMNS,
    OutputTaken,
    analyze_log,
    default_out,
    jsonable,
    print_table,
)
from zentrack.analysis.style import scenario_controllers
from zentrack.options import Parser, add_json, add_out, examples, existing, fail

PROG = "zentrack analyze"
DESCRIPTION = """\
Metrics, the paper's figures and a report from a log: every robot's messages
aligned on its ticks, the metrics printed (those of zentrack simulate), the
report (figures as PNG and SVG, metrics.json, report.md, report.html) written
to --out.  The log: one file, a run folder, or the files of one run (a split
log's pieces, a restarted logger's files).  Details: docs/logging.md."""


def main(argv: list[str] | None = None) -> int:
    ap = Parser(
        prog=PROG,
        description=DESCRIPTION,
        epilog=examples(
            "zentrack analyze runs/hotswap-20260101-120000",
            "zentrack analyze run.mcap --no-figures --json",
            "zentrack analyze run.mcap run.1.mcap --out /tmp/report",
        ),
    )
    ap.add_argument(
        "log",
        nargs="+",
        help="a zentrack MCAP log (run.mcap), a run folder, or the files of one run",
    )
    add_out(
        ap, "DIR", "report folder (default: report/ in the run folder, <stem>.report/ beside another log)"
    )
    ap.add_argument("--no-figures", action="store_true", help="print the metrics only")
    add_json(ap, "the rows (a list)")
    args = ap.parse_args(argv)
    paths = [existing(PROG, p) for p in args.log]
    first = paths[0]
    out = None if args.no_figures else Path(args.out) if args.out else default_out(paths)
    try:
        log = read_log(paths)
    except (NotOneRun, NotALog) as e:
        fail(PROG, str(e))
    except Exception as e:  # a broken log: say so, do not trace back
        print(f"zentrack analyze: {first}: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    for note in log.notes:
        print(f"zentrack analyze: note: {note}", file=sys.stderr)
    try:
        rows = analyze_log(log, out, ["zentrack", "analyze", *(sys.argv[1:] if argv is None else argv)])
    except OutputTaken as e:  # said before anything is written
        fail(PROG, f"--out {e}")
    except Exception as e:
        print(f"zentrack analyze: {first}: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(jsonable(rows), indent=2))
    else:
        print(print_table(rows, scenario_controllers(log.scenario)))
        print()
        print(format_table(rows, AXIS_COLUMNS))
        print()
        print(format_table(rows, EXTRA_COLUMNS))
        truth = [r for r in rows if "odom_err_rms" in r]
        if truth:  # physics robots publishing odometry: the pose they saw against the truth
            print("\nodometry (the published pose) against ground truth (the truth key):")
            print(format_table(truth, TRUTH_COLUMNS))
        if out is not None:
            print(f"\nreport (report.md, report.html, figures) in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
