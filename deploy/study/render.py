"""The reproduction page: the numbers of :mod:`.numbers`, formatted, filled into ``template.md``.

Why jinja2 and not ``string.Template``: the prose has conditionals (a relaunch sentence only
when a launch was retried; "not in: …" only when a law lost a cell; a figure block only when its
figures exist) and loops (per-plant gain ranges, per-trajectory rankings), which
``string.Template`` cannot express without moving the sentences back into Python.  The template
holds every sentence; this module formats numbers (:func:`~zentrack.analysis.table.sig`),
lists of cells and the tables (:func:`~zentrack.analysis.table.markdown`), and computes nothing
that the page states — that is :mod:`.numbers`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict
from importlib import resources
from pathlib import Path
from typing import Any

import jinja2

from zentrack.analysis.metrics import METRIC_TITLES, metric_heading
from zentrack.analysis.table import left_at, left_of, markdown, sig
from zentrack.control.laws import FlParams, MitParams, PaperParams
from zentrack.control.limits import LimitParams
from zentrack.control.spec import StartParams
from zentrack.deploy.study import numbers as nb
from zentrack.deploy.study.numbers import (
    ADAPTIVE,
    BASE,
    FIX1,
    FL,
    MAIN_CTLS,
    MIT,
    MITK1,
    NOMINAL,
    PAPER,
    SWEEPS,
    Cells,
    Results,
    Sweep,
)

MARK = {"ok": "", "unconverged": " ~", "diverged": " ✗", "failed": " ⚠", "missing": " ?"}
#: the names the template uses for the controllers of the claims
SHORT = {BASE: "base", FIX1: "fix1", PAPER: "paper", MIT: "mit", FL: "fl", MITK1: "mitk1"}
#: the plant of §5's saturation argument: the one with ω actuator gain 0.5
LOW_GAIN = 0.5


# ---------------------------------------------------------------------------------------------
# formatting
# ---------------------------------------------------------------------------------------------


def marked(v: float, status: str) -> str:
    return sig(v) + MARK[status]


def cell_text(c: nb.Cell) -> str:
    """The mean, ``±`` half the seeds' range where they differ, and the status mark."""
    s = sig(c.mean)
    sp = c.spread
    if nb.finite(sp) and sp > 0 and abs(sp) > 1e-3 * max(abs(c.mean), 1e-9):
        s += f" ±{sig(sp / 2, 2)}"
    return s + MARK[c.worst]


def ranges(ns: Iterable[int]) -> str:
    """``rows 1–4, 9`` (or ``N rows`` when that would be long)."""
    ns = sorted(set(ns))
    if not ns:
        return "–"
    out, start, prev = [], ns[0], ns[0]
    for n in ns[1:]:
        if n == prev + 1:
            prev = n
            continue
        out.append(f"{start}–{prev}" if prev > start else f"{start}")
        start = prev = n
    out.append(f"{start}–{prev}" if prev > start else f"{start}")
    return "rows " + ", ".join(out) if len(out) <= 6 else f"{len(ns)} rows"


def source(sw: Sweep, **kw: Any) -> str:
    runs, launches = nb.source(sw, **kw)
    return f"`{sw.name}` {ranges(runs)} (launches {', '.join(launches)})"


def cell_list(p: Sweep, cells: Cells) -> str:
    """'t / p, …', grouped by trajectory when long."""
    if len(cells) <= 6:
        return ", ".join(f"{t} / {pl}" for t, pl in cells)
    by_t: dict[str, list[str]] = {}
    for t, pl in cells:
        by_t.setdefault(t, []).append(pl)
    parts = []
    for t in p.trajectories:
        ps = by_t.get(t, [])
        if not ps:
            continue
        if len(ps) == len(p.plants):
            parts.append(f"{t} on all {len(ps)} plants")
        elif len(ps) <= 3:
            parts.append(f"{t} / {', '.join(ps)}")
        else:
            parts.append(f"{t} on {len(ps)} plants")
    return "; ".join(parts)


def per_traj(p: Sweep, key: str) -> dict[str, str]:
    """'a / b / c' over the trajectories of the nominal plant, per controller (short name)."""
    return {
        SHORT[c]: " / ".join(marked(v, st) for v, st in nb.per_traj(p, c, key)) for c in MAIN_CTLS
    }


def ctl(c: str) -> str:
    return f"`{c}`"


# ---------------------------------------------------------------------------------------------
# tables
# ---------------------------------------------------------------------------------------------


def sweeps_table(sweeps: Mapping[str, Sweep]) -> str:
    rows = []
    for name in SWEEPS:
        s = sweeps[name]
        m = s.meta
        rows.append(
            [
                f"`{name}`",
                str(m["runs"]),
                str(m["launches"]),
                str(nb.relaunched(m)),
                f"{m['wall_s']:.0f} s",
                ", ".join(f"{k} {v}" for k, v in m["status"].items() if v),
                sig(m.get("inproc_dev_max")),
                f"`{s.folder}`",
            ]
        )
    head = ["sweep", "runs", "launches", "relaunched", "wall time", "status"]
    head += ["max in-process Δ", "folder"]
    return markdown(head, rows, left_at({0, 5, 7}))


def controllers_table(p: Sweep) -> str:
    rows = []
    for c in p.controllers:
        d = p.ctl_defs[c]
        rows.append(
            [ctl(c), f"`{d['law']}`", json.dumps(d["params"]) if d["params"] else "defaults"]
        )
    return markdown(["label", "law", "params"], rows, left_of(3))


def plants_table(p: Sweep) -> str:
    rows = []
    for pl in p.plants:
        desc = ", ".join(f"{k} = {v}" for k, v in p.plant_fields[pl].items())
        rows.append([pl, desc, "yes" if pl in p.stochastic else "no"])
    return markdown(["plant", "fields", "depends on seed"], rows, left_of(3))


def nominal_table(p: Sweep, keys: Sequence[str]) -> str:
    """Trajectories × main controllers on the nominal plant (a metric column if several)."""
    rows = []
    for t in p.trajectories:
        for key in keys:
            lead = [t, key] if len(keys) > 1 else [t]
            cs = [nb.cell(p, key, controller=c, trajectory=t, plant=NOMINAL) for c in MAIN_CTLS]
            rows.append(lead + [cell_text(x) for x in cs])
    head = ["trajectory", *(["metric"] if len(keys) > 1 else []), *map(ctl, MAIN_CTLS)]
    return markdown(head, rows, left_of(2 if len(keys) > 1 else 1))


def per_trajectory_tables(p: Sweep, key: str, ctls: Sequence[str]) -> str:
    """Per trajectory: plants × controllers, with its source line."""
    out = []
    for t in p.trajectories:
        rows = [
            [pl] + [cell_text(nb.cell(p, key, controller=c, trajectory=t, plant=pl)) for c in ctls]
            for pl in p.plants
        ]
        out += [f"**{t}** — {METRIC_TITLES[key]}", ""]
        out += [markdown(["plant", *map(ctl, ctls)], rows, left_of(1)), ""]
        out += [f"<sub>source: {source(p, trajectory=t, controller=list(ctls))}</sub>"]
        out += [""]
    return "\n".join(out[:-1])


def gains_table(rows: list[dict[str, Any]]) -> str:
    cols = ("first", "max", "min", "final", "settle")
    cells = [
        [r["trajectory"], ctl(r["controller"]), r["gain"], *(sig(r[c]) for c in cols)] for r in rows
    ]
    head = ["trajectory", "controller", "gain", "first", "max", "min", "final", "t_settle [s]"]
    return markdown(head, cells, left_of(3))


def claims_table(p: Sweep) -> str:
    counts = nb.claims_by_plant(p)
    n = len(p.trajectories)
    rows = [[pl] + [f"{c}/{n}" for c in counts[pl]] for pl in p.plants]
    return markdown(["plant", *(name for name, _ in nb.CLAIMS)], rows, left_of(1))


def translation_tables(t: Sweep) -> str:
    out = []
    for pl in t.plants:
        rows = []
        for tr in t.trajectories:
            for c in t.controllers:
                kws = [dict(controller=c, trajectory=tr, plant=pl, offset=o) for o in t.offsets]
                cells = [cell_text(nb.cell(t, "iae", **kw)) for kw in kws]
                guard = ""
                if c == PAPER:
                    gs = [r[0]["counters"] if (r := nb.sel(t, **kw)) else None for kw in kws]
                    guard = " / ".join(
                        "–" if g is None else nb.counter(g, "guard_atanh") for g in gs
                    )
                rows.append([tr, ctl(c), *cells, guard])
        head = ["trajectory", "controller", *t.offsets, "paper: atanh guard"]
        out += [f"**{pl} plant**", "", markdown(head, rows, left_of(2)), ""]
        out += [f"<sub>source: {source(t, plant=pl)}</sub>", ""]
    return "\n".join(out[:-1])


def best_fixed_table(r: dict[str, Any]) -> str:
    def b(x: float, ref: float) -> str:
        s = sig(x)
        return f"**{s}**" if x < ref else s

    rows = []
    for t, pl, best, bestf, m, m1 in r["rows"]:
        bi, bf = best[2]["iae"], bestf[2]["final"]
        rows.append(
            [
                *(t, pl, sig(best[0]), sig(bi), b(m["iae"], bi), b(m1["iae"], bi)),
                *(sig(bestf[0]), sig(bf), b(m["final"], bf), b(m1["final"], bf)),
            ]
        )
    head = ["trajectory", "plant", "best k (IAE)", "its IAE", "`mit` IAE", "`mit k0=1` IAE"]
    head += ["best k (final)", "its final ρ", "`mit` final ρ", "`mit k0=1` final ρ"]
    return markdown(head, rows, left_of(2))


def diverged_table(p: Sweep, div: list[nb.Row]) -> str:
    rows = [
        [r["trajectory"], r["plant"]]
        + [sig(r[k]) for k in ("max", "final", "kx_min", "ky_min")]
        + [r["note"], f"`{r['log']}` `{r['robot']}`"]
        for r in sorted(div, key=lambda r: r["run"])
        if r["seed"] == p.seeds[0]
    ]
    head = ["trajectory", "plant", "max ρ", "final ρ", "min kx", "min ky", "reason", "log, robot"]
    return markdown(head, rows, left_at({0, 1, 6, 7}))


def not_ok_table(bad: list[dict[str, Any]]) -> str:
    rows = [
        [
            *(ctl(b["controller"]), b["trajectory"], b["plant"], f"{b['unconverged']}/{b['runs']}"),
            *(sig(b["final"]), sig(b["max"]), f"{100 * b['sat_w_frac']:.0f} %"),
        ]
        for b in bad
    ]
    head = ["controller", "trajectory", "plant", "runs", "final ρ", "max ρ", "ω saturated"]
    return markdown(head, rows, left_of(3))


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
) -> dict[str, Any]:
    """Everything the template fills in: the numbers of :mod:`.numbers`, formatted."""
    p, t, f = sweeps["paper"], sweeps["translation"], sweeps["fixed_gains"]
    missing = [c for c in MAIN_CTLS if c not in p.controllers]
    if missing:
        raise SystemExit(f"zentrack study: the paper sweep lacks controllers {missing}")
    n = len(nb.cells(p))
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
        **_claims(p, n),
        **_translation(t),
        **_best_fixed(p, f),
        **_failures(p, results),
        "tables": {
            "sweeps": sweeps_table(sweeps),
            "controllers": controllers_table(p),
            "plants": plants_table(p),
            "nominal_iae": nominal_table(p, ["iae"]),
            "nominal_final": nominal_table(p, ["final"]),
            "nominal_velocity": nominal_table(p, ["tv_v", "tv_w", "sat_w"]),
            "iae_all": per_trajectory_tables(p, "iae", MAIN_CTLS),
            "gains": gains_table(nb.gain_rows(p, results)),
            "claims": claims_table(p),
            "translation": translation_tables(t),
            "best_fixed": best_fixed_table(nb.mit_vs_best(p, f)),
            "diverged": diverged_table(p, nb.sel(p, controller=PAPER, status="diverged")),
            "not_ok": not_ok_table(nb.not_ok_cells(p)),
        },
        "source": {
            "nominal": source(p, plant=NOMINAL, controller=list(MAIN_CTLS)),
            "gains": source(p, plant=NOMINAL, controller=list(nb.GAIN_CTLS), seed=seed0),
            "best": source(p, controller=[BASE, FIX1, MIT, MITK1], seed=f.seeds[0]),
        },
        "figs": figure_links(figures, out),
    }


def _setup(sweeps: Mapping[str, Sweep], p: Sweep, d: dict[str, Any]) -> dict[str, Any]:
    """§1: the run's parameters, the launches, the checks."""
    start = asdict(StartParams())
    start.update(d.get("defaults", {}).get("start", {}))
    relaunch, shutdown = nb.relaunches(sweeps)
    ncell, dev = nb.determinism(p)
    wall, ticks = nb.launch_times(p.meta)
    return {
        "duration": d["duration"],
        "T": d["T"],
        "ticks": nb.n_ticks(p),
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
        "relaunch": [f"`{s}` {i}: {w} (`{fo}`)" for s, i, w, fo in relaunch],
        "relaunch_shutdown": shutdown,
        "inproc_checked": sum(s.meta.get("inproc_checked", 0) for s in sweeps.values()),
        "inproc_dev": max(s.meta.get("inproc_dev_max") or 0 for s in sweeps.values()),
        "det_cells": ncell,
        "det_dev": dev,
    }


def _claims(p: Sweep, n: int) -> dict[str, Any]:
    """Headline findings and §2: who beats whom, velocity, gains, other plants."""
    won = {SHORT[a]: {SHORT[b]: nb.beats(p, a, b) for b in (BASE, FIX1, FL)} for a in ADAPTIVE}
    fin = [nb.val(p, "final", controller=BASE, trajectory=x, plant=NOMINAL) for x in p.trajectories]
    kxm = [r["kx_max"] for r in nb.sel(p, controller=PAPER, plant=NOMINAL)]
    paper_runs = nb.sel(p, controller=PAPER)
    others = [pl for pl in p.plants if pl != NOMINAL]
    differ = nb.claims_differ(p)
    gains = nb.actuator_gains(p, [pl for pl, _ in differ])
    same, total = nb.same_ranking(p)
    return {
        "base_k": p.ctl_defs[BASE]["params"]["kx"],
        "beats": {a: {b: len(cs) for b, cs in bs.items()} for a, bs in won.items()},
        "lost_base": {
            a: cell_list(p, [c for c in nb.cells(p) if c not in bs["base"]])
            for a, bs in won.items()
        },
        "won_fix1": {
            a: cell_list(p, bs["fix1"]) if len(bs["fix1"]) <= 8 else "" for a, bs in won.items()
        },
        "won_fl": {a: cell_list(p, bs["fl"]) for a, bs in won.items()},
        "fl_beats_fix1": len(nb.beats(p, FL, FIX1)),
        "fl_ratio": nb.ratio_range(p, FL, FIX1),
        "base_final": (min(fin), max(fin)),
        "tvw": {SHORT[a]: len(nb.more(p, a, BASE, "tv_w")) for a in ADAPTIVE},
        "tvw_fl": {SHORT[a]: len(nb.more(p, a, FL, "tv_w")) for a in ADAPTIVE},
        "velocity": [
            {
                "law": a,
                "metric": nm,
                "worse": len(nb.more(p, a, BASE, key)),
                "below_fl": n - len(nb.more(p, a, FL, key)),
            }
            for a in ADAPTIVE
            for key, nm in (("tv_v", "v"), ("tv_w", "ω"))
        ],
        "paper_kx_max": (min(kxm), max(kxm)),
        "mit_smoother": len(nb.more(p, PAPER, MIT, "tv_w")),
        "iae": per_traj(p, "iae"),
        "tv_w": per_traj(p, "tv_w"),
        "paper_axis": nb.PAPER_AXIS,
        "settle_frac": nb.SETTLE_FRAC,
        "gain_over": nb.above_axis(paper_runs),
        "gain_negative": len(nb.negative_gain(paper_runs)),
        "paper_runs": len(paper_runs),
        "mit_kmax": nb.max_gain(p, MIT),
        "mit_finals": "; ".join(
            f"{pl} {sig(a)}–{sig(b)}" for pl, (a, b) in nb.final_gain_range(p, MIT).items()
        ),
        "robot_plants": len(others),
        "robot_same": len(others) - len(differ),
        "robot_differ": "; ".join(f"{pl} ({', '.join(cs)})" for pl, cs in differ),
        "robot_gains": ", ".join(sig(g) for g in gains.values())
        if differ and len(gains) == len(differ)
        else "",
        "rank_same": same,
        "rank_total": total,
        "ranks": "; ".join(f"{x}: {' < '.join(nb.rank(p, x, NOMINAL))}" for x in p.trajectories),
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
    div = nb.sel(p, controller=PAPER, status="diverged")
    mit_unconv, others_unconv = nb.unconverged_elsewhere(p, MIT)
    bad = nb.not_ok_runs(p)
    g_low = nb.plant_with_gain(p, LOW_GAIN)
    circle = {"trajectory": "circle", "plant": g_low}
    return {
        "div": {SHORT[c]: v for c, v in nb.count_status(p, "diverged").items()},
        "unconv": {SHORT[c]: v for c, v in nb.count_status(p, "unconverged").items()},
        "runs_of": {SHORT[c]: len(nb.sel(p, controller=c)) for c in MAIN_CTLS},
        "div_cells": cell_list(p, nb.status_cells(div)),
        "div_negative": nb.negative_min_gain(div),
        "mit_unconv": ", ".join(mit_unconv) or "–",
        "others_unconv": ", ".join(map(ctl, others_unconv)) or "no other controller",
        "bad_runs": len(bad),
        "mit_bad": cell_list(p, nb.status_cells(r for r in bad if r["controller"] == MIT))
        or "none",
        "extent": {
            x: {w: nb.ref_extent(p, results, x, w) for w in ("y", "w")} for x in p.trajectories
        },
        "w_extents": ", ".join(
            f"{sig(nb.ref_extent(p, results, x, 'w'))} rad/s ({x})" for x in p.trajectories
        ),
        "g_low": p.plant_fields.get(g_low, {}).get("gain_w", math.nan),
        "g_low_mit": {k: nb.val(p, k, controller=MIT, **circle) for k in ("kx", "ky", "iae")},
        "g_low_base_iae": nb.val(p, "iae", controller=BASE, **circle),
    }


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
    return resources.files("zentrack.deploy.study").joinpath("template.md").read_text("utf-8")


def render(ctx: Mapping[str, Any], template: str | None = None) -> str:
    """The page: ``template`` (default: the package's template.md) filled with ``ctx``."""
    text = environment().from_string(template or template_text()).render(**ctx)
    return text.rstrip() + "\n"
