"""The page's formatted pieces: cells (mean ± half the seeds' range, status mark), lists of
cells, source lines, and every table — each laid out by :func:`zentrack.analysis.table.markdown`
with numbers in the :func:`~zentrack.analysis.table.sig` style.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from zentrack.analysis.metrics import METRIC_TITLES
from zentrack.analysis.table import left_at, left_of, markdown, sig
from zentrack.deploy.experiments.study import numbers as nb
from zentrack.deploy.experiments.study import rows as rw
from zentrack.deploy.experiments.study.rows import (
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
    Sweep,
)

MARK = {"ok": "", "unconverged": " ~", "diverged": " ✗", "failed": " ⚠", "missing": " ?"}
#: the names the template uses for the controllers of the claims
SHORT = {BASE: "base", FIX1: "fix1", PAPER: "paper", MIT: "mit", FL: "fl", MITK1: "mitk1"}


# ---------------------------------------------------------------------------------------------
# formatting
# ---------------------------------------------------------------------------------------------


def marked(v: float, status: str) -> str:
    return sig(v) + MARK[status]


def cell_text(c: rw.Cell) -> str:
    """The mean, ``±`` half the seeds' range where they differ, and the status mark."""
    s = sig(c.mean)
    sp = c.spread
    if rw.finite(sp) and sp > 0 and abs(sp) > 1e-3 * max(abs(c.mean), 1e-9):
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
    runs, launches = rw.source(sw, **kw)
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
        SHORT[c]: " / ".join(marked(v, st) for v, st in rw.per_traj(p, c, key)) for c in MAIN_CTLS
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
                (m.get("engine") or {}).get("mode", "–"),
                str(m.get("inproc_checked", 0)),
                sig(m.get("inproc_dev_max")),
                f"`{s.folder}`",
            ]
        )
    head = ["sweep", "runs", "launches", "relaunched", "wall time", "status", "mode"]
    head += ["cross-checked", "max Δ launched vs in process", "folder"]
    return markdown(head, rows, left_at({0, 5, 6, 9}))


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
            cs = [rw.cell(p, key, controller=c, trajectory=t, plant=NOMINAL) for c in MAIN_CTLS]
            rows.append(lead + [cell_text(x) for x in cs])
    head = ["trajectory", *(["metric"] if len(keys) > 1 else []), *map(ctl, MAIN_CTLS)]
    return markdown(head, rows, left_of(2 if len(keys) > 1 else 1))


def per_trajectory_tables(p: Sweep, key: str, ctls: Sequence[str]) -> str:
    """Per trajectory: plants × controllers, with its source line."""
    out = []
    for t in p.trajectories:
        rows = [
            [pl] + [cell_text(rw.cell(p, key, controller=c, trajectory=t, plant=pl)) for c in ctls]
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
                cells = [cell_text(rw.cell(t, "iae", **kw)) for kw in kws]
                guard = ""
                if c == PAPER:
                    gs = [r[0]["counters"] if (r := rw.sel(t, **kw)) else None for kw in kws]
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
    head = ["trajectory", "plant"]
    for key in ("iae", "final"):
        name = METRIC_TITLES[key]
        by = "IAE" if key == "iae" else "final"
        head += [f"best k ({by})", f"its {name}", f"`{MIT}` {name}", f"`{MITK1}` {name}"]
    return markdown(head, rows, left_of(2))


def diverged_table(p: Sweep, div: list[rw.Row]) -> str:
    rows = [
        [r["trajectory"], r["plant"]]
        + [sig(r[k]) for k in ("max", "final", "kx_min", "ky_min")]
        + [r["note"], f"`{r['log']}` `{r['robot']}`"]
        for r in sorted(div, key=lambda r: r["run"])
        if r["seed"] == p.seeds[0]
    ]
    head = ["trajectory", "plant", *(METRIC_TITLES[k] for k in ("max", "final"))]
    head += ["min kx", "min ky", "reason", "log, robot"]
    return markdown(head, rows, left_at({0, 1, 6, 7}))


def not_ok_table(bad: list[dict[str, Any]]) -> str:
    rows = [
        [
            *(ctl(b["controller"]), b["trajectory"], b["plant"], f"{b['unconverged']}/{b['runs']}"),
            *(sig(b["final"]), sig(b["max"]), f"{100 * b['sat_w_frac']:.0f} %"),
        ]
        for b in bad
    ]
    head = ["controller", "trajectory", "plant", "runs"]
    head += [METRIC_TITLES[k] for k in ("final", "max", "sat_w")]
    return markdown(head, rows, left_of(3))


# ---------------------------------------------------------------------------------------------
# the fair comparison
# ---------------------------------------------------------------------------------------------


def ci_text(ci: Any, status: str) -> str:
    """A cell's mean IAE over the seeds, ``±`` the 95 % t-interval's half-width where the
    seeds differ, and the status mark."""
    # imported here, not at the top: zentrack.deploy.experiments.study.tables is imported by it
    from zentrack.deploy.experiments.study import comparison as cmp

    if ci is None:
        return "–" + MARK[status]
    s = sig(ci.mean)
    if cmp.seeds_differ(ci):
        s += f" ±{sig(ci.half, 2)}"
    return s + MARK[status]


def fair_table(sw: Sweep, ctls: Sequence[str]) -> str:
    """Per plant × path, the IAE of each law (mean over the seeds ± 95 % CI)."""
    # imported here, not at the top: zentrack.deploy.experiments.study.tables is imported by it
    from zentrack.deploy.experiments.study import comparison as cmp

    rows = []
    for pl in sw.plants:
        for t in sw.trajectories:
            cells = [
                ci_text(
                    cmp.iae_ci(sw, c, t, pl), rw.worst(sw, controller=c, trajectory=t, plant=pl)
                )
                for c in ctls
            ]
            rows.append([pl, t, *cells])
    return markdown(["plant", "path", *(ctl(c) for c in ctls)], rows, left_at({0, 1}))


def pct(x: float) -> str:
    """A relative difference as a signed percentage (three significant digits)."""
    if not rw.finite(x):
        return "–"
    return ("+" if x > 0 else "") + sig(100 * x) + " %"


def p_text(p: float) -> str:
    return sig(p, 2)


def comparisons_table(cs: Mapping[str, Sequence[Any]]) -> str:
    """Per adaptive law and kind of plant: cells lower / higher than the tuned fixed gain, the
    median relative difference, the sign test's p."""
    rows = []
    for a, comps in cs.items():
        for c in comps:
            rows.append(
                [
                    ctl(a),
                    f"**{c.group}**" if c.group == "all plants" else c.group,
                    str(c.n),
                    str(c.lower),
                    str(c.higher),
                    str(c.ties),
                    f"{c.a_diverged} / {c.b_diverged}",
                    str(c.left_out),
                    pct(c.median_rel),
                    p_text(c.p_sign),
                ]
            )
    head = [
        "law",
        "plants",
        "cells",
        "lower IAE",
        "higher IAE",
        "tied",
        "diverged: law / fixed",
        "left out",
        "median Δ",
        "sign-test p",
    ]
    return markdown(head, rows, left_at({0, 1}))


def comparison_short(c: Any) -> str:
    """'kind (median Δ x %)'."""
    return f"{c.group} ({pct(c.median_rel)})"


def counts_text(c: Any) -> str:
    """'lower in a, tied in t of n cells' (ties named only when there are some), then the
    cells counted from a divergence and those left out, where there are some."""
    s = f"lower IAE in {c.lower}"
    s += f", tied in {c.ties}" if c.ties else ""
    s += f" of {c.n} cells"
    if getattr(c, "a_diverged", 0):
        s += f", {c.a_diverged} counted as higher where it diverged"
    if getattr(c, "b_diverged", 0):
        s += f", {c.b_diverged} counted as lower where the fixed gain diverged"
    if getattr(c, "left_out", 0):
        s += f", {c.left_out} left out (no shared finite seed)"
    return s


def comparison_text(c: Any) -> str:
    """'kind (lower in a[, tied in t] of n cells, median Δ x %, p = …)'."""
    return f"{c.group} ({counts_text(c)}, median {pct(c.median_rel)}, p = {p_text(c.p_sign)})"


# ---------------------------------------------------------------------------------------------
# the physics section
# ---------------------------------------------------------------------------------------------

#: a verdict's mark in the verdicts table
VERDICT_MARK = {"lower": "↓", "higher": "↑", "even": "=", "–": "–"}


def verdicts_table(results: Sequence[Any], changed: Sequence[Any]) -> str:
    """Per law against its reference (rows) and group of plants (columns): the cells where the
    law's IAE is lower, of the cells, the median Δ and the verdict's mark (↓ lower, ↑ higher,
    = neither); a verdict that differs from the analytic plants' in bold."""
    if not results:
        return ""
    gs = list(results[0].by_group)
    bold = {(c.law, c.ref, c.world) for c in changed}
    rows = []
    for r in results:
        cells = []
        for g in gs:
            c = r.by_group[g]
            s = f"{c.lower}/{c.n} {pct(c.median_rel)} {VERDICT_MARK[r.verdict(g)]}"
            cells.append(f"**{s}**" if (r.law, r.ref, g) in bold else s)
        rows.append([ctl(r.law), ctl(r.ref), *cells])
    return markdown(["law", "against", *gs], rows, left_at({0, 1}))


def world_comparisons_table(results: Sequence[Any], groups: Sequence[str]) -> str:
    """The paired comparisons of some pairs on some groups (:func:`comparisons_table`'s
    columns), the reference named in the law column."""
    cs = {f"{r.law}` vs `{r.ref}": [r.by_group[g] for g in groups] for r in results}
    return comparisons_table(cs)
