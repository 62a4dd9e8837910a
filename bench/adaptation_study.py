"""Can a well-posed adaptive law beat a *tuned* fixed gain under plant mismatch or drift?

``python -m bench.adaptation_study [--jobs 2] [--seeds 10] [--quick] [--json FILE] [--md FILE]``

In process (the pure core: ``control/``), no Zenoh.  What it does, every number computed:

1. **Tuned fixed gain.**  Per path, eq. (6) with kx = ky = k on a dense log grid, and on a
   kx × ky grid, on the *nominal* plant of each plant family: the kinematic plant (for the
   kinematic variants) and the P3-DX model without mismatch (for the P3-DX variants).  The
   lowest IAE wins: that (kx, ky) is the family's tuned fixed gain.
2. **Mismatch and drift.**  Every plant variant of ``deploy/sweeps/paper.toml`` (read from the
   file), kinematic actuator gains 0.5 … 1.5, unequal gains on v and ω, and — emulated by this
   script's own tick loop until the plant-events feature lands — a gain drift 1 → 0.6 over the
   run and a gain step 1 → 0.7 at t = 10 s (both channels).
3. **Controllers per cell**: the family's tuned fixed gain; ``gainadapt`` on the same gains;
   ``mit`` (defaults, k0 = 0.1) and ``mit`` started at the tuned gain; the *oracle* fixed gain
   (the best kx = ky of the grid for that very cell, which no fixed design could know).
4. IAE over 25 s (the project's definition, analysis/metrics.py: ρ from the measured pose);
   on noisy plants over ``--seeds`` seeds: mean with a 95 % t-interval, and the paired
   difference gainadapt − tuned fixed per seed (deploy/experiments/study/stats.py).

The tick loop is ``simulate_robot``'s (start_tick → trajectory → controller → supervisor →
end_tick); with a constant gain it is checked against ``simulate_robot`` to 0 before the study.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from zentrack.analysis.metrics import trapezoid
from zentrack.control import supervisor as sup
from zentrack.control.config import convert
from zentrack.control.kinematics import BasePose, point_h
from zentrack.control.laws import PoseIn, RefIn
from zentrack.control.plant import PlantParams, plant_init
from zentrack.control.robot import RobotState, end_tick, start_tick
from zentrack.control.simulate import (
    ControllerSpec,
    RobotSpec,
    initial_pose,
    make_controller,
    n_ticks,
    simulate_robot,
)
from zentrack.control.trajectories import default_trajectory, sample
from zentrack.deploy.experiments.study.stats import mean_ci, paired

REPO = Path(__file__).resolve().parent.parent
PAPER_SWEEP = REPO / "deploy" / "sweeps" / "paper.toml"
PATHS = ("circle", "lemniscate", "lissajous")
T, DURATION = 0.1, 25.0
#: the dense scan of kx = ky (log grid, ratio ≈ 1.17; below the sampling limit 2/T = 20)
K_GRID = tuple(float(k) for k in np.round(np.geomspace(0.1, 16.0, 34), 4))
#: the oracle's scan (every other value of K_GRID)
K_ORACLE = K_GRID[::2]
#: the kx × ky grid
K2_GRID = tuple(float(k) for k in np.round(np.geomspace(0.5, 16.0, 7), 4))
#: mit's gain range (its default k_max)
MIT_KMAX = 5.0

#: a gain schedule: breakpoints (t, factor) interpolated linearly, held after the last
Schedule = tuple[tuple[float, float], ...]
CONSTANT: Schedule = ((0.0, 1.0),)


@dataclass(frozen=True)
class Cell:
    """One plant variant: a label, its family (whose nominal plant the gain is tuned on), the
    plant and a gain schedule multiplying its gain_v and gain_w over time."""

    label: str
    family: str  # "kinematic" or "P3-DX"
    plant: PlantParams
    schedule: Schedule = CONSTANT

    @property
    def noisy(self) -> bool:
        return self.plant.noise_xy > 0.0 or self.plant.noise_theta > 0.0 or self.plant.slip_std > 0


def paper_plants() -> list[Cell]:
    """The ``[[plants]]`` of deploy/sweeps/paper.toml, typed by PlantParams."""
    doc = tomllib.loads(PAPER_SWEEP.read_text())
    names = {f.name for f in fields(PlantParams)}
    out = []
    for tab in doc["plants"]:
        pp = convert({k: v for k, v in tab.items() if k in names}, PlantParams, at="plants")
        family = "kinematic" if pp.model == "kinematic" else "P3-DX"
        out.append(Cell(tab["label"], family, pp))
    return out


def cells() -> list[Cell]:
    kin, dyn = PlantParams(), PlantParams(model="dynamic")
    noise = {"noise_xy": 0.005, "noise_theta": 0.005}
    drift: Schedule = ((0.0, 1.0), (DURATION, 0.6))
    step: Schedule = ((0.0, 1.0), (10.0 - 1e-9, 1.0), (10.0, 0.7))
    extra = [
        *(
            Cell(f"kinematic gain {g:g}", "kinematic", replace(kin, gain_v=g, gain_w=g))
            for g in (0.5, 0.75, 1.25, 1.5)
        ),
        Cell("kinematic gain v 1.3, ω 0.7", "kinematic", replace(kin, gain_v=1.3, gain_w=0.7)),
        Cell("P3-DX gain v 0.8, ω 1.25", "P3-DX", replace(dyn, gain_v=0.8, gain_w=1.25)),
        Cell("kinematic drift 1→0.6", "kinematic", kin, drift),
        Cell("P3-DX drift 1→0.6", "P3-DX", dyn, drift),
        Cell("P3-DX drift 1→0.6 + noise", "P3-DX", replace(dyn, **noise), drift),
        Cell("P3-DX step 1→0.7 at 10 s", "P3-DX", dyn, step),
    ]
    return [*paper_plants(), *extra]


#: the kinds of cell the summary groups by
KINDS = (
    "nominal",
    "gain error 0.75–1.5",
    "gain 0.5",
    "drift or step",
    "delay",
    "noise only",
)


def kind_of(cell: Cell) -> str:
    p = cell.plant
    if cell.schedule != CONSTANT:
        return "drift or step"
    if p.delay_ticks:
        return "delay"
    if (p.gain_v, p.gain_w) != (1.0, 1.0):
        return "gain 0.5" if min(p.gain_v, p.gain_w) <= 0.5 else "gain error 0.75–1.5"
    if cell.noisy:
        return "noise only"
    return "nominal"


def nominal(family: str) -> Cell:
    return Cell(
        f"{family} nominal",
        family,
        PlantParams(model="kinematic" if family == "kinematic" else "dynamic"),
    )


# ---------------------------------------------------------------------------------------------
# one run
# ---------------------------------------------------------------------------------------------


def robot_spec(path: str, plant: PlantParams, law: str, params: dict[str, Any]) -> RobotSpec:
    return RobotSpec(
        name="r",
        trajectory=default_trajectory(path),
        plant=plant,
        controllers=(ControllerSpec("c", law, params),),
    )


def gain_at(schedule: Schedule, t: float) -> float:
    ts = [p[0] for p in schedule]
    gs = [p[1] for p in schedule]
    return float(np.interp(t, ts, gs))


def run(path: str, cell: Cell, law: str, params: dict[str, Any], seed: int = 0) -> dict[str, float]:
    """IAE (and the true-pose IAE, final ρ, final estimates) of one run, through the same
    tick functions as ``simulate_robot``; the plant's gains follow ``cell.schedule``."""
    robot = robot_spec(path, cell.plant, law, params)
    ctrl = make_controller(robot, robot.controllers[0], T)
    n = n_ticks(DURATION, T)
    rs = RobotState(plant_init(robot.plant, initial_pose(robot), seed), sup.init("c"))
    rho = np.empty(n)
    rho_true = np.empty(n)
    t = np.arange(n) * T
    g_v, g_w = cell.plant.gain_v, cell.plant.gain_w
    out = None
    for k in range(n):
        tk = k * T
        spec = robot
        if cell.schedule != CONSTANT:
            f = gain_at(cell.schedule, tk)
            spec = replace(robot, plant=replace(robot.plant, gain_v=g_v * f, gain_w=g_w * f))
        true = rs.plant.pose
        rs, p, _ = start_tick(spec, rs)
        if p is None:  # no drop-outs in this study
            raise RuntimeError("pose drop-out")
        r = RefIn.from_sample(sample(robot.trajectory, tk))
        out = ctrl.step(PoseIn(*p), r)
        sv = sup.on_cmd(rs.sv, "c", out.v, out.w, k, tk)
        rs, _ = end_tick(spec, replace(rs, sv=sv), k, T)
        rho[k] = math.hypot(out.ex, out.ey)
        hx, hy = point_h(BasePose(*true), robot.a)
        rho_true[k] = math.hypot(r.x - hx, r.y - hy)
    assert out is not None
    res = {
        "iae": trapezoid(rho, t),
        "iae_true": trapezoid(rho_true, t),
        "final": float(rho[-1]),
        "kx": out.kx,
        "ky": out.ky,
    }
    for key in ("gv", "gw"):
        if key in out.extra:
            res[key] = out.extra[key]
    return res


def check_loop() -> float:
    """Largest |IAE difference| between this loop and ``simulate_robot`` (constant plants)."""
    worst = 0.0
    for path, plant, law, params, seed in (
        ("circle", PlantParams(), "fixed", {"kx": 1.0, "ky": 1.0}, 0),
        ("lemniscate", PlantParams(model="dynamic", gain_v=0.75, gain_w=0.75), "gainadapt", {}, 0),
        (
            "lissajous",
            PlantParams(model="dynamic", noise_xy=0.005, noise_theta=0.005),
            "mit",
            {},
            3,
        ),
    ):
        res = simulate_robot(robot_spec(path, plant, law, params), T, DURATION, seed)
        ref = trapezoid(np.hypot(res.ref["x"] - res.h["x"], res.ref["y"] - res.h["y"]), res.t)
        mine = run(path, Cell("check", "", plant), law, params, seed)["iae"]
        worst = max(worst, abs(ref - mine))
    return worst


def _job(args: tuple[str, Cell, str, dict[str, Any], int]) -> dict[str, float]:
    return run(*args)


# ---------------------------------------------------------------------------------------------
# the study
# ---------------------------------------------------------------------------------------------


def fixed(k: tuple[float, float]) -> dict[str, Any]:
    return {"kx": k[0], "ky": k[1]}


def study(jobs: int, n_seeds: int, quick: bool) -> dict[str, Any]:
    t0 = time.perf_counter()
    k_grid = K_GRID[::4] if quick else K_GRID
    k2_grid = K2_GRID[::3] if quick else K2_GRID
    o_grid = K_ORACLE[::3] if quick else K_ORACLE
    all_cells = cells()
    if quick:
        all_cells = [
            c for c in all_cells if c.label in ("nominal", "P3-DX gain 1.5", "P3-DX noise")
        ]
    pool = ProcessPoolExecutor(max_workers=jobs) if jobs > 1 else None

    def many(tasks: list[tuple[str, Cell, str, dict[str, Any], int]]) -> list[dict[str, float]]:
        if pool is None:
            return [_job(t) for t in tasks]
        return list(pool.map(_job, tasks, chunksize=4))

    # 1. tuned gains on each family's nominal plant, for the fixed law and — the same scan,
    #    so that each law gets its own best K — for gainadapt (identical on the kinematic
    #    nominal plant, where ĝ stays 1; not on the P3-DX, whose ω loop has gain 1/θ6 ≈ 0.93)
    tuned: dict[tuple[str, str, str], dict[str, Any]] = {}
    for law in ("fixed", "gainadapt"):
        for fam in ("kinematic", "P3-DX"):
            cell = nominal(fam)
            for path in PATHS:
                diag = [(k, k) for k in k_grid]
                grid = [(kx, ky) for kx in k2_grid for ky in k2_grid]
                cand = diag + grid
                res = many([(path, cell, law, fixed(k), 0) for k in cand])
                iae = [r["iae"] for r in res]
                i_d = int(np.argmin(iae[: len(diag)]))
                i_all = int(np.argmin(iae))
                tuned[(law, fam, path)] = {
                    "k_diag": cand[i_d],
                    "iae_diag": iae[i_d],
                    "k": cand[i_all],
                    "iae": iae[i_all],
                }

    # 2. the comparison
    rows = []
    for cell in all_cells:
        seeds = list(range(n_seeds)) if cell.noisy else [0]
        for path in PATHS:
            tk = tuned[("fixed", cell.family, path)]["k"]
            ta = tuned[("gainadapt", cell.family, path)]["k"]
            k0 = min(max(0.5 * (tk[0] + tk[1]), 0.1), MIT_KMAX)
            ctrls = {
                "fixed": ("fixed", fixed(tk)),
                "gainadapt": ("gainadapt", fixed(ta)),
                "gainadapt_kf": ("gainadapt", fixed(tk)),
                "mit": ("mit", {}),
                "mit_k0": ("mit", {"kx0": k0, "ky0": k0}),
            }
            if cell.plant.delay_ticks:
                # the same, told the plant's delay (regressor alignment only)
                ctrls["gainadapt_dk"] = (
                    "gainadapt",
                    {**fixed(ta), "delay_ticks": cell.plant.delay_ticks},
                )
            tasks = [(path, cell, law, prm, s) for law, prm in ctrls.values() for s in seeds]
            # the oracle: best kx = ky for this very cell (on at most 3 seeds where noisy)
            o_seeds = seeds[:3]
            tasks += [(path, cell, "fixed", fixed((k, k)), s) for k in o_grid for s in o_seeds]
            res = iter(many(tasks))
            per = {name: [next(res) for _ in seeds] for name in ctrls}
            oracle = [[next(res) for _ in o_seeds] for _ in o_grid]
            o_iae = [float(np.mean([r["iae"] for r in rs])) for rs in oracle]
            i_o = int(np.argmin(o_iae))
            row: dict[str, Any] = {
                "path": path,
                "plant": cell.label,
                "kind": kind_of(cell),
                "family": cell.family,
                "seeds": len(seeds),
                "k_tuned": tk,
                "k_tuned_ga": ta,
                "k_oracle": o_grid[i_o],
                "iae_oracle": o_iae[i_o],
            }
            for name, rs in per.items():
                vals = [r["iae"] for r in rs]
                ci = mean_ci(vals)
                row[f"iae_{name}"] = ci.mean
                row[f"ci_{name}"] = ci.half
                row[f"seeds_{name}"] = vals
                row[f"iae_true_{name}"] = float(np.mean([r["iae_true"] for r in rs]))
                row[f"final_{name}"] = float(np.mean([r["final"] for r in rs]))
            row["gv"] = float(np.mean([r["gv"] for r in per["gainadapt"]]))
            row["gw"] = float(np.mean([r["gw"] for r in per["gainadapt"]]))
            if len(seeds) > 1:
                pr = paired(row["seeds_gainadapt"], row["seeds_fixed"])
                row["paired"] = {
                    "mean": pr.diff.mean,
                    "half": pr.diff.half,
                    "lower": pr.a_lower,
                    "higher": pr.a_higher,
                    "p_flip": pr.p_flip,
                }
            rows.append(row)
    if pool is not None:
        pool.shutdown()

    # 3. summaries over cells (one value per cell: the seed mean), by kind of mismatch
    by_kind: dict[str, Any] = {}
    for kind in KINDS:
        sel = [r for r in rows if r["kind"] == kind]
        if not sel:
            continue
        a = np.array([r["iae_gainadapt"] for r in sel])
        for base in ("fixed", "oracle", "mit_k0"):
            b = np.array([r[f"iae_{base}"] for r in sel])
            rel = a / b - 1.0
            pr = paired(list(a), list(b), tie=1e-9)
            by_kind[f"{kind}: gainadapt vs {base}"] = {
                "cells": len(sel),
                "lower": pr.a_lower,
                "higher": pr.a_higher,
                "median_rel": float(np.median(rel)),
                "best_rel": float(np.min(rel)),
                "worst_rel": float(np.max(rel)),
                "p_sign": pr.p_sign,
            }
    summary = {}
    for fam in ("kinematic", "P3-DX", "all"):
        sel = [
            r
            for r in rows
            if fam in ("all", r["family"]) and r["plant"] not in ("nominal", "P3-DX")
        ]
        if not sel:
            continue
        a = [r["iae_gainadapt"] for r in sel]
        for base in ("fixed", "gainadapt_kf", "oracle", "mit", "mit_k0"):
            b = [r[f"iae_{base}"] for r in sel]
            pr = paired(a, b, tie=1e-9)
            summary[f"{fam}: gainadapt − {base}"] = {
                "cells": pr.n,
                "lower": pr.a_lower,
                "higher": pr.a_higher,
                "mean": pr.diff.mean,
                "half": pr.diff.half,
                "rel": pr.rel,
                "p_sign": pr.p_sign,
                "p_flip": pr.p_flip,
                "best_rel": float(min(np.array(a) / np.array(b) - 1.0)),
                "worst_rel": float(max(np.array(a) / np.array(b) - 1.0)),
            }
    return {
        "tuned": {f"{law} {f}/{p}": v for (law, f, p), v in tuned.items()},
        "rows": rows,
        "summary": summary,
        "by_kind": by_kind,
        "k_grid": list(k_grid),
        "k2_grid": list(k2_grid),
        "oracle_grid": list(o_grid),
        "seeds": n_seeds,
        "wall_s": time.perf_counter() - t0,
    }


# ---------------------------------------------------------------------------------------------
# output
# ---------------------------------------------------------------------------------------------


def _n(x: float) -> str:
    return f"{x:.3g}" if abs(x) < 100 else f"{x:.0f}"


def _ci(row: dict[str, Any], name: str) -> str:
    s = _n(row[f"iae_{name}"])
    half = row[f"ci_{name}"]
    return s if not math.isfinite(half) else f"{s} ±{half:.2g}"


def markdown(out: dict[str, Any]) -> str:
    lines = ["### Tuned fixed gains (lowest IAE on the family's nominal plant)", ""]
    lines += [
        "| family / path | best kx = ky | IAE | best (kx, ky) | IAE |",
        "|---|---:|---:|---:|---:|",
    ]
    for key, v in out["tuned"].items():
        kd, k = v["k_diag"], v["k"]
        lines.append(
            f"| {key} | {kd[0]:g} | {_n(v['iae_diag'])} | ({k[0]:g}, {k[1]:g}) | {_n(v['iae'])} |"
        )
    lines += [
        "",
        "### IAE [m·s] per path × plant (mean ± 95 % t-CI half-width over seeds where noisy)",
        "",
    ]
    lines += [
        "| path | plant | fixed: tuned (kx, ky) | fixed tuned | gainadapt: tuned (kx, ky) | gainadapt | Δ vs fixed | gainadapt at fixed's K | gainadapt, delay known | mit | mit k0=tuned | oracle k | oracle IAE | ĝv, ĝw |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in out["rows"]:
        k, ka = r["k_tuned"], r["k_tuned_ga"]
        dk = _ci(r, "gainadapt_dk") if "iae_gainadapt_dk" in r else "—"
        d = r["iae_gainadapt"] / r["iae_fixed"] - 1.0
        dtxt = f"{100 * d:+.1f} %"
        if "paired" in r:
            pr = r["paired"]
            dtxt += f" ({_n(pr['mean'])} ±{pr['half']:.2g}; {pr['lower']}/{r['seeds']} seeds lower)"
        lines.append(
            f"| {r['path']} | {r['plant']} | ({k[0]:g}, {k[1]:g}) | {_ci(r, 'fixed')} | "
            f"({ka[0]:g}, {ka[1]:g}) | {_ci(r, 'gainadapt')} | {dtxt} | {_ci(r, 'gainadapt_kf')} | "
            f"{dk} | {_ci(r, 'mit')} | {_ci(r, 'mit_k0')} | "
            f"{r['k_oracle']:g} | {_n(r['iae_oracle'])} | {r['gv']:.3f}, {r['gw']:.3f} |"
        )
    lines += [
        "",
        "### By kind of mismatch (one value per cell: its seed mean; Δ = gainadapt / B − 1)",
        "",
    ]
    lines += [
        "| kind: gainadapt vs B | cells | gainadapt lower | higher | median Δ | best Δ | worst Δ | p (sign) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, k in out["by_kind"].items():
        lines.append(
            f"| {name} | {k['cells']} | {k['lower']} | {k['higher']} | {100 * k['median_rel']:+.1f} % | "
            f"{100 * k['best_rel']:+.1f} % | {100 * k['worst_rel']:+.1f} % | {k['p_sign']:.2g} |"
        )
    lines += ["", "### Over the mismatched cells (one value per cell; nominal plants left out)", ""]
    lines += [
        "| comparison | cells | gainadapt lower | higher | mean Δ ± 95 % CI | mean Δ / B | best | worst | p (sign) | p (sign-flip) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, s in out["summary"].items():
        lines.append(
            f"| {name} | {s['cells']} | {s['lower']} | {s['higher']} | {_n(s['mean'])} ±{s['half']:.2g} | "
            f"{100 * s['rel']:+.1f} % | {100 * s['best_rel']:+.1f} % | {100 * s['worst_rel']:+.1f} % | "
            f"{s['p_sign']:.2g} | {s['p_flip']:.2g} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.adaptation_study", description=__doc__)
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--seeds", type=int, default=10, help="seeds of the noisy plants (default 10)")
    ap.add_argument("--quick", action="store_true", help="a few cells, coarse grids (smoke run)")
    ap.add_argument("--json", type=Path, help="write every number here")
    ap.add_argument("--md", type=Path, help="write the tables here")
    a = ap.parse_args(argv)
    worst = check_loop()
    print(f"loop check: largest |IAE − simulate_robot's| = {worst:.3g}", file=sys.stderr)
    if worst > 1e-9:
        print("the study's tick loop does not reproduce simulate_robot", file=sys.stderr)
        return 1
    out = study(a.jobs, a.seeds, a.quick)
    out["loop_check"] = worst
    md = markdown(out)
    md += f"\n<sub>`python -m bench.adaptation_study{' --quick' if a.quick else ''} --seeds {a.seeds}`: "
    md += f"{out['wall_s']:.0f} s wall, {a.jobs} jobs; loop check {worst:.3g}</sub>\n"
    print(md)
    if a.json:
        a.json.write_text(json.dumps(out, indent=1, default=float))
    if a.md:
        a.md.write_text(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
