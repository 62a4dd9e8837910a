"""Tracking metrics, defined once so that every tool agrees (spec §2, "Metrics").

ρ = ‖hd − h‖ at each controller sample; IAE = ∫ρ dt, ISE = ∫ρ² dt, ITAE = ∫tρ dt by the
trapezoid rule over the samples from t = 0 to the end; RMS over the samples; total variation of
v (ω) = Σ|Δ| of the applied command; a saturation count is the number of samples where the
limit changed the command.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from zentrack.analysis.table import cell, left_of, text
from zentrack.control.limits import SAT_FLAGS


class Metric(NamedTuple):
    """One tracking metric of a run's row: its name (the JSON key and the table column), its
    title in prose and headings, its unit, its definition (figure labels), and whether the
    short tables (the demo's, a sweep's summary) show it."""

    name: str
    title: str
    unit: str
    formula: str = ""
    short: bool = True


#: the metric registry: every tracking metric of ``zentrack simulate --json`` and ``zentrack
#: analyze --json``, in their column order; the names, titles, units and column lists below
#: are read from it
METRIC_REGISTRY = (
    Metric("iae", "IAE", "m·s", "∫ρ dt"),
    Metric("ise", "ISE", "m²·s", "∫ρ² dt", short=False),
    Metric("itae", "ITAE", "m·s²", "∫tρ dt", short=False),
    Metric("rms", "RMS ρ", "m"),
    Metric("max", "max ρ", "m"),
    Metric("final", "final ρ", "m"),
    Metric("tv_v", "TV of v", "m/s"),
    Metric("tv_w", "TV of ω", "rad/s"),
    Metric("sat_v", "v saturated", "ticks"),
    Metric("sat_w", "ω saturated", "ticks"),
    Metric("kx", "final kx", "1/s"),
    Metric("ky", "final ky", "1/s"),
)
#: the metric names shared by ``zentrack simulate --json`` and ``zentrack analyze --json``
METRIC_NAMES = tuple(m.name for m in METRIC_REGISTRY)
#: what each metric of METRIC_NAMES is called in prose and table headings, and its unit
METRIC_TITLES = {m.name: m.title for m in METRIC_REGISTRY}
METRIC_UNITS = {m.name: m.unit for m in METRIC_REGISTRY}
#: the metrics of the short tables (the demo's, a sweep's summary): all but ISE and ITAE
SHORT_METRIC_NAMES = tuple(m.name for m in METRIC_REGISTRY if m.short)
#: a metrics row's identity, before its metrics
ID_COLUMNS = ("robot", "controller", "trajectory")
#: the table of ``zentrack simulate`` and ``zentrack analyze``
TABLE_COLUMNS = (*ID_COLUMNS, *METRIC_NAMES)


def metric_heading(name: str) -> str:
    """``IAE [m·s]``: a metric's title with its unit."""
    return f"{METRIC_TITLES[name]} [{METRIC_UNITS[name]}]"


def metric_label(name: str) -> str:
    """A figure's name for a metric: ``IAE = ∫ρ dt [m·s]`` (its heading where it has no
    formula; a name the registry does not hold, as it is)."""
    m = next((m for m in METRIC_REGISTRY if m.name == name), None)
    if m is None:
        return name
    return f"{m.title} = {m.formula} [{m.unit}]" if m.formula else metric_heading(name)


def trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    if len(t) < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def settling_time(t: np.ndarray, rho: np.ndarray, band: float = 0.05) -> float:
    """First time after which ρ stays below ``band`` until the end (nan if never)."""
    above = np.nonzero(rho >= band)[0]
    if len(above) == 0:
        return float(t[0]) if len(t) else float("nan")
    last = above[-1]
    return float(t[last + 1]) if last + 1 < len(t) else float("nan")


def tracking_metrics(
    t: np.ndarray,
    ex: np.ndarray,
    ey: np.ndarray,
    v: np.ndarray,
    w: np.ndarray,
    sat_v: np.ndarray,
    sat_w: np.ndarray,
    kx: np.ndarray,
    ky: np.ndarray,
) -> dict[str, Any]:
    """The metrics of one robot/controller run; ``t`` starts at the run's t = 0."""
    t = np.asarray(t, dtype=float)
    ex = np.asarray(ex, dtype=float)
    ey = np.asarray(ey, dtype=float)
    # samples without a pose (drop-outs) have no error: metrics run over the samples that exist
    ok = np.isfinite(ex) & np.isfinite(ey)
    if not ok.all():
        t, ex, ey = t[ok], ex[ok], ey[ok]
        kx, ky = np.asarray(kx)[ok], np.asarray(ky)[ok]
    rho = np.hypot(ex, ey)
    v = np.asarray(v, dtype=float)
    w = np.asarray(w, dtype=float)
    return {
        "iae": trapezoid(rho, t),
        "ise": trapezoid(rho * rho, t),
        "itae": trapezoid(t * rho, t),
        "rms": float(np.sqrt(np.mean(rho * rho))) if len(rho) else float("nan"),
        "max": float(np.max(rho)) if len(rho) else float("nan"),
        "final": float(rho[-1]) if len(rho) else float("nan"),
        "tv_v": float(np.sum(np.abs(np.diff(v)))),
        "tv_w": float(np.sum(np.abs(np.diff(w)))),
        "sat_v": int(np.count_nonzero(sat_v)),
        "sat_w": int(np.count_nonzero(sat_w)),
        "kx": float(kx[-1]) if len(kx) else float("nan"),
        "ky": float(ky[-1]) if len(ky) else float("nan"),
    }


def format_table(
    rows: list[dict[str, Any]], columns: Sequence[str], heads: Mapping[str, str] | None = None
) -> str:
    """A plain-text table (numbers with 4 significant digits, an empty value as –); a column
    is headed by its name, or by ``heads[name]`` (the gains: ``style.gain_heads``)."""
    head = [(heads or {}).get(c, c) for c in columns]
    return text(head, [[cell(r.get(c, "")) for c in columns] for r in rows], left_of(3))


# ---------------------------------------------------------------------------------------------
# rows of a run (one per robot), shared by ``zentrack simulate`` and ``zentrack analyze``
# ---------------------------------------------------------------------------------------------

#: the extra columns of ``zentrack analyze`` (beyond METRIC_NAMES)
EXTRA_METRIC_NAMES = (
    *(f"{m}_{ax}" for ax in ("x", "y") for m in ("iae", "ise", "itae", "rms", "max", "final")),
    "settle_5cm",
    "effort_v",
    "effort_w",
    "saturated",
    "sat_dv",
    "sat_dw",
    "deadman",
    "timeouts",
    "late",
    "switches",
)


#: the counts ``zentrack analyze`` adds per robot from the log itself (not from the run's
#: arrays): ``seq_gaps`` = messages missing by seq on the robot's channels (a publisher's
#: number skipped: lost on the way, never published — a pose drop-out —, or dropped by the
#: logger), ``logger_dropped`` = samples of the robot's keys the logger received and did not
#: write (its queue full or its writer failed; the logger's ``dropped_per_key``; NaN when the
#: log holds no logger record), ``rejected`` = samples that failed strict decoding,
#: ``messages`` = messages of the robot in the log
LOG_COUNT_NAMES = ("seq_gaps", "logger_dropped", "rejected", "messages")


def controller_label(selected: list[str]) -> str:
    """The controller column: the selected controller, or 'a>b>c' when it was switched."""
    seq: list[str] = []
    for s in selected:
        if not seq or seq[-1] != s:
            seq.append(s)
    return ">".join(seq)


def _finite(*arrays: np.ndarray) -> np.ndarray:
    ok = np.ones(len(arrays[0]), dtype=bool)
    for a in arrays:
        ok &= np.isfinite(a)
    return ok


def result_row(res: Any) -> dict[str, Any]:
    """The metrics row of one robot's :class:`~zentrack.control.simulate.SimResult` — from an
    in-process run or rebuilt from a log (``analysis.align.to_result``): ρ from the reference
    and the point h, TV and saturation counts from the applied command, the final gains of the
    last selected controller.  Same names and values as ``zentrack simulate --json``."""
    last = res.selected[-1]
    ex = res.ref["x"] - res.h["x"]
    ey = res.ref["y"] - res.h["y"]
    v, w = res.applied["v"], res.applied["w"]
    ok = _finite(v, w)  # ticks of a log without an Applied message have no command
    # a controller selected but never heard from (e.g. starved of references) has no gains
    gains = res.cmd.get(last) or {
        "kx": np.full(len(res.t), np.nan),
        "ky": np.full(len(res.t), np.nan),
    }
    m = tracking_metrics(
        res.t,
        ex,
        ey,
        v[ok],
        w[ok],
        res.applied["sat_v"],
        res.applied["sat_w"],
        gains["kx"],
        gains["ky"],
    )
    return {
        "robot": res.robot,
        "controller": controller_label(res.selected),
        "trajectory": res.trajectory,
        **m,
    }


def axis_metrics(t: np.ndarray, e: np.ndarray, suffix: str) -> dict[str, float]:
    """IAE, ISE, ITAE, RMS, max, final of |e| (one error component)."""
    ok = np.isfinite(e)
    t, a = np.asarray(t, dtype=float)[ok], np.abs(e[ok])
    n = len(a)
    return {
        f"iae_{suffix}": trapezoid(a, t),
        f"ise_{suffix}": trapezoid(a * a, t),
        f"itae_{suffix}": trapezoid(t * a, t),
        f"rms_{suffix}": float(np.sqrt(np.mean(a * a))) if n else float("nan"),
        f"max_{suffix}": float(np.max(a)) if n else float("nan"),
        f"final_{suffix}": float(a[-1]) if n else float("nan"),
    }


def extra_metrics(res: Any) -> dict[str, Any]:
    """The EXTRA_METRIC_NAMES of one robot's run: per-axis errors, settling time to 5 cm,
    control effort ∫v² dt and ∫ω² dt (applied), saturated ticks (any limit), ticks where the
    acceleration limit changed v (ω) (``sat_dv``, ``sat_dw``: 0 without acceleration limits),
    deadman and lockstep-timeout ticks, controller switches.  ``late`` (answers missing or after the robot decided) is only
    known from a log; in process it is the timeout count."""
    ex = res.ref["x"] - res.h["x"]
    ey = res.ref["y"] - res.h["y"]
    t = np.asarray(res.t, dtype=float)
    ok = _finite(ex, ey)
    rho = np.hypot(ex[ok], ey[ok])
    v, w = res.applied["v"], res.applied["w"]
    okc = _finite(v, w)
    source = np.asarray(res.source, dtype=object)
    selected = list(res.selected)
    timeouts = int(np.count_nonzero(source == "timeout"))
    no = np.zeros(len(t), dtype=bool)
    sat = {f: np.asarray(res.applied.get(f, no), dtype=bool) for f in SAT_FLAGS}
    return {
        **axis_metrics(t, ex, "x"),
        **axis_metrics(t, ey, "y"),
        "settle_5cm": settling_time(t[ok], rho, 0.05),
        "effort_v": trapezoid(v[okc] ** 2, t[okc]),
        "effort_w": trapezoid(w[okc] ** 2, t[okc]),
        "saturated": int(np.count_nonzero(np.logical_or.reduce(list(sat.values())))),
        "sat_dv": int(np.count_nonzero(sat["sat_dv"])),
        "sat_dw": int(np.count_nonzero(sat["sat_dw"])),
        "deadman": int(np.count_nonzero(source == "deadman")),
        "timeouts": timeouts,
        "late": int(getattr(res, "late", timeouts)),
        "switches": max(0, len(controller_label(selected).split(">")) - 1) if selected else 0,
    }
