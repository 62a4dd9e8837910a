"""MuJoCo plant speed: one robot in process (``zentrack simulate``'s tick, control/simulate.py)
and through the processes (``zentrack launch --lockstep``: the sim process steps the same
plant) on the MuJoCo Pioneer 3-DX and on control/plant.py's analytic plant, in the same run —
× real time per robot and physics steps per second.

The scenario: deploy/mujoco_circle.toml's ``fixed`` robot (25 s circle, T = 0.1 s, the model's
5 ms step: 20 physics steps a tick) against deploy/paper_circle.toml's; best of ``REPEAT`` runs,
each timed in process after one warm-up (imports and model compile not counted).  Lockstep:
the same one-robot scenario (bench/_topology.py's ``scenario_toml``, robot ``r0``, law
``fixed``) through the launcher, speed from the logged poses as bench/lockstep.py measures it
(process start-up excluded), ``backend = "mujoco"`` set by ``--set`` for the physics row.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from bench._common import REPO

NAME = "mujoco"
TARGET = "MuJoCo in process ≥ 300× real time for one robot"
REPEAT = 5


def _best(sc: Any, r: Any, n: int) -> tuple[float, Any]:
    from zentrack.deploy.experiments.simulate_cmd import simulate_one

    simulate_one(sc, r)  # warm-up: the model compiled, the caches filled
    best, res = float("inf"), None
    for _ in range(n):
        t0 = time.perf_counter()
        res = simulate_one(sc, r)
        best = min(best, time.perf_counter() - t0)
    return best, res


def run(opts: argparse.Namespace) -> dict[str, Any]:
    from zentrack.config.scenario import load_scenario
    from zentrack.deploy.experiments.simulate_cmd import result_metrics

    n = 2 if opts.quick else REPEAT
    rows = {}
    for name, path in (("mujoco", "mujoco_circle.toml"), ("analytic", "paper_circle.toml")):
        sc = load_scenario(REPO / "deploy" / path)
        r = sc.robot("fixed")
        s, res = _best(sc, r, n)
        row = {
            "scenario": f"deploy/{path}",
            "run_s": round(s, 4),
            "x_realtime": round(sc.duration / s, 1),
            "iae": round(result_metrics(res)["iae"], 4),
        }
        if res.plant and "physics_steps" in res.plant:
            row["physics_steps"] = res.plant["physics_steps"]
            row["physics_steps_per_s"] = round(res.plant["physics_steps"] / s)
        rows[name] = row
    lockstep = _lockstep(25.0 if opts.quick else 100.0)
    return {
        "target": TARGET,
        "plants": rows,
        "lockstep": lockstep,
        "target_met": rows["mujoco"]["x_realtime"] >= 300.0,
    }


def _lockstep(duration: float) -> dict[str, Any]:
    """One robot through ``zentrack launch --lockstep``, MuJoCo and analytic, same run."""
    import tempfile
    from pathlib import Path

    from bench._common import clean_run
    from bench._topology import scenario_toml
    from bench.lockstep import lockstep_run

    logdir = Path(tempfile.mkdtemp(prefix="bench-mujoco-"))
    one = logdir / "one_robot.toml"
    one.write_text(scenario_toml("one_robot", 1, duration, timing="lockstep"))
    out = {}
    for name, over in (("mujoco", ["defaults.backend=mujoco"]), ("analytic", [])):
        r = clean_run(lambda n=name, o=over: lockstep_run(n, one, o, logdir, True), name)
        out[name] = {k: r.get(k) for k in ("rc", "ticks_per_robot", "wall_s", "speed_x", "log")}
    return out


def table(res: dict[str, Any]) -> tuple[str, list[str], list[list[Any]]]:
    header = ["plant", "scenario", "run s", "× real time", "physics steps/s", "IAE"]
    rows = [
        [k, r["scenario"], r["run_s"], r["x_realtime"], r.get("physics_steps_per_s", "–"), r["iae"]]
        for k, r in res["plants"].items()
    ]
    for k, r in res.get("lockstep", {}).items():
        rows.append([f"{k}, lockstep", "one robot, launch --lockstep", r["wall_s"], r["speed_x"], "–", "–"])
    return f"one robot in process, MuJoCo beside the analytic plant (target {TARGET})", header, rows
