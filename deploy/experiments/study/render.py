"""The reproduction page: the numbers of :mod:`.numbers`, formatted, filled into ``template.md``.

Why jinja2 and not ``string.Template``: the prose has conditionals (a relaunch sentence only
when a launch was retried; "not in: …" only when a law lost a cell; the list of laws that
change under translation only when there are any; a figure block only when its figures exist)
and loops (a bullet per adaptive law and per velocity metric, a line per figure), which
``string.Template`` cannot express without moving sentences back into Python.  The template
holds every sentence; this module gathers the numbers of :mod:`.numbers`, formatted by
:mod:`.tables` (cells, lists of cells, tables), and computes nothing the page states.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict
from importlib import resources
from pathlib import Path
from typing import Any

import jinja2

from zentrack.analysis.metrics import metric_heading
from zentrack.analysis.table import sig
from zentrack.control.laws import FlParams, MitParams, PaperParams
from zentrack.control.limits import LimitParams
from zentrack.control.spec import StartParams
from zentrack.deploy import shipped
from zentrack.deploy.experiments.study import comparison as cmp
from zentrack.deploy.experiments.study import fair as fr
from zentrack.deploy.experiments.study import numbers as nb
from zentrack.deploy.experiments.study import physics as ph
from zentrack.deploy.experiments.study import rows as rw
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
    Results,
    Sweep,
)
from zentrack.deploy.experiments.study.tables import (
    SHORT,
    best_fixed_table,
    cell_list,
    claims_table,
    comparison_short,
    comparison_text,
    comparisons_table,
    controllers_table,
    ctl,
    diverged_table,
    fair_table,
    gains_table,
    nominal_table,
    not_ok_table,
    pct,
    per_traj,
    per_trajectory_tables,
    plants_table,
    source,
    sweeps_table,
    translation_tables,
    verdicts_table,
    world_comparisons_table,
)

#: the plant of §5's saturation argument: the one with ω actuator gain 0.5
LOW_GAIN = 0.5
#: §5's printed law guarded by fallback rules (simulated in process when the page is made)
FALLBACK_SCENARIO = shipped("paper_lissajous_fallback.toml")

# ---------------------------------------------------------------------------------------------
# the page
# ---------------------------------------------------------------------------------------------


def figure_links(figures: Mapping[str, list[Path]], out: Path) -> dict[str, list[dict[str, str]]]:
    """Per kind, each figure's stem and its path relative to the page's folder."""
    links: dict[str, list[dict[str, str]]] = {}
    for kind, paths in figures.items():
        for path in paths:
            rel = path.relative_to(out.parent) if path.is_relative_to(out.parent) else path
            links.setdefault(kind, []).append({"stem": path.stem, "rel": rel.as_posix()})
    return links


def context(
    sweeps: Mapping[str, Sweep],
    results: Results,
    figures: Mapping[str, list[Path]],
    folder: str,
    out: Path,
    generated: str,
    tunes: Mapping[str, Mapping[str, Any]] | None = None,
    fair_file: str = "deploy/sweeps/fair.toml",
    physics_file: str = "deploy/sweeps/physics.toml",
) -> dict[str, Any]:
    """Everything the template fills in: the numbers of :mod:`.numbers`, formatted
    (``tunes``: the tune.json reports of the fair comparison, by law; ``fair_file``: where
    the page says the fair sweep's file is)."""
    p, t, f = sweeps["paper"], sweeps["translation"], sweeps["fixed_gains"]
    missing = [c for c in MAIN_CTLS if c not in p.controllers]
    if missing:
        raise SystemExit(f"zentrack study: the paper sweep lacks controllers {missing}")
    n = len(rw.cells(p))
    d = p.definition
    seed0 = p.seeds[0]
    return {
        "generated": generated,
        "folder": folder,
        "host": p.meta.get("host"),
        "cores": p.meta.get("cpu_count"),
        "version": p.meta.get("zentrack_version"),
        "n": n,
        "n_traj": len(p.trajectories),
        "trajs": "/".join(p.trajectories),
        "seed0": seed0,
        "m": {k: metric_heading(k) for k in ("iae", "final")},
        **_setup(sweeps, p, d),
        **_claims(p),
        **_translation(t),
        **_best_fixed(p, f),
        **_failures(p, results),
        "fair": {**_fair(sweeps["fair"], tunes or {}), "file": fair_file},
        "physics": {**_physics(sweeps["physics"]), "file": physics_file},
        "tables": {
            "sweeps": sweeps_table(sweeps),
            "controllers": controllers_table(p),
            "plants": plants_table(p),
            "nominal_iae": nominal_table(p, ["iae"]),
            "nominal_final": nominal_table(p, ["final"]),
            "nominal_velocity": nominal_table(p, ["tv_v", "tv_w", "sat_w"]),
            "iae_all": per_trajectory_tables(p, "iae", MAIN_CTLS),
            "gains": gains_table(rw.gain_rows(p, results)),
            "claims": claims_table(p),
            "translation": translation_tables(t),
            "best_fixed": best_fixed_table(nb.mit_vs_best(p, f)),
            "diverged": diverged_table(p, rw.sel(p, controller=PAPER, status="diverged")),
            "not_ok": not_ok_table(nb.not_ok_cells(p)),
        },
        "source": {
            "nominal": source(p, plant=NOMINAL, controller=list(MAIN_CTLS)),
            "gains": source(p, plant=NOMINAL, controller=list(rw.GAIN_CTLS), seed=seed0),
            "best": source(p, controller=[BASE, FIX1, MIT, MITK1], seed=f.seeds[0]),
        },
        "figs": figure_links(figures, out),
        "fallback": nb.fallback_facts(FALLBACK_SCENARIO),
    }


def _setup(sweeps: Mapping[str, Sweep], p: Sweep, d: dict[str, Any]) -> dict[str, Any]:
    """§1: the run's parameters, the launches, the checks."""
    start = asdict(StartParams())
    start.update(d.get("defaults", {}).get("start", {}))
    relaunch, shutdown = nb.relaunches(sweeps)
    ncell, dev = nb.determinism(p)
    wall, ticks = nb.launch_times(p.meta)
    checked, inproc_dev = nb.inproc_check(sweeps)
    return {
        "duration": d["duration"],
        "T": d["T"],
        "ticks": rw.n_ticks(p),
        "rate": 1 / d["T"],
        "start": start,
        "limits": LimitParams(),
        "law": {"paper": PaperParams(), "mit": MitParams(), "fl": FlParams()},
        "status": d["status"],
        "robots_per_launch": d["robots_per_launch"],
        "jobs": p.meta["jobs"],
        "launch_wall": wall,
        "launch_ticks": ticks,
        "paper_meta": p.meta,
        "in_process": (p.meta.get("engine") or {}).get("mode") == "in process",
        "relaunch": [f"`{s}` {i}: {w} (`{fo}`)" for s, i, w, fo in relaunch],
        "relaunch_shutdown": shutdown,
        "inproc_checked": checked,
        "inproc_dev": inproc_dev,
        "det_cells": ncell,
        "det_dev": dev,
    }


def _claims(p: Sweep) -> dict[str, Any]:
    """Headline findings and §2: who beats whom, velocity, gains, other plants."""
    won = {SHORT[a]: {SHORT[b]: rw.beats(p, a, b) for b in (BASE, FIX1, FL)} for a in ADAPTIVE}
    paper_runs = rw.sel(p, controller=PAPER)
    elsewhere = nb.claims_elsewhere(p)
    same, total = nb.same_ranking(p)
    return {
        "base_k": p.ctl_defs[BASE]["params"]["kx"],
        "beats": {a: {b: len(cs) for b, cs in bs.items()} for a, bs in won.items()},
        "lost_base": {
            a: cell_list(p, [c for c in rw.cells(p) if c not in bs["base"]])
            for a, bs in won.items()
        },
        "won_fix1": {
            a: cell_list(p, bs["fix1"]) if len(bs["fix1"]) <= 8 else "" for a, bs in won.items()
        },
        "won_fl": {a: cell_list(p, bs["fl"]) for a, bs in won.items()},
        "fl_beats_fix1": len(rw.beats(p, FL, FIX1)),
        "fl_ratio": nb.ratio_range(p, FL, FIX1),
        "base_final": nb.span(v for v, _ in rw.per_traj(p, BASE, "final")),
        "tvw": {SHORT[a]: len(rw.more(p, a, BASE, "tv_w")) for a in ADAPTIVE},
        "tvw_fl": {SHORT[a]: len(rw.more(p, a, FL, "tv_w")) for a in ADAPTIVE},
        "velocity": nb.velocity_counts(p),
        "paper_kx_max": nb.span(r["kx_max"] for r in rw.sel(p, controller=PAPER, plant=NOMINAL)),
        "mit_smoother": len(rw.more(p, PAPER, MIT, "tv_w")),
        "iae": per_traj(p, "iae"),
        "tv_w": per_traj(p, "tv_w"),
        "paper_axis": rw.PAPER_AXIS,
        "settle_frac": rw.SETTLE_FRAC,
        "gain_over": nb.above_axis(paper_runs),
        "gain_negative": len(nb.negative_gain(paper_runs)),
        "paper_runs": len(paper_runs),
        "mit_kmax": nb.max_gain(p, MIT),
        "mit_finals": "; ".join(
            f"{pl} {sig(a)}–{sig(b)}" for pl, (a, b) in nb.final_gain_range(p, MIT).items()
        ),
        "robot_plants": elsewhere["plants"],
        "robot_same": elsewhere["same"],
        "robot_differ": "; ".join(f"{pl} ({', '.join(cs)})" for pl, cs in elsewhere["differ"]),
        "robot_gains": ", ".join(sig(g) for g in elsewhere["gains"]),
        "rank_same": same,
        "rank_total": total,
        "ranks": "; ".join(f"{x}: {' < '.join(rw.rank(p, x, NOMINAL))}" for x in p.trajectories),
    }


def _translation(t: Sweep) -> dict[str, Any]:
    """§3."""
    tr = nb.translation_facts(t)
    invariant, changed = nb.translation_changed(tr["dev"])
    return {
        "tr": tr,
        "moved": " and ".join(t.offsets[1:]),
        "moved_list": ", ".join(f"{o} m" for o in t.offsets[1:]),
        "far": t.offsets[-1],
        "tr_dev": ", ".join(f"{ctl(c)} {sig(v)}" for c, v in tr["dev"].items()),
        "tr_invariant": invariant,
        "tr_others": [ctl(c) for c in changed],
    }


def _best_fixed(p: Sweep, f: Sweep) -> dict[str, Any]:
    """§4."""
    best = nb.mit_vs_best(p, f)
    lost = nb.mit_lost(best)
    return {
        "scan": ", ".join(sig(k) for k in nb.scan_gains(f)),
        "best": best,
        "best_lost": cell_list(p, lost) if len(lost) < best["n"] else "any cell",
        "why": nb.best_fixed_why(p, f, best),
    }


def _failures(p: Sweep, results: Results) -> dict[str, Any]:
    """Headline findings 5 and 6, and §5."""
    div = rw.sel(p, controller=PAPER, status="diverged")
    mit_unconv, others_unconv = nb.unconverged_elsewhere(p, MIT)
    bad = nb.not_ok_runs(p)
    g_low = nb.plant_with_gain(p, LOW_GAIN)
    circle = {"trajectory": "circle", "plant": g_low}
    return {
        "div": {SHORT[c]: v for c, v in nb.count_status(p, "diverged").items()},
        "unconv": {SHORT[c]: v for c, v in nb.count_status(p, "unconverged").items()},
        "runs_of": {SHORT[c]: len(rw.sel(p, controller=c)) for c in MAIN_CTLS},
        "div_cells": cell_list(p, nb.status_cells(div)),
        "div_negative": nb.negative_min_gain(div),
        "mit_unconv": ", ".join(mit_unconv) or "–",
        "others_unconv": ", ".join(map(ctl, others_unconv)) or "no other controller",
        "bad_runs": len(bad),
        "mit_bad": cell_list(p, nb.status_cells(r for r in bad if r["controller"] == MIT))
        or "none",
        "extent": {
            x: {w: rw.ref_extent(p, results, x, w) for w in ("y", "w")} for x in p.trajectories
        },
        "w_extents": ", ".join(
            f"{sig(rw.ref_extent(p, results, x, 'w'))} rad/s ({x})" for x in p.trajectories
        ),
        "g_low": p.plant_fields.get(g_low, {}).get("gain_w", math.nan),
        "g_low_mit": {k: rw.val(p, k, controller=MIT, **circle) for k in ("kx", "ky", "iae")},
        "g_low_base_iae": rw.val(p, "iae", controller=BASE, **circle),
    }


def _penalties(pens: Mapping[str, Any] | None) -> str:
    if pens is None:
        return "–"
    on = {k: v for k, v in pens.items() if v}
    if not on:
        return "no penalties"
    return "penalties " + ", ".join(f"{k} = {sig(v)}" for k, v in on.items())


def _tuned(law: str, stem: str, label: str, fs: Sweep, rep: Mapping[str, Any]) -> dict[str, Any]:
    """One row of the tuning table, from the tune's report (``tune.json``, as the tune ran:
    its search, objective and sampler) and the fair sweep's controller (the value used)."""
    d = fs.ctl_defs[label]
    best = rep.get("best", {})
    obj = rep.get("objective") or {}
    cells = obj.get("cells") or []
    return {
        "law": law,
        "label": label,
        "file": f"deploy/tunes/{stem}.toml",
        "params": ", ".join(f"{k} = {sig(v, 4)}" for k, v in d["params"].items()),
        "searched": ", ".join(
            f"{k} ∈ [{sig(v['low'])}, {sig(v['high'])}]{' (log)' if v.get('log') else ''}"
            for k, v in (rep.get("search") or {}).items()
        ),
        "objective": best.get("objective"),
        "trials": len(rep.get("trials", [])),
        "trial": best.get("number"),
        "seed": (rep.get("sampler") or {}).get("seed", "–"),
        "cells": [f"{c['trajectory']} {sig(c['iae'])}" for c in best.get("cells", [])],
        "aggregate": obj.get("aggregate", "–"),
        "plants": list(dict.fromkeys(str(c.get("plant", "nominal")) for c in cells)) or ["–"],
        "paths": list(dict.fromkeys(str(c["trajectory"]) for c in cells if "trajectory" in c)),
        "penalties": _penalties(obj.get("penalties")),
        "duration": obj.get("duration", math.nan),
    }


def _against(fs: Sweep, law: str, plants: list[str]) -> list[dict[str, Any]]:
    """The plants among ``plants`` (those of the kinds where ``law`` is ahead) on which it is
    higher than the tuned fixed gain on every path, with the IAE of both (paired by seed) and
    what the robot can execute of ω there (the plant's smaller gain × the limit)."""
    out = []
    w_max = LimitParams().w_max
    for pl in plants:
        pairs = [cmp.paired_cell(fs, law, fr.FIXED_T, t, pl) for t in fs.trajectories]
        if not pairs or not all(a > b * (1 + 1e-9) for a, b in pairs):
            continue
        f = fs.plant_fields.get(pl, {})
        g = min(float(f.get("gain_v", 1.0)), float(f.get("gain_w", 1.0)))
        out.append(
            {
                "plant": pl,
                "n": len(pairs),
                "iae": " / ".join(f"{sig(a)} vs {sig(b)}" for a, b in pairs),
                "gain": g,
                "w_exec": g * w_max,
                "w_max": w_max,
                "below_one": g < 1.0,
            }
        )
    return out


def _fair(fs: Sweep, tunes: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The fair comparison's section and headline finding."""
    missing = [c for c in fr.FAIR_CTLS if c not in fs.controllers]
    if missing:
        raise SystemExit(f"zentrack study: the fair sweep lacks controllers {missing}")
    comps = cmp.comparisons(fs, fr.FAIR_ADAPTIVE, fr.FIXED_T)
    tuned = [
        _tuned(law, stem, label, fs, tunes.get(law) or {})
        for law, (stem, label) in fr.TUNED.items()
    ]
    verdicts = []
    for a in fr.FAIR_ADAPTIVE:
        v = cmp.verdict(comps[a])
        o = cmp.overall(comps[a])
        kinds_of = cmp.kinds_of(fs)
        verdicts.append(
            {
                "law": a,
                "sig_kinds": [c.group for c in (*v["wins"], *v["losses"]) if c.p_sign < cmp.ALPHA],
                "against": _against(fs, a, [p for c in v["wins"] for p in kinds_of[c.group]]),
                "wins": [comparison_text(c) for c in v["wins"]],
                "win_groups": [c.group for c in v["wins"]],
                "wins_short": [comparison_short(c) for c in v["wins"]],
                "losses_short": [comparison_short(c) for c in v["losses"]],
                "wins_larger": cmp.largest(v["wins"]) > cmp.largest(v["losses"]),
                "params": fs.ctl_defs[a].get("params", {}),
                "losses": [comparison_text(c) for c in v["losses"]],
                "even": [comparison_text(c) for c in v["even"]],
                "lower": o.lower,
                "higher": o.higher,
                "n": o.n,
                "median": pct(o.median_rel),
                "p": sig(o.p_sign, 2),
                "significant": o.p_sign < cmp.ALPHA,
                "better": o.lower > o.higher,
            }
        )
    ref_vs_base = cmp.compare(fs, fr.FIXED_T, BASE, fs.plants, cmp.ALL)
    kinds = cmp.kinds_of(fs)
    return {
        "ctls": [f"`{c}`" for c in fr.FAIR_CTLS],
        "ref": fr.FIXED_T,
        "gain": fr.GAIN_T,
        "mit_tuned": fr.MIT_T,
        "changing": cmp.KINDS[5],
        "level": sig(100 * cmp.LEVEL),
        "alpha": sig(cmp.ALPHA),
        "tuned": tuned,
        "n_trials": sorted({x["trials"] for x in tuned}),
        "seeds": fs.seeds,
        "n_seeds": len(fs.seeds),
        "n_cells": len(fs.plants) * len(fs.trajectories),
        "n_plants": len(fs.plants),
        "n_runs": len(fs.rows),
        "kinds": [{"kind": k, "plants": ", ".join(ps)} for k, ps in kinds.items()],
        "n_differ": cmp.n_seeds_differ(fs, fr.FAIR_CTLS),
        "differ_plants": ", ".join(cmp.plants_seeds_differ(fs, fr.FAIR_CTLS)) or "none",
        "same_tune": fs.ctl_defs[fr.GAIN_T]["params"] == fs.ctl_defs[fr.FIXED_T]["params"],
        "fixed_k": sig(fs.ctl_defs[fr.FIXED_T]["params"].get("kx"), 4),
        "verdicts": verdicts,
        "by_law": {v["law"]: v for v in verdicts},
        "vs_base": {"lower": ref_vs_base.lower, "n": ref_vs_base.n},
        "meta": fs.meta,
        "mode": (fs.meta.get("engine") or {}).get("mode", "through processes"),
        "table": fair_table(fs, fr.FAIR_CTLS),
        "comparisons": comparisons_table(comps),
    }


def _options_text(fields: Mapping[str, Any]) -> str:
    """A world's backend and options as the sweep file writes them (one line of code)."""

    def v(x: Any) -> str:
        if isinstance(x, Mapping):
            return "{ " + ", ".join(f"{k} = {v(y)}" for k, y in x.items()) + " }"
        if isinstance(x, list | tuple):
            return "[" + ", ".join(v(y) for y in x) + "]"
        return f'"{x}"' if isinstance(x, str) else f"{x:g}" if isinstance(x, float) else str(x)

    opts = fields.get("backend_options") or {}
    return f"backend = {v(fields.get('backend', 'sim'))}" + "".join(
        f", {k} = {v(x)}" for k, x in opts.items()
    )


def _div_paths(ps: Sweep, c: str, plant: str) -> str:
    rows = rw.sel(ps, controller=c, plant=plant, status="diverged")
    ts = [t for t in ps.trajectories if any(r["trajectory"] == t for r in rows)]
    return f" (on {', '.join(ts)})" if ts else ""


def _delta(c: cmp.Comparison) -> str:
    """A comparison's median Δ and the cells where a side diverged."""
    s = pct(c.median_rel)
    if c.a_diverged:
        s += f"; the law diverged on {c.a_diverged} of {c.n} cells"
    if c.b_diverged:
        s += f"; the reference diverged on {c.b_diverged} of {c.n} cells"
    return s


def _physics(ps: Sweep) -> dict[str, Any]:
    """The physics section: the laws on the MuJoCo worlds beside the analytic plants."""
    missing = [c for c in ph.PHYS_CTLS if c not in ps.controllers]
    if missing:
        raise SystemExit(f"zentrack study: the physics sweep lacks controllers {missing}")
    results = ph.pair_results(ps)
    changed = ph.changes(results)
    by_pair = {(r.law, r.ref): r for r in results}
    worlds = ph.worlds_of(ps)
    analytic = [p for p in ps.plants if p not in worlds]
    odom = [w for w in worlds if (ps.plant_fields[w].get("backend_options") or {}).get("odometry") == "wheels"]
    laws = _law_divergence(ps, worlds, analytic)
    fair_pairs = [r for r in results if r.ref == fr.FIXED_T]
    return {
        "ctls": [f"`{c}`" for c in ph.PHYS_CTLS],
        "worlds": [{"label": w, "options": _options_text(ps.plant_fields[w])} for w in worlds],
        "analytic": analytic,
        "odom": odom,
        "n_plants": len(ps.plants),
        "n_cells": len(ps.plants) * len(ps.trajectories),
        "n_runs": len(ps.rows),
        "seeds": ps.seeds,
        "n_seeds": len(ps.seeds),
        "n_differ": cmp.n_seeds_differ(ps, ph.PHYS_CTLS),
        "meta": ps.meta,
        "mode": (ps.meta.get("engine") or {}).get("mode", "through processes"),
        "table": fair_table(ps, ph.PHYS_CTLS),
        "verdicts": verdicts_table(results, changed),
        "comparisons": world_comparisons_table(fair_pairs, [ph.ANALYTIC, ph.ALL_WORLDS]),
        "analytic_group": ph.ANALYTIC,
        "all_worlds": ph.ALL_WORLDS,
        "n_pairs": len(results),
        "changes": _change_rows(changed, by_pair),
        "small": sig(100 * ph.SMALL),
        "n_large": sum(not c.small for c in changed),
        "changed_pairs": sorted({f"`{c.law}` vs `{c.ref}`" for c in changed}),
        "all_changes": [
            c for c in changed if c.world == ph.ALL_WORLDS
        ],
        "laws": laws,
        "by_law": {x["law"]: x for x in laws},
        "twins": _twin_rows(ps),
        "slow": _slow_rows(ps),
    }


def _law_divergence(ps: Sweep, worlds: list[str], analytic: list[str]) -> list[dict[str, Any]]:
    """Per law, its diverged and total runs on the worlds and on the analytic plants, and the
    worlds it diverged on."""
    laws = []
    for c in ph.PHYS_CTLS:
        on_w, on_a = ph.status_counts(ps, c, worlds), ph.status_counts(ps, c, analytic)
        laws.append(
            {
                "law": c,
                "div_w": on_w.get("diverged", 0),
                "runs_w": sum(on_w.values()),
                "div_a": on_a.get("diverged", 0),
                "runs_a": sum(on_a.values()),
                "where": ", ".join(f"{p} ({n})" for p, n in ph.diverged_worlds(ps, c).items()),
            }
        )
    return laws


def _change_rows(
    changed: list[ph.Change], by_pair: dict[tuple[str, str], ph.PairResult]
) -> list[dict[str, Any]]:
    """The verdicts the physics changed, with both groups' differences."""
    return [
        {
            "law": c.law,
            "ref": c.ref,
            "world": c.world,
            "analytic": c.analytic,
            "physics": c.physics,
            "d_world": _delta(by_pair[c.law, c.ref].by_group[c.world]),
            "d_analytic": _delta(by_pair[c.law, c.ref].by_group[ph.ANALYTIC]),
            "small": c.small,
        }
        for c in changed
    ]


def _twin_rows(ps: Sweep) -> list[dict[str, Any]]:
    """Per pair of worlds differing only in odometry, the laws that diverged on either."""
    return [
        {
            "truth": wt,
            "odom": wo,
            "laws": [
                {
                    "law": c,
                    "div_t": len(rw.sel(ps, controller=c, plant=wt, status="diverged")),
                    "div_o": len(rw.sel(ps, controller=c, plant=wo, status="diverged")),
                    "paths_t": _div_paths(ps, c, wt),
                    "paths_o": _div_paths(ps, c, wo),
                    "n_t": len(rw.sel(ps, controller=c, plant=wt)),
                    "n_o": len(rw.sel(ps, controller=c, plant=wo)),
                }
                for c in ph.PHYS_CTLS
                if rw.sel(ps, controller=c, plant=[wt, wo], status="diverged")
            ],
        }
        for wt, wo in ph.odometry_twins(ps)
    ]


def _slow_rows(ps: Sweep) -> list[dict[str, Any]]:
    """The worlds too slow for some path, with their top speed and those paths."""
    return [
        {
            "world": x["world"],
            "top": x["top"],
            "paths": ", ".join(f"{t} {sig(v)}" for t, v in x["paths"].items()),
        }
        for x in ph.too_slow(ps)
    ]


def environment() -> jinja2.Environment:
    env = jinja2.Environment(
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        undefined=jinja2.StrictUndefined,
        autoescape=False,
    )
    env.filters["g"] = sig
    return env


def template_text() -> str:
    return resources.files("zentrack.deploy.experiments.study").joinpath("template.md").read_text("utf-8")


def render(ctx: Mapping[str, Any], template: str | None = None) -> str:
    """The page: ``template`` (default: the package's template.md) filled with ``ctx``."""
    text = environment().from_string(template or template_text()).render(**ctx)
    return text.rstrip() + "\n"
