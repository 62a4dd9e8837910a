"""A launch's log → one row per grid point: its metrics (``zentrack.analysis``, the same code
as ``zentrack analyze``), the in-process check (``inproc_dev``) and its status.

The status rules are :func:`classify` (an analysed row and the thresholds) and the harness
checks of :func:`harness_problems`; :func:`analyze_launch` reads the log and applies them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from zentrack.analysis.log import read_log
from zentrack.analysis.metrics import METRIC_NAMES
from zentrack.analysis.report import run_rows
from zentrack.config.scenario import load_scenario
from zentrack.deploy.experiments.simulate_cmd import result_metrics, simulate_scenario
from zentrack.deploy.experiments.sweep.grid import Case, Launch
from zentrack.deploy.experiments.sweep.spec import SweepDef, Thresholds

if TYPE_CHECKING:
    from zentrack.deploy.experiments.sweep.launches import LaunchOutcome

STATUSES = ("ok", "unconverged", "diverged", "failed")
#: the status of a grid point that never ran (the sweep was interrupted first): not a verdict
#: on the cell, never a failure or a cross-check mismatch
NOT_RUN = "not run"
#: the metric columns of every row: the names of ``zentrack analyze --json`` (one registry)
METRICS = METRIC_NAMES
ID_COLUMNS = (
    "run",
    "controller",
    "law",
    "params",
    "trajectory",
    "offset",
    "plant",
    "seed",
    "status",
    "note",
)
EXTRA_COLUMNS = (
    "rho0",
    "settle_5cm",
    "kx_min",
    "kx_max",
    "ky_min",
    "ky_max",
    "saturated",
    "timeouts",
    "late",
    "lost",
    "rejected",
    "inproc_dev",
    "counters",
    "launch",
    "robot",
    "log",
)
COLUMNS = (*ID_COLUMNS, *METRICS, *EXTRA_COLUMNS)
#: the columns that hold text (left-aligned in tables, never NaN)
TEXT_COLUMNS = frozenset({*ID_COLUMNS, "counters", "launch", "robot", "log"} - {"run", "seed"})
#: an in-process metric further than this from the processes' is noted on the row
INPROC_TOLERANCE = 1e-6


def relative(p: Path, base: Path) -> str:
    """``p`` relative to the sweep folder (as given when it is outside)."""
    try:
        return str(p.resolve().relative_to(base.resolve()))
    except ValueError:
        return str(p)


def failed_row(c: Case, note: str, run_dir: Path, out: Path) -> dict[str, Any]:
    row: dict[str, Any] = {**c.ident(), "status": "failed", "note": note}
    for k in (*METRICS, *EXTRA_COLUMNS):
        row[k] = math.nan
    row.update(
        counters="",
        launch=c.launch,
        robot=c.robot,
        log=relative(run_dir / "run.mcap", out),
        inproc_dev=math.nan,
    )
    return row


def not_run_row(c: Case, note: str) -> dict[str, Any]:
    """The row of a grid point that never ran (status :data:`NOT_RUN`, no log)."""
    return {**failed_row(c, note, Path(), Path()), "status": NOT_RUN, "log": ""}


def classify(row: dict[str, Any], th: Thresholds) -> tuple[str, str]:
    """(status, reason) of an analysed row (see the package doc)."""
    vals = [row.get(k) for k in ("iae", "max", "final", "rms", "kx", "ky")]
    if any(not isinstance(v, int | float) or not math.isfinite(v) for v in vals):
        return "diverged", "non-finite error or gain"
    if row["max"] > th.diverged_max:
        return "diverged", f"max ρ {row['max']:.3g} m > {th.diverged_max:g} m"
    rho0 = row.get("rho0", math.nan)
    if isinstance(rho0, float) and math.isfinite(rho0) and row["final"] > rho0:
        return "diverged", f"final ρ {row['final']:.3g} m > ρ(0) {rho0:.3g} m"
    if row["final"] > th.unconverged_final:
        return "unconverged", f"final ρ {row['final']:.3g} m > {th.unconverged_final:g} m"
    return "ok", ""


def launch_problems(oc: LaunchOutcome, robots: set[str]) -> list[str]:
    """What went wrong with a launch as a whole (not pinned on one robot's component)."""
    glob = [f for f in oc.failures if f.split("/", 1)[0] not in robots]
    if oc.rc not in (0, None) and (oc.rc >= 128 or not oc.failures):
        # interrupted, or a failure the launcher did not pin on a component: trust no row
        glob.append(f"launch exit {oc.rc}" + (" (interrupted)" if oc.rc >= 128 else ""))
    return glob


def harness_problems(
    row: dict[str, Any], robot_failures: list[str], n_got: int, n_expected: int
) -> list[str]:
    """Why the harness did not produce a trustworthy run of one robot (empty: it did)."""
    return [
        *robot_failures,
        *([f"run cut short ({n_got} of {n_expected} ticks)"] if n_got < n_expected else []),
        *([f"{row['timeouts']} lockstep timeouts"] if row["timeouts"] else []),
        *([f"{row['lost']} messages missing from the log"] if row["lost"] else []),
    ]


def judge(
    row: dict[str, Any], problems: list[str], th: Thresholds, retried: list[dict[str, Any]]
) -> dict[str, Any]:
    """``row`` with its status and note: failed on any harness problem, else :func:`classify`;
    the note also tells an in-process difference and a retried launch."""
    if problems:
        status, note = "failed", "; ".join(problems)
    else:
        status, note = classify(row, th)
    notes = [note] if note else []
    dev = row.get("inproc_dev")
    if isinstance(dev, float) and dev > INPROC_TOLERANCE:
        notes.append(f"differs from the in-process run by {dev:.3g}")
    if retried:
        why = "; ".join(
            f"exit {a['rc']}" + (f": {', '.join(a['failures'])}" if a["failures"] else "")
            for a in retried
        )
        notes.append(f"launch retried ({why}; see {retried[0]['folder']})")
    return {**row, "status": status, "note": "; ".join(notes)}


def _last_finite(a: Any) -> float:
    import numpy as np

    a = np.asarray(a, dtype=float)
    ok = np.nonzero(np.isfinite(a))[0]
    return float(a[ok[-1]]) if len(ok) else math.nan


def measured_row(c: Case, ar: dict[str, Any], res: Any, log: str) -> dict[str, Any]:
    """The grid point's row from its analysis row ``ar`` and arrays ``res`` (a SimResult)."""
    import numpy as np

    rho = np.hypot(res.ref["x"] - res.h["x"], res.ref["y"] - res.h["y"])
    fin = np.nonzero(np.isfinite(rho))[0]
    row: dict[str, Any] = {**c.ident()}
    for k in METRICS:
        row[k] = ar.get(k, math.nan)
    ctl = c.controller.name
    gains: dict[str, float] = {}
    for g in ("kx", "ky"):
        a = res.cmd.get(ctl, {}).get(g, np.array([math.nan]))
        any_ok = bool(np.isfinite(a).any())
        gains[f"{g}_min"] = float(np.nanmin(a)) if any_ok else math.nan
        gains[f"{g}_max"] = float(np.nanmax(a)) if any_ok else math.nan
    counters = {
        k: _last_finite(v)
        for k, v in sorted(res.extra.get(ctl, {}).items())
        if k.startswith("guard_") or k in ("frozen", "projected")
    }
    row.update(
        rho0=float(rho[fin[0]]) if len(fin) else math.nan,
        settle_5cm=ar.get("settle_5cm", math.nan),
        **gains,
        saturated=ar.get("saturated", 0),
        timeouts=ar.get("timeouts", 0),
        late=ar.get("late", 0),
        lost=ar.get("seq_gaps", 0),
        rejected=ar.get("rejected", 0),
        counters=";".join(f"{k}={int(v) if math.isfinite(v) else v}" for k, v in counters.items()),
        launch=c.launch,
        robot=c.robot,
        log=log,
    )
    return row


def analyze_launch(
    sw: SweepDef,
    lc: Launch,
    run_dir: Path,
    oc: LaunchOutcome,
    out: Path,
    verify: bool,
    scenario_file: Path | None = None,
) -> list[dict[str, Any]]:
    """One row per grid point of a launch, from its log (and the in-process check)."""
    import numpy as np


    mcap = run_dir / "run.mcap"
    glob = launch_problems(oc, {c.robot for c in lc.cases})
    n_expected = round(sw.duration / sw.T) + 1
    if not mcap.exists():
        why = "; ".join(oc.failures) or f"launch exit {oc.rc}"
        return [failed_row(c, f"no log ({why})", run_dir, out) for c in lc.cases]
    try:
        arows, results = run_rows(read_log(mcap))
    except Exception as e:
        return [
            failed_row(c, f"log unreadable: {type(e).__name__}: {e}", run_dir, out)
            for c in lc.cases
        ]
    by_robot = {r["robot"]: (r, res) for r, res in zip(arows, results, strict=True)}
    inproc = inprocess_metrics(scenario_file) if verify and scenario_file is not None else {}
    rows = []
    for c in lc.cases:
        if c.robot not in by_robot:
            rows.append(failed_row(c, "robot has no data in the log", run_dir, out))
            continue
        ar, res = by_robot[c.robot]
        row = measured_row(c, ar, res, relative(mcap, out))
        ip = inproc.get(c.robot)
        row["inproc_dev"] = math.nan if ip is None else max_deviation(row, ip)
        n_got = int(np.count_nonzero(np.isfinite(res.t)))
        mine = [f for f in oc.failures if f.startswith(f"{c.robot}/")]
        problems = [*glob, *harness_problems(row, mine, n_got, n_expected)]
        rows.append(judge(row, problems, sw.status, oc.retried))
    return rows


def inprocess_metrics(scenario_file: Path) -> dict[str, dict[str, Any]]:
    """The scenario run once more in process (``control.simulate``, no Zenoh): metrics by
    robot (none when it cannot run: the column stays NaN)."""
    try:
        sc = load_scenario(scenario_file)
        return {m["robot"]: m for m in (result_metrics(r) for r in simulate_scenario(sc))}
    except Exception:
        return {}


def max_deviation(row: dict[str, Any], ip: dict[str, Any], keys: Iterable[str] = METRICS) -> float:
    """The largest absolute difference of ``keys`` (default: every metric) between two rows
    (inf: a number in exactly one of them — the other has None or no value — or finite in
    one and not the other; a key that is a number in neither is skipped)."""
    dev = 0.0
    for k in keys:
        a, b = row.get(k), ip.get(k)
        na, nb = isinstance(a, int | float), isinstance(b, int | float)
        if na != nb:
            return math.inf
        if not isinstance(a, int | float) or not isinstance(b, int | float):
            continue  # a number in neither
        fa, fb = math.isfinite(a), math.isfinite(b)
        if fa != fb:
            return math.inf
        if fa:
            dev = max(dev, abs(float(a) - float(b)))
    return dev


__all__ = [
    "COLUMNS",
    "EXTRA_COLUMNS",
    "ID_COLUMNS",
    "METRICS",
    "NOT_RUN",
    "STATUSES",
    "TEXT_COLUMNS",
    "analyze_launch",
    "classify",
    "failed_row",
    "harness_problems",
    "inprocess_metrics",
    "judge",
    "launch_problems",
    "max_deviation",
    "measured_row",
    "not_run_row",
    "relative",
]
