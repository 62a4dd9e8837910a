"""``python -m bench.sweep_tables A B``: two finished sweep folders of the same sweep (e.g. the
default in-process run and a ``--through-processes`` run), cell by cell: the status and every
metric within the verification tolerance (``zentrack.deploy.experiments.sweep.crosscheck.compare_tables``).
Prints the cells compared, the largest difference, each disagreement; exit 1 on any."""

from __future__ import annotations

import argparse
import json

from zentrack.deploy.experiments.sweep import load_results
from zentrack.deploy.experiments.sweep.crosscheck import compare_tables


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.sweep_tables", description=__doc__)
    ap.add_argument("a", help="a finished sweep folder")
    ap.add_argument("b", help="another of the same sweep")
    args = ap.parse_args(argv)
    (ra, ma), (rb, mb) = load_results(args.a), load_results(args.b)
    worst, bad = compare_tables(ra, rb)
    for m, f in ((ma, args.a), (mb, args.b)):
        eng = m.get("engine", {})
        print(
            f"{f}: {m['runs']} runs, {eng.get('mode', '?')}, {m['wall_s']:.1f} s wall, "
            f"status {json.dumps(m['status'])}"
        )
    print(f"compared {len(ra)} cells: largest metric difference {worst:.3g}, {len(bad)} disagree")
    for line in bad:
        print(f"  {line}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
