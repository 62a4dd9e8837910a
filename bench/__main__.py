"""``python -m bench [name …] [--quick]``: run benchmarks one at a time, write
``bench/results/<name>.json`` and print a table per benchmark.

Run from the repo root with the project's venv.  On a 2-core machine run nothing else meanwhile.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import time
import traceback

from bench._common import Interference, print_table, rel, wait_quiet, write_result

#: name -> module (one module per benchmark), in the order ``python -m bench`` runs them
BENCHMARKS = {
    "hop": "bench.hop",
    "hop_profile": "bench.hop_profile",
    "loop": "bench.loop",
    "lockstep": "bench.lockstep",
    "logger": "bench.logger_tp",
    "long_session": "bench.long_session",
    "analysis": "bench.analysis_speed",
    "fleet": "bench.fleet",
    "memory": "bench.memory",
    "hosts": "bench.hosts",
    "mujoco": "bench.mujoco",
    "sweep": "bench.sweep_time",
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    ap.add_argument(
        "names",
        nargs="*",
        metavar="name",
        help=f"benchmarks to run (default: all): {', '.join(BENCHMARKS)}",
    )
    ap.add_argument(
        "--quick",
        action="store_true",
        help="smaller sizes (a smoke run; the numbers are not the reported ones)",
    )
    ap.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    ap.add_argument(
        "--quiet-wait",
        type=float,
        default=0.0,
        metavar="S",
        help="before each benchmark wait up to S s until other processes on the "
        "machine use < 0.1 core (shared machines)",
    )
    opts = ap.parse_args(argv)
    if opts.list:
        try:
            for name, mod in BENCHMARKS.items():
                doc = (importlib.import_module(mod).__doc__ or "").strip().splitlines()[0]
                print(f"{name:10s} {doc}")
            sys.stdout.flush()
        except BrokenPipeError:  # --list | head: the reader has what it wanted
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 128 + signal.SIGPIPE
        return 0
    names = opts.names or list(BENCHMARKS)
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        ap.error(f"unknown benchmark(s) {unknown}; choose from {list(BENCHMARKS)}")
    failed = []
    for name in names:
        mod = importlib.import_module(BENCHMARKS[name])
        print(f"== {name} ==", flush=True)
        quiet = wait_quiet(opts.quiet_wait) if opts.quiet_wait > 0 else None
        t0 = time.monotonic()
        mon = Interference()
        try:
            res = mod.run(opts)
        except Exception as e:
            mon.report()
            traceback.print_exc()
            print(f"{name}: FAILED: {e}", file=sys.stderr)
            failed.append(name)
            continue
        res = {
            "quick": bool(opts.quick),
            "elapsed_s": round(time.monotonic() - t0, 1),
            "interference": mon.report(),
            "quiet_wait": quiet,
            **res,
        }
        path = write_result(name, res)
        print_table(*mod.table(res))
        itf = res["interference"]
        print(
            f"-> {rel(path)} ({res['elapsed_s']} s; other processes used "
            f"{itf['foreign_cores_avg']} cores on average, steal {itf['steal_pct']} %)",
            flush=True,
        )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
