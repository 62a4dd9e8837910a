"""Every number the reproduction page states, as pure functions of the sweeps' rows.

The functions here take :class:`~.rows.Sweep` values (``zentrack.deploy.experiments.sweep.load_results``
of each finished sweep) and return plain floats, ints, lists and dicts — no formatting, no
files.  The few numbers read from the runs' logs (gains over time, the reference's extent)
take the logs' results as an explicit mapping ``(sweep, log, robot) → SimResult`` that the
shell reads first (:func:`~.rows.log_rows` names the rows it needs).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from zentrack.analysis.metrics import METRIC_NAMES
from zentrack.config.scenario import load_scenario
from zentrack.control.fallback import compile_rules
from zentrack.deploy.experiments.simulate_cmd import result_metrics, simulate_one
from zentrack.deploy.experiments.study.rows import (
    ADAPTIVE,
    BASE,
    FIX1,
    FL,
    MAIN_CTLS,
    MIT,
    MITK1,
    NOMINAL,
    PAPER,
    PAPER_AXIS,
    Cells,
    Row,
    Sweep,
    beats,
    cells,
    finite,
    mean,
    more,
    n_ticks,
    rank,
    sel,
    val,
)

# ---------------------------------------------------------------------------------------------
# §1 what was run
# ---------------------------------------------------------------------------------------------


def relaunched(meta: dict[str, Any]) -> int:
    """Launches of a sweep that were run more than once."""
    return sum(max(0, x.get("attempts", 1) - 1) for x in meta.get("launch_stats", []))


def relaunches(sweeps: Mapping[str, Sweep]) -> tuple[list[tuple[str, str, str, Any]], bool]:
    """Each retried attempt as (sweep, launch id, why, its folder), and whether every failure
    was a component that did not stop after a stop signal."""
    why: list[tuple[str, str, str, Any]] = []
    lines: list[str] = []
    for name, sw in sweeps.items():
        for st in sw.meta.get("launch_stats", []):
            for a in st.get("retried", []):
                lines += a.get("failures", []) or [f"exit {a.get('rc')}"]
                f = "; ".join(a.get("failures", [])) or f"exit {a.get('rc')}"
                why.append((name, st["id"], f, a.get("folder")))
    return why, all("after a stop signal" in ln for ln in lines)


def launch_times(meta: dict[str, Any]) -> tuple[float, float]:
    """Mean wall time and mean tick time of a sweep's launches [s]."""
    stats = meta.get("launch_stats", [])
    return (
        mean([s["wall_s"] for s in stats if s.get("wall_s")]),
        mean([s["ticks_s"] for s in stats if s.get("ticks_s")]),
    )


def determinism(p: Sweep) -> tuple[int, float]:
    """On the cells of noiseless plants with more than one seed: how many, and the largest
    difference of any metric between their seeds' runs."""
    dev = 0.0
    ncell = 0
    for c in p.controllers:
        for t in p.trajectories:
            for pl in p.plants:
                if pl in p.stochastic:
                    continue
                rows = sel(p, controller=c, trajectory=t, plant=pl)
                if len(rows) < 2:
                    continue
                ncell += 1
                for k in METRIC_NAMES:
                    vs = [r[k] for r in rows if finite(r[k])]
                    if vs:
                        dev = max(dev, max(vs) - min(vs))
    return ncell, dev


def count_status(p: Sweep, status: str) -> dict[str, int]:
    """Runs of each main controller with the given status."""
    return {c: len(sel(p, controller=c, status=status)) for c in MAIN_CTLS}


# ---------------------------------------------------------------------------------------------
# §2 the claims
# ---------------------------------------------------------------------------------------------


def ratio_range(p: Sweep, a: str, b: str, key: str = "iae") -> tuple[float, float]:
    """Smallest and largest ratio a/b of the mean ``key`` over the cells."""
    ratio = [
        val(p, key, controller=a, trajectory=t, plant=pl)
        / val(p, key, controller=b, trajectory=t, plant=pl)
        for t, pl in cells(p)
    ]
    ratio = [x for x in ratio if finite(x)]
    return (min(ratio), max(ratio)) if ratio else (math.nan, math.nan)


def negative_gain(rows: Iterable[Row]) -> list[Row]:
    """Rows where a gain went below zero."""
    return [
        r
        for r in rows
        if (finite(r["kx_min"]) and r["kx_min"] < 0) or (finite(r["ky_min"]) and r["ky_min"] < 0)
    ]


def final_gain_range(p: Sweep, c: str) -> dict[str, tuple[float, float]]:
    """Per plant, the smallest and largest final gain (kx or ky) of a controller's runs."""
    out = {}
    for pl in p.plants:
        ks = [v for r in sel(p, controller=c, plant=pl) for v in (r["kx"], r["ky"]) if finite(v)]
        if ks:
            out[pl] = (min(ks), max(ks))
    return out


def max_gain(p: Sweep, c: str) -> float:
    """The largest gain (kx or ky) any run of a controller reached."""
    rows = sel(p, controller=c)
    kmax = max((r["kx_max"] for r in rows if finite(r["kx_max"])), default=math.nan)
    return max([kmax] + [r["ky_max"] for r in rows if finite(r["ky_max"])])


CLAIMS: tuple[tuple[str, Callable[[Sweep, Cells], Cells]], ...] = (
    ("paper < k=0.1", lambda p, cs: beats(p, PAPER, BASE, among=cs)),
    ("mit < k=0.1", lambda p, cs: beats(p, MIT, BASE, among=cs)),
    ("paper < fl", lambda p, cs: beats(p, PAPER, FL, among=cs)),
    ("mit < fl", lambda p, cs: beats(p, MIT, FL, among=cs)),
    ("mit < k=1", lambda p, cs: beats(p, MIT, FIX1, among=cs)),
    ("TVω paper > k=0.1", lambda p, cs: more(p, PAPER, BASE, "tv_w", among=cs)),
)


def claims_by_plant(p: Sweep) -> dict[str, list[int]]:
    """Per plant, on how many trajectories each of :data:`CLAIMS` holds."""
    return {
        pl: [len(fn(p, [(t, pl) for t in p.trajectories])) for _, fn in CLAIMS] for pl in p.plants
    }


def claims_differ(p: Sweep) -> list[tuple[str, list[str]]]:
    """The non-nominal plants where a claim's count differs from the nominal one, with the
    names of those claims."""
    counts = claims_by_plant(p)
    out = []
    for pl in p.plants:
        if pl == NOMINAL:
            continue
        d = [
            n for (n, _), c, c0 in zip(CLAIMS, counts[pl], counts[NOMINAL], strict=True) if c != c0
        ]
        if d:
            out.append((pl, d))
    return out


def actuator_gains(p: Sweep, plants: Iterable[str]) -> dict[str, float]:
    """The ω actuator gain of those plants that have an actuator-gain error (v or ω)."""
    f = p.plant_fields
    return {
        pl: f[pl].get("gain_w", 1.0)
        for pl in plants
        if f[pl].get("gain_w", 1.0) != 1.0 or f[pl].get("gain_v", 1.0) != 1.0
    }


def same_ranking(p: Sweep) -> tuple[int, int]:
    """(cells whose IAE ranking is the nominal one, all non-nominal cells)."""
    nominal = {t: rank(p, t, NOMINAL) for t in p.trajectories}
    cs = [(t, pl) for pl in p.plants if pl != NOMINAL for t in p.trajectories]
    return sum(rank(p, t, pl) == nominal[t] for t, pl in cs), len(cs)


# ---------------------------------------------------------------------------------------------
# §3 translation
# ---------------------------------------------------------------------------------------------


def counter(text: str, name: str) -> str:
    """The value of ``name=…`` in a row's ``counters`` (``a=1;b=2``), ``–`` if absent."""
    for part in (text or "").split(";"):
        if part.startswith(name + "="):
            return part.split("=", 1)[1]
    return "–"


def translation_dev(t: Sweep) -> dict[str, float]:
    """Per controller, the largest difference of any metric between a translated run and the
    same run at the origin (inf where only one of them is finite)."""
    origin, moved = t.offsets[0], t.offsets[1:]
    dev = {}
    for c in t.controllers:
        d = 0.0
        for tr in t.trajectories:
            for pl in t.plants:
                base = sel(t, controller=c, trajectory=tr, plant=pl, offset=origin)
                for o in moved:
                    other = sel(t, controller=c, trajectory=tr, plant=pl, offset=o)
                    if base and other:
                        for k in METRIC_NAMES:
                            a, b = base[0][k], other[0][k]
                            if finite(a) and finite(b):
                                d = max(d, abs(a - b))
                            elif finite(a) != finite(b):
                                d = math.inf
        dev[c] = d
    return dev


def translation_facts(t: Sweep) -> dict[str, Any]:
    """The printed law under translation: runs, divergences, lowest gain, atanh-guard clips at
    the farthest offset (of two updates per tick), and every law's :func:`translation_dev`."""
    pr = sel(t, controller=PAPER, offset=t.offsets[1:])
    far = sel(t, controller=PAPER, offset=t.offsets[-1])
    kmins = [
        min(r["kx_min"], r["ky_min"]) for r in pr if finite(r["kx_min"]) and finite(r["ky_min"])
    ]
    dev = translation_dev(t)
    return {
        "paper_kmin": min(kmins) if kmins else math.nan,
        "paper_guard_far": sum(
            int(float(counter(r["counters"], "guard_atanh")))
            for r in far
            if counter(r["counters"], "guard_atanh") != "–"
        ),
        "paper_guard_far_of": 2 * n_ticks(t) * len(far),
        "paper_translated": len(pr),
        "paper_div_translated": sum(r["status"] == "diverged" for r in pr),
        "mit_dev": dev.get(MIT, math.nan),
        "dev": dev,
    }


# ---------------------------------------------------------------------------------------------
# §4 the best fixed gain
# ---------------------------------------------------------------------------------------------


def scan_gains(f: Sweep) -> list[float]:
    """The fixed gains of the scan, with the paper sweep's k = 0.1 and 1."""
    ks = {0.1, 1.0}
    for c in f.controllers:
        d = f.ctl_defs[c]
        if d["law"] == "fixed":
            ks.add(float(d["params"].get("kx", 0.1)))
    return sorted(ks)


def fixed_rows(p: Sweep, f: Sweep, t: str, pl: str) -> list[tuple[float, str, Row]]:
    """(k, sweep, row) for every fixed gain kx = ky of the scan and of the paper sweep, on the
    scan's first seed."""
    out = []
    for sw in (p, f):
        for c in sw.controllers:
            d = sw.ctl_defs[c]
            if d["law"] != "fixed":
                continue
            kx, ky = d["params"].get("kx", 0.1), d["params"].get("ky", 0.1)
            if kx != ky:
                continue
            r = sel(sw, controller=c, trajectory=t, plant=pl, seed=f.seeds[0])
            if r:
                out.append((float(kx), sw.name, r[0]))
    return out


def mit_vs_best(p: Sweep, f: Sweep) -> dict[str, Any]:
    """Per cell, the best fixed gain by IAE and by final ρ against `mit` and `mit k0=1` (first
    seed), and in how many cells each adaptive law beats it."""
    res: dict[str, Any] = {
        "n": 0, "mit_iae": 0, "mit_final": 0, "mitk1_iae": 0, "mitk1_final": 0, "rows": [],
    }  # fmt: skip
    s0 = f.seeds[0]
    for t in p.trajectories:
        for pl in p.plants:
            fr = fixed_rows(p, f, t, pl)
            if not fr:
                continue
            best = min(fr, key=lambda x: x[2]["iae"])
            bestf = min(fr, key=lambda x: x[2]["final"])
            m = sel(p, controller=MIT, trajectory=t, plant=pl, seed=s0)
            m1 = sel(p, controller=MITK1, trajectory=t, plant=pl, seed=s0)
            if not m or not m1:
                continue
            res["n"] += 1
            res["mit_iae"] += m[0]["iae"] < best[2]["iae"]
            res["mit_final"] += m[0]["final"] < bestf[2]["final"]
            res["mitk1_iae"] += m1[0]["iae"] < best[2]["iae"]
            res["mitk1_final"] += m1[0]["final"] < bestf[2]["final"]
            res["rows"].append((t, pl, best, bestf, m[0], m1[0]))
    return res


def fixed_iae(p: Sweep, f: Sweep, t: str, pl: str, k: float) -> float:
    for kk, _, row in fixed_rows(p, f, t, pl):
        if kk == k:
            v: float = row["iae"]
            return v
    return math.nan


def best_fixed_why(p: Sweep, f: Sweep, r: dict[str, Any]) -> dict[str, Any]:
    """Why `mit` loses: ρ(0), the largest gain of the scan and in how many cells it is the
    best for the final error, `mit k0=1` against the k = 1 it starts from and its TV of ω
    against the best-IAE fixed gain's."""
    kmax = max(scan_gains(f))
    return {
        "rho0": val(p, "rho0", plant=NOMINAL),
        "kmax": kmax,
        "at_max": sum(1 for _, _, _, bestf, _, _ in r["rows"] if bestf[0] == kmax),
        "k1_vs_1": sum(
            1 for t, pl, _, _, _, m1 in r["rows"] if m1["iae"] < fixed_iae(p, f, t, pl, 1.0)
        ),
        "rough": sum(1 for _, _, best, _, _, m1 in r["rows"] if m1["tv_w"] < best[2]["tv_w"]),
    }


# ---------------------------------------------------------------------------------------------
# §5 failures
# ---------------------------------------------------------------------------------------------


def status_cells(rows: Iterable[Row]) -> Cells:
    return sorted({(r["trajectory"], r["plant"]) for r in rows})


def not_ok_cells(p: Sweep) -> list[dict[str, Any]]:
    """The cells where a controller other than `paper` has a run that is not ok: its runs,
    how many are unconverged, mean final and max ρ, and the fraction of ticks ω saturated."""
    bad = [r for r in p.rows if r["controller"] != PAPER and r["status"] != "ok"]
    out = []
    for c, t, pl in sorted({(r["controller"], r["trajectory"], r["plant"]) for r in bad}):
        rr = sel(p, controller=c, trajectory=t, plant=pl)
        out.append(
            {
                "controller": c,
                "trajectory": t,
                "plant": pl,
                "unconverged": sum(r["status"] == "unconverged" for r in rr),
                "runs": len(rr),
                "final": val(p, "final", controller=c, trajectory=t, plant=pl),
                "max": val(p, "max", controller=c, trajectory=t, plant=pl),
                "sat_w_frac": val(p, "sat_w", controller=c, trajectory=t, plant=pl) / n_ticks(p),
            }
        )
    return out


def plant_with_gain(p: Sweep, gain_w: float) -> str:
    """The first plant whose ω actuator gain is ``gain_w`` (``""`` if none)."""
    for pl, f in p.plant_fields.items():
        if f.get("gain_w") == gain_w:
            return pl
    return ""


# ---------------------------------------------------------------------------------------------
# small counts the prose states
# ---------------------------------------------------------------------------------------------


def unconverged_elsewhere(p: Sweep, c: str) -> tuple[list[str], list[str]]:
    """The plants where controller c has unconverged runs, and the other controllers with
    unconverged runs on those plants."""
    plants = sorted({r["plant"] for r in sel(p, controller=c, status="unconverged")})
    others = sorted(
        {
            r["controller"]
            for r in p.rows
            if r["status"] == "unconverged" and r["plant"] in plants and r["controller"] != c
        }
    )
    return plants, others


def above_axis(rows: Iterable[Row], top: float = PAPER_AXIS[1]) -> int:
    """Runs whose largest gain (kx or ky) exceeds ``top``."""
    return sum(1 for r in rows if max(r["kx_max"], r["ky_max"]) > top)


def not_ok_runs(p: Sweep, but: str = PAPER) -> list[Row]:
    """Runs of controllers other than ``but`` whose status is not ok."""
    return [r for r in p.rows if r["controller"] != but and r["status"] != "ok"]


def mit_lost(best: dict[str, Any]) -> Cells:
    """Cells of :func:`mit_vs_best` where `mit` does not beat the best fixed gain's IAE."""
    return [(t, pl) for t, pl, b, _, m, _ in best["rows"] if not m["iae"] < b[2]["iae"]]


def translation_changed(dev: Mapping[str, float], tol: float = 1e-6) -> tuple[bool, list[str]]:
    """Whether every law but `paper` is translation invariant (to ``tol``), and those that
    change by ``tol`` or more."""
    others = {c: v for c, v in dev.items() if c != PAPER}
    return all(v < tol for v in others.values()), [c for c, v in others.items() if v >= tol]


def negative_min_gain(rows: Iterable[Row]) -> int:
    """Runs whose ``min(kx_min, ky_min)`` is below zero (a NaN first operand counts as not)."""
    return sum(1 for r in rows if min(r["kx_min"], r["ky_min"]) < 0)


def span(xs: Iterable[float]) -> tuple[float, float]:
    """(smallest, largest) of some values."""
    xs = list(xs)
    return min(xs), max(xs)


def inproc_check(sweeps: Mapping[str, Sweep]) -> tuple[int, float]:
    """Runs the sweeps checked against their in-process rerun, and the largest difference."""
    checked = sum(s.meta.get("inproc_checked", 0) for s in sweeps.values())
    return checked, max(s.meta.get("inproc_dev_max") or 0 for s in sweeps.values())


def velocity_counts(p: Sweep) -> list[dict[str, Any]]:
    """Per adaptive law and TV metric: cells where it is rougher than k = 0.1, and cells where
    it is as smooth as `fl` or smoother."""
    n = len(cells(p))
    return [
        {
            "law": a,
            "metric": nm,
            "worse": len(more(p, a, BASE, key)),
            "below_fl": n - len(more(p, a, FL, key)),
        }
        for a in ADAPTIVE
        for key, nm in (("tv_v", "v"), ("tv_w", "ω"))
    ]


def claims_elsewhere(p: Sweep) -> dict[str, Any]:
    """How the claims' counts carry over to the non-nominal plants: how many plants, on how
    many the counts are the nominal ones, where they differ (and which claims), and — when
    every such plant has an actuator-gain error — those gains."""
    others = [pl for pl in p.plants if pl != NOMINAL]
    differ = claims_differ(p)
    gains = actuator_gains(p, [pl for pl, _ in differ])
    return {
        "plants": len(others),
        "same": len(others) - len(differ),
        "differ": differ,
        "gains": list(gains.values()) if differ and len(gains) == len(differ) else [],
    }


# ---------------------------------------------------------------------------------------------
# §5 the printed law guarded by fallback rules (in process, not a sweep)
# ---------------------------------------------------------------------------------------------


def fallback_facts(scenario: Any) -> dict[str, Any]:
    """The robot of ``scenario`` (``deploy/paper_lissajous_fallback.toml``) simulated in process
    with its fallback rules and without them: max and final ρ of each, the time of the first
    switch to the fallback, the rule that fired and the controllers."""
    from dataclasses import replace


    sc = load_scenario(scenario)
    (robot,) = sc.robots
    assert robot.fallback is not None, f"{scenario}: the robot has no fallback rules"
    out: dict[str, Any] = {
        "scenario": sc.name,
        "to": robot.fallback.to,
        "origin": robot.selected,
        "when": list(robot.fallback.when),
        "back_when": list(robot.fallback.back_when),
        "shape": robot.trajectory.shape,
        "duration": sc.duration,
    }
    for key, r in (("with", robot), ("without", replace(robot, fallback=None))):
        res = simulate_one(sc, r)
        m = result_metrics(res)  # the metrics of `zentrack simulate` / `analyze`
        out[key] = {k: float(m[k]) for k in ("iae", "max", "final")}
        if key == "with":
            f = res.supervisor.fallback
            k = res.selected.index(robot.fallback.to) if robot.fallback.to in res.selected else -1
            rules = compile_rules(robot.fallback, sc.T)
            fired = [
                r.text for r, n in zip((*rules.when, *rules.back_when), f.fired, strict=False) if n
            ]
            out.update(
                switch_t=k * sc.T if k >= 0 else math.nan,
                fallbacks=f.fallbacks,
                returns=f.returns,
                fired=fired,
            )
    return out
