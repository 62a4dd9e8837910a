"""What a sweep writes and prints: ``results.csv`` / ``results.json`` / ``results.md`` (one
row per grid point), ``results_iae.png`` / ``.svg`` (the IAE over the grid), ``sweep.json`` (the meta: timing, host, status counts, the definition),
the summary on stdout, and :func:`load_results` to read a finished sweep folder back.

Tables go through ``zentrack.analysis.table`` (one renderer, an empty value as its ``EMPTY``;
an empty field in the CSV); NaN becomes ``null`` in JSON
through ``zentrack.analysis.report.jsonable`` (one rule)."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import platform
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from zentrack import __version__
from zentrack.analysis.metrics import SHORT_METRIC_NAMES
from zentrack.analysis.plots import plot_sweep, save
from zentrack.analysis.report import jsonable
from zentrack.analysis.table import cell, left_in, left_of, markdown
from zentrack.deploy.experiments.sweep.rows import (
    COLUMNS,
    EXTRA_COLUMNS,
    METRICS,
    NOT_RUN,
    STATUSES,
    TEXT_COLUMNS,
)
from zentrack.deploy.experiments.sweep.spec import SweepDef

#: the columns of the runs table in ``results.md`` (the CSV and JSON hold them all)
MD_COLUMNS = (
    "run",
    "controller",
    "trajectory",
    "offset",
    "plant",
    "seed",
    "status",
    *SHORT_METRIC_NAMES,
    "inproc_dev",
    "note",
    "log",
    "robot",
)
#: diverged/failed rows the summary lists (the rest are in results.md)
SUMMARY_BAD_ROWS = 12


@dataclass
class SweepResult:
    rows: list[dict[str, Any]]
    meta: dict[str, Any]
    out: Path
    interrupted: bool = False


def _csv_cell(v: Any) -> Any:
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return "" if v is None else v


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([_csv_cell(r.get(k)) for k in COLUMNS])


def md_table(rows: list[dict[str, Any]], columns: list[str] | tuple[str, ...]) -> str:
    cols = list(columns)
    cells = [[cell(r.get(c)).replace("|", "\\|") for c in cols] for r in rows]
    return markdown(cols, cells, left_in(cols, TEXT_COLUMNS))


def shown_statuses(rows: list[dict[str, Any]]) -> tuple[str, ...]:
    """The statuses counted: every verdict, and ``not run`` when a cell did not run."""
    return (*STATUSES, NOT_RUN) if any(r["status"] == NOT_RUN for r in rows) else STATUSES


def status_counts(rows: list[dict[str, Any]]) -> dict[str, int]:
    return {s: sum(1 for r in rows if r["status"] == s) for s in shown_statuses(rows)}


def status_by_controller(rows: list[dict[str, Any]]) -> str:
    """The Markdown table of status counts per controller."""
    shown = shown_statuses(rows)
    by_ctl: dict[str, dict[str, int]] = {}
    for r in rows:
        d = by_ctl.setdefault(r["controller"], dict.fromkeys(shown, 0))
        d[r["status"]] += 1
    cells = [[ctl, *(str(d[s]) for s in shown)] for ctl, d in by_ctl.items()]
    return markdown(["controller", *shown], cells, left_of(1))


def render_md(sw: SweepDef, rows: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    counts = status_counts(rows)
    lines = [
        f"# Sweep `{sw.name}`",
        "",
        sw.description or "",
        "",
        f"- grid: {len(sw.controllers)} controllers × {len(sw.trajectories)} trajectories × "
        f"{len(sw.plants)} plants × {len(sw.offsets)} offsets × {len(sw.seeds)} seeds = "
        f"{len(rows)} runs ({_how(meta)}), lockstep, {sw.duration:g} s of T = {sw.T:g} s each",
        f"- wall time: {meta['wall_s']:.1f} s on {meta['host']} ({meta['cpu_count']} cores)",
        "- status: " + ", ".join(f"{k} {v}" for k, v in counts.items()),
        *([f"- {_cells_line(meta)}"] if meta.get("interrupted") else []),
        f"- {_check_line(meta)}",
        "",
        "Status: `failed` = the harness did not produce a trustworthy run (no data, a component"
        " failed, lockstep timeouts, messages lost); `diverged` = ρ or a gain not finite, max ρ >"
        f" {sw.status.diverged_max:g} m, or final ρ > ρ(0); `unconverged` = bounded but final ρ >"
        f" {sw.status.unconverged_final:g} m; `ok` otherwise.",
        "",
        status_by_controller(rows),
        "",
        *_mismatch_lines(meta),
        "## Runs",
        "",
        md_table(rows, MD_COLUMNS),
        "",
    ]
    return "\n".join(lines)


def _how(meta: dict[str, Any]) -> str:
    """How the cells ran (the engine's mode, its workers)."""
    eng = meta.get("engine", {})
    if eng.get("mode") == "in process":
        return f"in process on {meta['jobs']} Dask workers"
    return f"in {meta['launches']} launches through the processes, {meta['jobs']} Dask workers"


def _cells_line(meta: dict[str, Any]) -> str:
    """How many cells ran, were cross-checked, did not run (an interrupted sweep)."""
    n = meta.get("cells") or {}
    line = f"cells: {n.get('ran', meta['runs'])} of {meta['runs']} ran"
    if (meta.get("cross_check") or {}).get("fraction") is not None:
        line += f", {n.get('cross_checked', 0)} cross-checked"
    if n.get("not_run"):
        line += f", {n['not_run']} not run (interrupted; --resume OUT runs them)"
    return line


def _check_line(meta: dict[str, Any]) -> str:
    """The check of the processes against the control core, as one sentence."""
    cc = meta.get("cross_check") or {}
    dev = meta.get("inproc_dev_max")
    largest = f"largest metric difference {cell(dev) if dev is not None else 'none'}"
    if cc.get("fraction") is not None:
        bad = len(cc.get("mismatches", []))
        n, sampled = cc.get("cells", 0), cc.get("sampled")
        of = f" of the {sampled} sampled" if sampled is not None and n != sampled else ""
        return (
            f"cross-check through processes: {n}{of} cells "
            f"({cc['fraction']:g} of the sweep, at least one per controller × trajectory), "
            f"{largest}, {bad} mismatches"
        )
    return f"in-process check: {largest}"


def _mismatch_lines(meta: dict[str, Any]) -> list[str]:
    bad = (meta.get("cross_check") or {}).get("mismatches") or []
    if not bad:
        return []
    return [
        "## Cross-check mismatches",
        "",
        *(f"- run {b['run']} ({b['robot']}, launch {b['launch']}): {b['why']}" for b in bad),
        "",
    ]


def host_info() -> dict[str, Any]:
    """Where the sweep ran (for ``sweep.json``)."""
    return {
        "cpu_count": os.cpu_count(),
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "zentrack_version": __version__,
    }


def sweep_meta(
    sw: SweepDef,
    rows: list[dict[str, Any]],
    *,
    launches: int,
    launch_stats: list[Any],
    jobs: int,
    wall_s: float,
    started: str,
    interrupted: bool,
    argv: list[str] | None,
    host: dict[str, Any],
) -> dict[str, Any]:
    """``sweep.json``: the run (command, timing, host), the status counts, the in-process
    check, the definition as typed, and every launch's outcome (dataclasses, as dicts)."""
    devs = [
        r["inproc_dev"]
        for r in rows
        if isinstance(r.get("inproc_dev"), float) and not math.isnan(r["inproc_dev"])
    ]
    return {
        "name": sw.name,
        "description": sw.description,
        "command": argv,
        "started": started,
        "wall_s": wall_s,
        "jobs": jobs,
        "cpu_count": host["cpu_count"],
        "host": host["host"],
        "platform": host["platform"],
        "python": host["python"],
        "zentrack_version": host["zentrack_version"],
        "runs": len(rows),
        "launches": launches,
        "interrupted": interrupted,
        "status": status_counts(rows),
        "inproc_dev_max": max(devs) if devs else None,
        "inproc_checked": len(devs),
        "definition": {
            "duration": sw.duration,
            "T": sw.T,
            "seeds": list(sw.seeds),
            "robots_per_launch": sw.robots_per_launch,
            "lockstep_timeout": sw.lockstep_timeout,
            "status": dataclasses.asdict(sw.status),
            "controllers": [dataclasses.asdict(c) for c in sw.controllers],
            "trajectories": [dataclasses.asdict(v) for v in sw.trajectories],
            "plants": [dataclasses.asdict(v) for v in sw.plants],
            "offsets": [dataclasses.asdict(v) for v in sw.offsets],
            "defaults": sw.defaults,
            "scenario": sw.scenario,
        },
        "launch_stats": [s if isinstance(s, dict) else dataclasses.asdict(s) for s in launch_stats],
    }


def write_outputs(
    sw: SweepDef, rows: list[dict[str, Any]], out: Path, meta: dict[str, Any]
) -> None:
    write_csv(rows, out / "results.csv")
    (out / "results.json").write_text(json.dumps(jsonable(rows), indent=1) + "\n")
    (out / "results.md").write_text(render_md(sw, rows, meta))
    (out / "sweep.json").write_text(json.dumps(jsonable(meta), indent=2) + "\n")


#: the metric of the sweep's figure (``results_<metric>.png``, ``.svg``)
FIGURE_METRIC = "iae"


def write_figures(sw: SweepDef, rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """``results_iae.png`` and ``.svg`` beside the tables: the IAE over the grid, a heatmap per
    trajectory (controllers × plants and offsets, the mean over seeds), the cross-checked cells
    outlined, the diverged/failed/not-run ones grey and named (analysis/plots.py)."""
    return save(plot_sweep(rows, FIGURE_METRIC, sw.name), out / f"results_{FIGURE_METRIC}")


def load_results(folder: str | Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The rows and the meta of a finished sweep folder (``None`` numbers become NaN)."""
    folder = Path(folder)
    rows = json.loads((folder / "results.json").read_text())
    meta = json.loads((folder / "sweep.json").read_text())
    for r in rows:
        for k in (*METRICS, *EXTRA_COLUMNS):
            if k in r and r[k] is None and k not in TEXT_COLUMNS:
                r[k] = math.nan
    return rows, meta


def summary_text(res: SweepResult) -> str:
    m = res.meta
    counts = m["status"]
    stats = m["launch_stats"]
    walls = [s["wall_s"] for s in stats if s.get("wall_s")]
    ticks = [s["ticks_s"] for s in stats if s.get("ticks_s")]
    lines = [
        f"zentrack sweep {m['name']}: {m['runs']} runs {_how(m)}: {m['wall_s']:.1f} s wall"
        + (" (INTERRUPTED)" if res.interrupted else ""),
        "  status: " + ", ".join(f"{k} {v}" for k, v in counts.items()),
        f"  {_cells_line(m)}",
    ]
    if walls:
        lines.append(
            f"  per launch: {sum(walls) / len(walls):.1f} s wall on average "
            f"(of which ticking {sum(ticks) / max(1, len(ticks)):.1f} s; the rest is process "
            f"start-up and shutdown)"
        )
    if m.get("inproc_dev_max") is not None or (m.get("cross_check") or {}).get("fraction"):
        lines.append(f"  {_check_line(m)}")
    for b in (m.get("cross_check") or {}).get("mismatches", [])[:SUMMARY_BAD_ROWS]:
        lines.append(f"  MISMATCH run {b['run']} ({b['robot']}): {b['why']}")
    bad = [r for r in res.rows if r["status"] in ("diverged", "failed")]
    for r in bad[:SUMMARY_BAD_ROWS]:
        lines.append(
            f"  {r['status']:9s} {r['controller']} / {r['trajectory']} / {r['offset']} / "
            f"{r['plant']} / seed {r['seed']}: {r['note']}"
        )
    if len(bad) > SUMMARY_BAD_ROWS:
        lines.append(f"  … {len(bad) - SUMMARY_BAD_ROWS} more diverged/failed rows in results.md")
    lines.append(f"  table: {res.out / 'results.csv'} (.json, .md)")
    if (res.out / "launches").exists():
        lines.append(f"  logs:  {res.out / 'launches'}/<launch>/run.mcap")
    if (res.out / "cells").exists():
        lines.append(f"  logs:  {res.out / 'cells'}/<launch>/<robot>.mcap (in process)")
    return "\n".join(lines)


__all__ = [
    "MD_COLUMNS",
    "SweepResult",
    "host_info",
    "load_results",
    "md_table",
    "render_md",
    "status_by_controller",
    "status_counts",
    "summary_text",
    "sweep_meta",
    "write_csv",
    "write_figures",
    "write_outputs",
]
