"""The paper sweep's wall time, with its cross-check (3 runs) and without (1 run).

``zentrack sweep deploy/sweeps/paper.toml`` (540 cells in process, the 5 % cross-check through
the launcher) timed ``REPEAT`` times, and once with ``--cross-check 0`` (the in-process cells
alone).

Each run is the whole command (``python -m zentrack sweep …``, interpreter start-up, the local
Dask cluster, the figures and tables included), timed from outside; beside it the sweep's own
``wall_s`` (its tasks, from ``sweep.json``), the CPU it and its children used (``user`` +
``sys`` of the reaped children), its cross-check (cells, mismatches) and the wall of each
cross-check launch, and what other processes on the machine used meanwhile
(``Interference``).  Every run's table is compared with the first's (``compare_tables``): the
scheduling must not change a number.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from bench._common import REPO, Interference, Proc, zentrack_argv
from zentrack.deploy.experiments.sweep import load_results
from zentrack.deploy.experiments.sweep.crosscheck import compare_tables

NAME = "sweep"
TARGET = "≤ 30 s with cross-check"
#: the timed runs with the cross-check on
REPEAT = 3
#: the sweep timed
SWEEP = REPO / "deploy" / "sweeps" / "paper.toml"
#: bound on one run (s): a loaded machine, never a hang
TIMEOUT_S = 900.0


def _children_cpu_s() -> float:
    t = os.times()
    return t.children_user + t.children_system


def one(out: Path, logdir: Path, tag: str, *flags: str) -> dict[str, Any]:
    """One timed ``zentrack sweep`` into ``out``."""
    argv = zentrack_argv("sweep", str(SWEEP), "--out", str(out), "--no-progress", *flags)
    mon = Interference()
    cpu0, t0 = _children_cpu_s(), time.perf_counter()
    p = Proc(tag, argv, logdir)
    rc = p.wait(TIMEOUT_S)
    wall = time.perf_counter() - t0
    cpu = _children_cpu_s() - cpu0
    itf = mon.report()
    if rc not in (0, 1):  # 1: a row failed (reported, still a timing)
        raise RuntimeError(f"{tag}: rc {rc}: {p.stderr()[-2000:]}")
    meta = json.loads((out / "sweep.json").read_text())
    cc = meta["cross_check"]
    return {
        "command": " ".join(["zentrack", *argv[3:]]),
        "rc": rc,
        "wall_s": round(wall, 1),
        "sweep_wall_s": round(meta["wall_s"], 1),
        "cpu_s": round(cpu, 1),
        "status": meta["status"],
        "cross_check": {
            "cells": cc["cells"],
            "mismatches": len(cc["mismatches"]),
            "launches": [
                {"id": s["id"], "robots": s["robots"], "wall_s": round(s["wall_s"], 1)}
                for s in meta.get("launch_stats", [])
            ],
        },
        "load_avg_1min_end": round(os.getloadavg()[0], 1),
        "foreign_cores_avg": itf["foreign_cores_avg"],
        "steal_pct": itf["steal_pct"],
    }


def run(opts: argparse.Namespace) -> dict[str, Any]:
    logdir = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    n = 1 if opts.quick else REPEAT
    runs = [one(logdir / f"with-{i}", logdir, f"with-{i}") for i in range(n)]
    alone = one(logdir / "cc0", logdir, "cc0", "--cross-check", "0")
    first = load_results(logdir / "with-0")[0]
    worst, bad = 0.0, []
    for d in [*(f"with-{i}" for i in range(1, n)), "cc0"]:
        w, b = compare_tables(first, load_results(logdir / d)[0])
        worst, bad = max(worst, w), bad + [f"{d}: {x}" for x in b]
    walls = [r["wall_s"] for r in runs]
    return {
        "target": TARGET,
        "runs": runs,
        "cross_check_0": alone,
        "max_wall_s": max(walls),
        "target_met": max(walls) <= 30.0,
        "tables": {"largest_difference": worst, "disagree": bad[:20], "n_disagree": len(bad)},
        "logs": str(logdir),
    }


def table(res: dict[str, Any]) -> tuple[str, list[str], list[list[Any]]]:
    header = [
        "run",
        "wall s",
        "sweep s",
        "CPU s",
        "cross-checked",
        "mismatches",
        "other processes, cores",
        "load avg (1 min, all)",
    ]
    rows = []
    for i, r in enumerate([*res["runs"], res["cross_check_0"]]):
        name = f"with cross-check {i + 1}" if i < len(res["runs"]) else "--cross-check 0"
        cc = r["cross_check"]
        rows.append(
            [
                name,
                r["wall_s"],
                r["sweep_wall_s"],
                r["cpu_s"],
                cc["cells"],
                cc["mismatches"],
                r["foreign_cores_avg"],
                r["load_avg_1min_end"],
            ]
        )
    return f"the paper sweep, 540 cells (target {TARGET})", header, rows
