"""Load: many robots in one realtime launch, 60 s, on this machine — where does it break?

``python -m bench.load [--robots 10,20,30,40] [--duration 60] [--freeze-logger S]
[--quiet-wait S]``

Each step is one ``zentrack launch --realtime`` of N robots (trajectory + controller + sim
each, one logger, one router), measured exactly as ``bench/fleet.py`` measures (its
``fleet_run``: the MCAP's receive times, the sims' summaries, a machine-stall monitor): deadline
misses (ticks the sim's ticker skipped + answers logged after the next pose + answers
missing), pose→command latency percentiles, deadman events, logger drops, CPU.  Steps go up
until a step fails (start-up included), drops in the logger, or misses more than 5 % of its
ticks (coarse steps: that is the break point).  Misses that coincide with a machine-wide
stall are counted apart.

``--freeze-logger S``: one more run at the largest N that held, with the logger SIGSTOPped for
S seconds in the middle — does a stuck subscriber of everything (BLOCK congestion control on
every key) reach back into the robots' loops?

Not a test: run it on a quiet machine (``--quiet-wait`` waits until other processes use less
than 0.1 core).  Results: ``bench/results/load.json``; summary in docs/reliability.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from bench._common import RESULTS, Interference, machine_info, print_table, wait_quiet
from bench.fleet import fleet_run

NAME = "load"

#: what each key uses (components/common.py SeqPublisher; every publisher is declared BLOCK,
#: default priority Data, not express) and why
QOS = {
    "cmd/<c>": "BLOCK: a dropped command is a tick without a command (deadman after 0.3 s)",
    "select": "BLOCK: an operator's switch must not vanish",
    "pose": "BLOCK: it is the tick; a lost pose is a tick nobody answers",
    "reference": "BLOCK: the pose's partner; without it the controller cannot answer",
    "state/<c>": "BLOCK: analysis input (gains, errors); small, 10 Hz",
    "applied": "BLOCK: the record of what the actuator did; small, 10 Hz",
    "event": "BLOCK: done markers end the logger's drain; switches, deadman, failures",
    "logger (subscriber of <p>/**)": "never blocks the router: its callback only enqueues; "
    "a full queue drops and counts",
}


def _freeze_logger(run_dir: Path, at: float, secs: float, note: dict[str, Any]) -> None:
    """SIGSTOP the run's logger ``at`` s after the launcher's "go", for ``secs`` s."""
    deadline = time.monotonic() + 900
    pid = None
    while time.monotonic() < deadline:  # result.json appears at "go", with every child's pid
        try:
            res = json.loads((run_dir / "result.json").read_text())
        except (OSError, ValueError):
            res = {}
        if res.get("status") == "running":
            pid = next((c["pid"] for c in res["children"] if c["kind"] == "logger"), None)
            break
        time.sleep(0.5)
    if pid is None:
        note["error"] = "logger not found"
        return
    time.sleep(at)
    note["t_stop"] = time.time()
    os.kill(pid, signal.SIGSTOP)
    time.sleep(secs)
    os.kill(pid, signal.SIGCONT)
    note["t_cont"] = time.time()


def _row(r: dict[str, Any]) -> dict[str, Any]:
    keep = (
        "robots",
        "rc",
        "ticks",
        "cores",
        "wall_s",
        "misses",
        "miss_per_mille",
        "missed_ticks",
        "late_cmds",
        "missing_cmds",
        "deadman_events",
        "pose_to_cmd_us",
        "pose_period_jitter_us",
        "sim_late_p99_ms",
        "logger",
        "attribution",
        "cpu_by_kind",
        "command",
    )
    return {k: r.get(k) for k in keep}


def run(opts: argparse.Namespace) -> dict[str, Any]:
    logdir = Path(opts.logdir or tempfile.mkdtemp(prefix="bench-load-"))
    logdir.mkdir(parents=True, exist_ok=True)
    runs = []
    held = 0
    for n in opts.robots:
        t0 = time.monotonic()
        r = fleet_run(n, opts.duration, logdir / "steps", True)
        r["wall_s"] = round(time.monotonic() - t0, 1)
        runs.append(r)
        ticks = n * (round(opts.duration / 0.1) + 1)
        r["ticks"] = ticks
        r["miss_per_mille"] = round(1e3 * r["misses"] / ticks, 2)
        cpu = sum(k["cpu_s"] for k in r["cpu_by_kind"].values())
        r["cores"] = round(cpu / max(opts.duration, 1e-9), 2)
        a = r["attribution"]
        lat = r["pose_to_cmd_us"]
        print(
            f"  N={n}: misses {r['misses']} (skipped {r['missed_ticks']}, late {r['late_cmds']}, "
            f"missing {r['missing_cmds']}; {a['coincide_with_stall']}/{a['events']} at a machine "
            f"stall), deadman {r['deadman_events']}, pose→cmd p50 {lat.get('p50')} µs p99 "
            f"{lat.get('p99')} µs, logger drops {r['logger']['dropped']}, rc {r['rc']}, "
            f"{r['cores']} cores, {r['wall_s']} s",
            flush=True,
        )
        # coarse: a step breaks on a failed run (e.g. start-up beyond the launcher's ready
        # timeout), a logger drop, or misses on more than 5 % of the ticks — well above the
        # floor this VM's machine-wide pauses cause (~1-2 %, see docs/reliability.md)
        broke = r["rc"] != 0 or r["logger"]["dropped"] or r["miss_per_mille"] > 50
        if broke:
            break
        held = n
    freeze = None
    if opts.freeze_logger and held:
        note: dict[str, Any] = {}
        d = logdir / "freeze"
        th = threading.Thread(
            target=_freeze_logger,
            args=(d / f"fleet_{held}" / "run", opts.duration / 3, opts.freeze_logger, note),
            daemon=True,
        )
        th.start()
        r = fleet_run(held, opts.duration, d, True)
        th.join(timeout=5)
        freeze = {"robots": held, "frozen_s": opts.freeze_logger, **note, **_row(r)}
        print(
            f"  N={held}, logger frozen {opts.freeze_logger:g} s: deadman {r['deadman_events']}, "
            f"misses {r['misses']}, logger received {r['logger']['received']}, rc {r['rc']}",
            flush=True,
        )
    return {
        "duration_s": opts.duration,
        "steps": list(opts.robots),
        "largest_n_holding": held,
        "runs": [_row(r) for r in runs],
        "freeze_logger": freeze,
        "qos": QOS,
        "logs": str(logdir),
    }


def table(res: dict[str, Any]) -> tuple[str, list[str], list[list[Any]]]:
    header = [
        "robots",
        "misses",
        "‰ ticks",
        "skip/late/missing",
        "at a VM stall",
        "deadman",
        "pose→cmd p50 µs",
        "p99 µs",
        "logger drops",
        "cores",
        "rc",
    ]
    rows = []
    for r in res["runs"]:
        a = r["attribution"]
        rows.append(
            [
                r["robots"],
                r["misses"],
                r.get("miss_per_mille"),
                f"{r['missed_ticks']}/{r['late_cmds']}/{r['missing_cmds']}",
                f"{a['coincide_with_stall']}/{a['events']}",
                r["deadman_events"],
                r["pose_to_cmd_us"].get("p50"),
                r["pose_to_cmd_us"].get("p99"),
                r["logger"]["dropped"],
                r.get("cores"),
                r["rc"],
            ]
        )
    return (
        f"load: N robots at 10 Hz realtime, {res['duration_s']:g} s each; largest N holding "
        f"(run ok, no drop, misses <= 5 % of ticks): {res['largest_n_holding']}",
        header,
        rows,
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.load", description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--robots",
        type=lambda s: [int(x) for x in s.split(",")],
        default=[10, 20, 30, 40, 50, 60],
        help="robot counts, comma-separated (default 10,20,30,40,50,60)",
    )
    ap.add_argument("--duration", type=float, default=60.0, help="seconds per step (default 60)")
    ap.add_argument(
        "--freeze-logger",
        type=float,
        default=0.0,
        metavar="S",
        help="one more run at the largest N that held, with the logger SIGSTOPped S s",
    )
    ap.add_argument("--quiet-wait", type=float, default=0.0, metavar="S")
    ap.add_argument("--logdir", default=None, help="where the runs go (default: a temp dir)")
    ap.add_argument("--no-write", action="store_true", help="do not write bench/results")
    opts = ap.parse_args(argv)
    quiet = wait_quiet(opts.quiet_wait) if opts.quiet_wait > 0 else None
    mon = Interference()
    t0 = time.monotonic()
    res = run(opts)
    res = {
        "benchmark": NAME,
        "command": "python -m bench.load "
        + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:])),
        "machine": machine_info(),
        "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "elapsed_s": round(time.monotonic() - t0, 1),
        "interference": mon.report(),
        "quiet_wait": quiet,
        **res,
    }
    print_table(*table(res))
    if not opts.no_write:
        RESULTS.mkdir(parents=True, exist_ok=True)
        path = RESULTS / f"{NAME}.json"
        path.write_text(json.dumps(res, indent=2, default=str) + "\n")
        print(f"-> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
