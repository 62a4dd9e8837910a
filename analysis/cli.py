"""``zentrack analyze RUN.mcap [--out DIR] [--json]``: metrics, the paper's figures, a report.

Reads a zentrack log with the mcap library and msgpack, aligns every robot's messages on its
ticks and prints the metrics (the names and values of ``zentrack simulate``).  With ``--out``
(default: ``analysis/`` beside the log) it writes PNG figures, ``metrics.json`` and
``report.md``; ``--no-figures`` only prints.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from zentrack.analysis.metrics import format_table
from zentrack.analysis.report import (
    AXIS_COLUMNS,
    EXTRA_COLUMNS,
    analyze_run,
    jsonable,
    print_table,
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="zentrack analyze", description=__doc__.split("\n\n")[0])
    ap.add_argument("log", help="a zentrack MCAP log (run.mcap)")
    ap.add_argument(
        "--out", metavar="DIR", help="output folder (default: analysis/ beside the log)"
    )
    ap.add_argument("--no-figures", action="store_true", help="print the metrics only")
    ap.add_argument("--json", action="store_true", help="print the rows as a JSON list")
    args = ap.parse_args(argv)
    path = Path(args.log)
    if not path.is_file():
        print(f"zentrack analyze: no such file {path}", file=sys.stderr)
        return 2
    out = None if args.no_figures else Path(args.out) if args.out else path.parent / "analysis"
    try:
        rows = analyze_run(path, out)
    except Exception as e:  # a broken log: say so, do not trace back
        print(f"zentrack analyze: {path}: {type(e).__name__}: {e}", file=sys.stderr)
        from zentrack.analysis.recover import scan

        try:
            sc = scan(path)
        except Exception:
            sc = None
        if sc is not None and not sc.complete:
            print(
                f"  the file is cut short ({sc.messages} messages in complete chunks); "
                f"try: zentrack recover {path} FIXED.mcap",
                file=sys.stderr,
            )
        return 1
    if args.json:
        print(json.dumps(jsonable(rows), indent=2))
    else:
        print(print_table(rows))
        print()
        print(format_table(rows, AXIS_COLUMNS))
        print()
        print(format_table(rows, EXTRA_COLUMNS))
        if out is not None:
            print(f"\nfigures and report.md in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
