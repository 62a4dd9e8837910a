"""The paper's figures from a run, every robot/controller overlaid (Agg backend, PNG).

Per trajectory shape, like Osmankovic & Velagic (2013) Figs. 2–13:

- ``<shape>_paths.png``: paths of the point h against the reference (Figs. 2, 6, 10);
- ``<shape>_errors.png``: x̃ = xd − x and ỹ = yd − y of h over time (Figs. 3, 7, 11);
- ``<shape>_velocities.png``: applied v and ω over time (Figs. 4, 8, 12), with a dot at every
  tick where an acceleration limit changed the command;
- ``<shape>_gains.png``: kx and ky of the selected controller over time (Figs. 5, 9, 13);
- ``<shape>_accel.png`` (only when a robot has acceleration limits): the applied command's
  change per tick, Δv/T and Δω/T, against the limits' band.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

SHAPE_TITLES = {
    "circle": "circular trajectory",
    "lemniscate": "lemniscate trajectory",
    "lissajous": "Lissajous trajectory",
}
#: one colour per curve, colour-blind safe (Okabe–Ito), then matplotlib's cycle
COLORS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442")
STYLES = ("-", "--", "-.", ":")
DPI = 120
#: a time series is drawn through at most ~4 points per bucket (first, last, min, max):
#: 1000 buckets are more than the pixel columns of a figure's axes (7 in at DPI 120), so
#: the drawn line covers the same pixels as through every sample
BUCKETS = 1000


def _label(res: Any, label: str | None) -> str:
    from zentrack.analysis.metrics import controller_label

    if label:
        return label
    ctl = controller_label(list(res.selected))
    return ctl if ctl == res.robot else f"{res.robot}: {ctl}"


def selected_series(res: Any, name: str) -> np.ndarray:
    """A per-controller series (``kx`` …) of the controller selected at each tick."""
    n = len(res.t)
    out = np.full(n, np.nan)
    sel = np.asarray(res.selected, dtype=object)
    if len(sel) != n:  # a log with ticks that have no Applied: use the last selected
        sel = np.full(n, res.selected[-1], dtype=object)
    for c, row in res.cmd.items():
        mask = sel == c
        out[mask] = row[name][mask]
    return out


def switch_times(res: Any) -> list[tuple[float, str]]:
    """(time, controller) of every change of the selected controller."""
    sel = list(res.selected)
    if len(sel) != len(res.t):
        return []
    return [(float(res.t[k]), sel[k]) for k in range(1, len(sel)) if sel[k] != sel[k - 1]]


def decimate(t: np.ndarray, y: np.ndarray, buckets: int = BUCKETS) -> tuple[np.ndarray, np.ndarray]:
    """The samples of a time series worth drawing: per bucket of consecutive samples its
    first and last, its minimum and maximum, and its first NaN (a gap stays a gap), in time
    order.  A series of at most ``5 * buckets`` samples is returned as it is."""
    y = np.asarray(y, dtype=float)
    t = np.asarray(t, dtype=float)
    n = len(y)
    if n <= 5 * buckets:
        return t, y
    m = -(-n // buckets)
    rows = -(-n // m)
    pad = np.full(rows * m, np.nan)
    pad[:n] = y
    grid = pad.reshape(rows, m)
    nan = np.isnan(grid)
    gap = nan.copy()
    gap.reshape(-1)[n:] = False  # the padding is not a gap
    base = np.arange(rows) * m
    keep = [
        base,
        np.minimum(base + m - 1, n - 1),
        base + np.where(nan, np.inf, grid).argmin(axis=1),
        base + np.where(nan, -np.inf, grid).argmax(axis=1),
        (base + gap.argmax(axis=1))[gap.any(axis=1)],
    ]
    idx = np.unique(np.minimum(np.concatenate(keep), n - 1))
    return t[idx], y[idx]


def _new(rows: int, width: float = 7.0, height: float = 2.6) -> tuple[Figure, list[Any]]:
    fig = Figure(figsize=(width, height * rows), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(rows, 1, i + 1) for i in range(rows)]
    for ax in axes:
        ax.grid(True, alpha=0.35)
    return fig, axes


def _style(i: int) -> dict[str, Any]:
    return {
        "color": COLORS[i % len(COLORS)],
        "linestyle": STYLES[(i // len(COLORS)) % 4],
        "linewidth": 1.4,
    }


def plot_paths(results: list[Any], labels: list[str], title: str) -> Figure:
    fig, (ax,) = _new(1, width=6.4, height=6.0)
    ref = results[0].ref
    ax.plot(
        ref["x"], ref["y"], color="black", linestyle=(0, (4, 3)), linewidth=1.2, label="reference"
    )
    for i, (res, lab) in enumerate(zip(results, labels, strict=True)):
        st = _style(i)
        ax.plot(res.h["x"], res.h["y"], label=lab, **st)
        ok = np.nonzero(np.isfinite(res.h["x"]))[0]
        if len(ok):
            j, e = ok[0], ok[-1]
            ax.plot(res.h["x"][j], res.h["y"][j], marker="o", color=st["color"], markersize=5)
            ax.plot(res.h["x"][e], res.h["y"][e], marker="x", color=st["color"], markersize=7)
    ax.plot([], [], "o", color="grey", label="start (h)")
    ax.plot([], [], "x", color="grey", label="end")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"Trajectory tracking controller comparison for {title}")
    ax.legend(loc="best", fontsize="small")
    return fig


def plot_pair(
    results: list[Any],
    labels: list[str],
    series: list[tuple[str, Any]],
    ylabels: tuple[str, str],
    title: str,
    zero_line: bool = False,
) -> Figure:
    fig, axes = _new(2)
    for ax, get, ylabel in zip(axes, series, ylabels, strict=True):
        for i, (res, lab) in enumerate(zip(results, labels, strict=True)):
            ax.plot(*decimate(res.t, get[1](res)), label=lab, **_style(i))
        if zero_line:
            ax.axhline(0.0, color="black", linewidth=0.6)
        for i, res in enumerate(results):
            for ts, name in switch_times(res):
                ax.axvline(ts, color=COLORS[i % len(COLORS)], linestyle=":", linewidth=1.0)
                if ax is axes[0]:
                    ax.annotate(
                        f"→ {name}",
                        (ts, 1.0),
                        xycoords=("data", "axes fraction"),
                        xytext=(3, -12),
                        textcoords="offset points",
                        fontsize="x-small",
                        color=COLORS[i % len(COLORS)],
                    )
        ax.set_ylabel(ylabel)
        ax.set_xlim(min(float(r.t[0]) for r in results), max(float(r.t[-1]) for r in results))
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(title)
    axes[0].legend(loc="best", fontsize="small")
    return fig


def has_accel(res: Any) -> bool:
    """The run had acceleration limits (configured, or flagged in its Applied messages)."""
    flags = (res.applied.get(f) for f in ("sat_dv", "sat_dw"))
    return getattr(res, "accel", None) is not None or any(
        f is not None and bool(np.any(f)) for f in flags
    )


def mark_accel(fig: Figure, results: list[Any]) -> None:
    """On a velocities figure's v and ω axes: a dot at each tick where the acceleration limit
    changed that channel (``sat_dv``, ``sat_dw``)."""
    marked = False
    for ax, flag, key in zip(fig.axes, ("sat_dv", "sat_dw"), ("v", "w"), strict=False):
        for i, res in enumerate(results):
            m = res.applied.get(flag)
            if m is None or not np.any(m):
                continue
            m = np.asarray(m, dtype=bool)
            ax.plot(
                res.t[m],
                res.applied[key][m],
                linestyle="none",
                marker=".",
                markersize=3,
                color=COLORS[i % len(COLORS)],
            )
            marked = True
    if marked:
        fig.axes[0].plot([], [], ".", color="grey", label="acceleration-limited tick")
        fig.axes[0].legend(loc="best", fontsize="small")


def accel_series(res: Any, key: str) -> np.ndarray:
    """Δ/Δt of the applied command (``v`` or ``w``) at each tick, from rest before tick 0."""
    t = np.asarray(res.t, dtype=float)
    x = np.asarray(res.applied[key], dtype=float)
    if len(t) < 2:
        return np.full(len(t), np.nan)
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0]))
    return np.diff(x, prepend=0.0) / dt


def plot_accel(results: list[Any], labels: list[str], title: str) -> Figure:
    """Δv/T and Δω/T of the applied command, and the first configured robot's limits: its
    acceleration and deceleration values dashed (±), shaded up to the larger."""
    fig = plot_pair(
        results,
        labels,
        [("dv", lambda r: accel_series(r, "v")), ("dw", lambda r: accel_series(r, "w"))],
        ("Δv/T [m/s²]", "Δω/T [rad/s²]"),
        title,
        zero_line=True,
    )
    acc = next((r.accel for r in results if getattr(r, "accel", None) is not None), None)
    if acc is not None:
        for ax, up, down in zip(fig.axes, (acc.dv, acc.dw), acc.decel(), strict=True):
            ax.axhspan(-max(up, down), max(up, down), color="grey", alpha=0.12, linewidth=0)
            for y in {up, down}:
                ax.axhline(y, color="black", linestyle="--", linewidth=0.8)
                ax.axhline(-y, color="black", linestyle="--", linewidth=0.8)
        fig.axes[0].plot([], [], "--", color="black", label="acceleration limits")
        fig.axes[0].legend(loc="best", fontsize="small")
    return fig


def write_figures(
    results: list[Any], out_dir: str | Path, labels: list[str] | None = None
) -> list[Path]:
    """Write the four figures per trajectory shape; returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    labels = labels or [_label(r, None) for r in results]
    groups: dict[str, list[int]] = {}
    for i, r in enumerate(results):
        groups.setdefault(r.trajectory or "trajectory", []).append(i)
    written: list[Path] = []
    for shape, idx in groups.items():
        rs = [results[i] for i in idx]
        ls = [labels[i] for i in idx]
        title = SHAPE_TITLES.get(shape, f"{shape} trajectory")
        figs = {
            "paths": plot_paths(rs, ls, title),
            "errors": plot_pair(
                rs,
                ls,
                [("ex", lambda r: r.ref["x"] - r.h["x"]), ("ey", lambda r: r.ref["y"] - r.h["y"])],
                ("x error x̃ [m]", "y error ỹ [m]"),
                f"Positional errors for the considered controllers, {title}",
                zero_line=True,
            ),
            "velocities": plot_pair(
                rs,
                ls,
                [("v", lambda r: r.applied["v"]), ("w", lambda r: r.applied["w"])],
                ("v [m/s]", "ω [rad/s]"),
                f"Linear and angular velocities (applied), {title}",
            ),
            "gains": plot_pair(
                rs,
                ls,
                [
                    ("kx", lambda r: selected_series(r, "kx")),
                    ("ky", lambda r: selected_series(r, "ky")),
                ],
                ("kx [1/s]", "ky [1/s]"),
                f"Controller gains, {title}",
            ),
        }
        if any(has_accel(r) for r in rs):
            mark_accel(figs["velocities"], rs)
            figs["accel"] = plot_accel(rs, ls, f"Change per tick of the applied command, {title}")
        for kind, fig in figs.items():
            p = out / f"{shape}_{kind}.png"
            fig.savefig(p)
            written.append(p)
    return written
