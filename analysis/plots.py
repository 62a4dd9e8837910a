"""Figures of the commands that print tables: ``compare``, ``sweep``, ``tune``, ``identify``
and ``replay``.

Each ``plot_*`` function is pure: numbers in (arrays, rows, the command's JSON report), a
matplotlib :class:`~matplotlib.figure.Figure` out (Agg canvas, no pyplot, no global state);
:func:`save` writes it as PNG and SVG (text kept as text, so a reader — or a test — finds the
titles and legends in the SVG).  Matplotlib is imported by the functions, not by this module:
a command run with ``--no-figures`` never imports it.  Colours, controller labels and the
reference's style are :mod:`zentrack.analysis.style`'s, shared with the run reports.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from zentrack.analysis import style
from zentrack.analysis.metrics import metric_label

if TYPE_CHECKING:
    from matplotlib.figure import Figure

DPI = 120
#: the curves that are no law's (measured, model, command …): the style module's palette
PALETTE = tuple(style.LAW_COLORS.values()) + style.PLUGIN_COLORS
#: the reference path: drawn last, on top of the robots', black and dashed
REFERENCE = style.REFERENCE
#: a heatmap annotates its cells up to this many (beyond, the colour bar alone)
ANNOTATE_CELLS = 200


def color(i: int) -> str:
    """The i-th curve's colour."""
    return PALETTE[i % len(PALETTE)]


def new_figure(
    rows: int, cols: int = 1, width: float = 7.0, height: float = 2.6, **kw: Any
) -> tuple[Figure, np.ndarray]:
    """A figure of ``rows`` × ``cols`` axes (a 2-D array), each with a light grid."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * cols, height * rows), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.atleast_2d(fig.subplots(rows, cols, squeeze=False, **kw))
    for ax in axes.flat:
        ax.grid(True, alpha=0.35)
    return fig, axes


def save(fig: Figure, stem: str | Path) -> list[Path]:
    """``stem``.png and ``stem``.svg (the SVG's text as text, no timestamp); their paths."""
    from matplotlib import rc_context

    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    png, svg = stem.with_name(stem.name + ".png"), stem.with_name(stem.name + ".svg")
    fig.savefig(png)
    with rc_context({"svg.fonttype": "none", "svg.hashsalt": "zentrack"}):
        fig.savefig(svg, metadata={"Date": None})
    return [png, svg]


def _floats(xs: Any) -> np.ndarray:
    """A JSON list (``None`` for a non-finite number) as floats (NaN)."""
    return np.asarray([math.nan if x is None else x for x in xs], dtype=float)


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


# ---------------------------------------------------------------------------------------------
# compare
# ---------------------------------------------------------------------------------------------


def rho(res: Any) -> np.ndarray:
    """ρ = ‖hd − h‖ at every tick of a SimResult."""
    return np.asarray(np.hypot(res.ref["x"] - res.h["x"], res.ref["y"] - res.h["y"]), float)


def _robots(runs: Sequence[tuple[str, Mapping[str, Any]]]) -> list[str]:
    out: list[str] = []
    for _, results in runs:
        out += [r for r in results if r not in out]
    return out


Styles = Mapping[tuple[str, str], Mapping[str, Any]]


def plot_compare_rho(
    runs: Sequence[tuple[str, Mapping[str, Any]]],
    labels: Mapping[tuple[str, str], str],
    styles: Styles,
) -> Figure:
    """ρ(t) of every run overlaid, one axis per robot.  ``runs``: (run name, {robot:
    SimResult}); ``labels``, ``styles``: the legend text and line style of (run, robot)."""
    robots = _robots(runs)
    fig, axes = new_figure(len(robots), sharex=True)
    for ax, robot in zip(axes[:, 0], robots, strict=True):
        for name, results in runs:
            res = results.get(robot)
            if res is None:
                continue
            ax.plot(res.t, rho(res), label=labels[name, robot], **styles[name, robot])
        ax.set_ylabel("ρ [m]")
        ax.set_title(f"robot {robot}", fontsize="medium")
        ax.legend(loc="best", fontsize="small")
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle("Error norm ρ = ‖hd − h‖ of each run")
    return fig


def plot_compare_paths(
    runs: Sequence[tuple[str, Mapping[str, Any]]],
    labels: Mapping[tuple[str, str], str],
    styles: Styles,
) -> Figure:
    """The path of the point h of every run, one axis per robot (three a row), the reference
    drawn last, on top."""
    robots = _robots(runs)
    cols = min(3, len(robots))
    fig, axes = new_figure(-(-len(robots) // cols), cols, width=5.0, height=5.0)
    for ax in axes.flat[len(robots) :]:
        ax.set_visible(False)
    for ax, robot in zip(axes.flat, robots, strict=False):
        ref = None
        for name, results in runs:
            res = results.get(robot)
            if res is None:
                continue
            ref = res.ref if ref is None else ref
            st = styles[name, robot]
            ax.plot(res.h["x"], res.h["y"], label=labels[name, robot], **st)
            ok = np.nonzero(np.isfinite(res.h["x"]))[0]
            if len(ok):
                ax.plot(res.h["x"][ok[0]], res.h["y"][ok[0]], "o", color=st["color"], markersize=5)
        if ref is not None:  # last, on top
            ax.plot(ref["x"], ref["y"], **REFERENCE)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"robot {robot}", fontsize="medium")
        ax.legend(loc="best", fontsize="small")
    fig.suptitle("Paths of the point h (○ start) against the reference")
    return fig


# ---------------------------------------------------------------------------------------------
# sweep
# ---------------------------------------------------------------------------------------------

#: the colour of a cell without a value
NO_VALUE = "#d9d9d9"
#: statuses drawn as a grey cell named by its status, not by a colour of the metric
BAD_STATUSES = ("diverged", "failed", "not run")


def sweep_grid(rows: Sequence[Mapping[str, Any]], metric: str) -> dict[str, Any]:
    """A sweep's rows as heatmaps, pure numbers: one panel per trajectory, a row per
    controller, a column per plant × offset; a cell is the mean over its seeds of ``metric``
    (NaN when a seed is diverged, failed or not run: ``status`` names the worst, and how many
    of the seeds when not all: ``diverged 1/3``), ``checked``
    when one of its seeds was cross-checked (a finite ``inproc_dev``)."""

    def order(key: str) -> list[str]:
        seen: list[str] = []
        for r in rows:
            if str(r[key]) not in seen:
                seen.append(str(r[key]))
        return seen

    ctls, trajs, plants, offsets = (order(k) for k in ("controller", "trajectory", "plant", "offset"))
    cols = [(p, o) for p in plants for o in offsets]
    col_labels = [p if len(offsets) == 1 else f"{p}\n{o}" for p, o in cols]
    panels = []
    for traj in trajs:
        n_r, n_c = len(ctls), len(cols)
        value = np.full((n_r, n_c), math.nan)
        status = np.full((n_r, n_c), "", dtype=object)
        checked = np.zeros((n_r, n_c), dtype=bool)
        cells: dict[tuple[int, int], list[Mapping[str, Any]]] = {}
        for r in rows:
            if str(r["trajectory"]) != traj:
                continue
            i, j = ctls.index(str(r["controller"])), cols.index((str(r["plant"]), str(r["offset"])))
            cells.setdefault((i, j), []).append(r)
        for (i, j), rs in cells.items():
            bad = [str(r["status"]) for r in rs if r["status"] in BAD_STATUSES]
            checked[i, j] = any(_finite(r.get("inproc_dev")) for r in rs)
            if bad:
                worst = min(bad, key=BAD_STATUSES.index)
                n = bad.count(worst)
                status[i, j] = worst if n == len(rs) else f"{worst} {n}/{len(rs)}"
                continue
            vals = [float(r[metric]) for r in rs if _finite(r.get(metric))]
            value[i, j] = float(np.mean(vals)) if vals else math.nan
            status[i, j] = "" if vals else "no value"
        panels.append({"trajectory": traj, "value": value, "status": status, "checked": checked})
    return {"controllers": ctls, "columns": col_labels, "panels": panels}


def plot_sweep(rows: Sequence[Mapping[str, Any]], metric: str = "iae", name: str = "") -> Figure:
    """Small multiples of ``metric`` over a sweep's grid (:func:`sweep_grid`): a heatmap per
    trajectory on one colour scale (logarithmic over more than a decade), every cell
    annotated, the cross-checked cells outlined, the diverged/failed ones grey and named."""
    from matplotlib import patheffects
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.patches import Patch, Rectangle
    from matplotlib.ticker import LogLocator

    g = sweep_grid(rows, metric)
    n_r, n_c = len(g["controllers"]), len(g["columns"])
    allv = np.concatenate([p["value"].ravel() for p in g["panels"]])
    fin = allv[np.isfinite(allv)]
    norm: Any
    if len(fin) and fin.min() > 0 and fin.max() > 10 * fin.min():
        norm = LogNorm(fin.min(), fin.max())
    else:
        lo, hi = (float(fin.min()), float(fin.max())) if len(fin) else (0.0, 1.0)
        norm = Normalize(lo, hi if hi > lo else lo + 1.0)
    outline: list[Any] = [patheffects.withStroke(linewidth=4.0, foreground="white")]
    panels = g["panels"]
    wide = n_c > 4  # the panels one above the other, not side by side
    fig, axes = new_figure(
        len(panels) if wide else 1,
        1 if wide else len(panels),
        width=max(3.0, 0.9 * n_c + 2.4),
        height=max(2.4, 0.42 * n_r + 1.5),
    )
    im = None
    for ax, p in zip(axes.flat, panels, strict=True):
        ax.grid(False)
        ax.set_facecolor(NO_VALUE)
        im = ax.imshow(p["value"], cmap="viridis", norm=norm, aspect="auto")
        ax.set_xticks(range(n_c), g["columns"], fontsize="small", rotation=25 if wide else 0)
        ax.set_yticks(range(n_r), g["controllers"], fontsize="small")
        ax.set_title(f"trajectory {p['trajectory']}", fontsize="medium")
        if not wide or p is panels[-1]:
            ax.set_xlabel("plant" if all("\n" not in c for c in g["columns"]) else "plant / offset")
        for i in range(n_r):
            for j in range(n_c):
                v, st = p["value"][i, j], p["status"][i, j]
                if p["checked"][i, j]:
                    box = Rectangle(
                        (j - 0.42, i - 0.42), 0.84, 0.84, fill=False, edgecolor="black", linewidth=1.6
                    )
                    box.set_path_effects(outline)
                    ax.add_patch(box)
                if n_r * n_c > ANNOTATE_CELLS:
                    continue
                if st:
                    ax.text(
                        j, i, st.replace(" ", "\n"), ha="center", va="center", fontsize="x-small"
                    )
                elif math.isfinite(v):
                    ax.text(
                        j, i, f"{v:.3g}", ha="center", va="center", fontsize="x-small",
                        color="white" if norm(v) < 0.6 else "black",
                    )
    seeds = len({r.get("seed") for r in rows})
    if im is not None:
        bar = fig.colorbar(im, ax=list(axes.flat), shrink=0.9 if not wide else 0.6)
        bar.set_label(metric_label(metric))
        if isinstance(norm, LogNorm):
            bar.ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            bar.ax.yaxis.set_minor_formatter("")
        bar.ax.yaxis.set_major_formatter("{x:.3g}")
    handles = [
        Patch(facecolor="white", edgecolor="black", linewidth=1.6, label="cross-checked through the processes"),
        Patch(facecolor=NO_VALUE, label="diverged / failed / not run"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=2, fontsize="small")
    fig.suptitle(
        f"Sweep {name}: {metric_label(metric)} over the grid, mean over {seeds} seed(s)"
    )
    return fig


# ---------------------------------------------------------------------------------------------
# tune
# ---------------------------------------------------------------------------------------------


def plot_tune(rep: Mapping[str, Any]) -> Figure:
    """A tune's report (``tune.json``): the objective over the trials (and the best so far),
    then the objective over each searched parameter; failed (diverged) trials at the top, ×."""
    trials = list(rep["trials"])
    search = dict(rep["search"])
    best = rep["best"]
    n = np.array([t["number"] for t in trials], dtype=float)
    obj = _floats([t["objective"] for t in trials])
    ok = np.isfinite(obj)
    fig, axes = new_figure(1, 1 + len(search), width=4.2, height=3.6)
    row = axes[0]
    log_y = bool(ok.any() and np.all(obj[ok] > 0) and obj[ok].max() > 20 * obj[ok].min())
    top = float(obj[ok].max()) if ok.any() else 1.0
    agg = rep["objective"]["aggregate"]

    def failed(ax: Any, x: np.ndarray) -> None:
        if (~ok).any():
            ax.plot(x[~ok], np.full((~ok).sum(), top), "x", color="black", label="failed")

    law = style.law_color(rep["law"])
    ax = row[0]
    ax.plot(n[ok], obj[ok], "o", color=law, markersize=4, alpha=0.8, label="trial")
    run = np.fmin.accumulate(np.where(ok, obj, np.inf))
    ax.step(n, np.where(np.isfinite(run), run, np.nan), where="post", color="black", label="best so far")
    failed(ax, n)
    ax.set_xlabel("trial")
    ax.set_ylabel(f"objective ({agg} over cells)")
    ax.set_title("objective over the trials", fontsize="medium")
    for ax, (k, d) in zip(row[1:], search.items(), strict=True):
        x = np.array([t["params"][k] for t in trials], dtype=float)
        ax.plot(x[ok], obj[ok], "o", color=law, markersize=4, alpha=0.8, label="trial")
        failed(ax, x)
        ax.set_xscale("log" if d.get("log") else "linear")
        ax.set_xlim(d["low"], d["high"])
        ax.set_xlabel(k)
        ax.set_title(f"objective over {k}", fontsize="medium")
    for ax in row:
        if _finite(best.get("objective")):
            bx = best["number"] if ax is row[0] else None
            if ax is not row[0]:
                k = list(search)[list(row).index(ax) - 1]
                bx = best["params"][k]
            ax.plot(bx, best["objective"], "*", color="black", markersize=12, zorder=5, label="best")
        if log_y:
            ax.set_yscale("log")
        ax.legend(loc="best", fontsize="small")
    n_cells = len(rep["objective"]["cells"])
    fig.suptitle(
        f"Tune {rep['name']}: {style.LAW_TITLES.get(rep['law'], rep['law'])} ({rep['controller']}), "
        f"searched {', '.join(search)}; {agg} objective over {n_cells} cell(s)"
    )
    return fig


# ---------------------------------------------------------------------------------------------
# identify
# ---------------------------------------------------------------------------------------------


def plot_identify(resp: Mapping[str, np.ndarray], title: str) -> Figure:
    """The identified model's velocities against the log's: ``resp`` holds ``t``, the applied
    commands ``u_v``, ``u_w``, the measured ``y_v``, ``y_w`` and the model's ``m_v``, ``m_w``
    (:func:`zentrack.analysis.identify.response`); v on the left, ω on the right, the
    responses above their residuals (measured − model)."""
    fig, axes = new_figure(2, 2, width=5.0, height=2.8, sharex=True, height_ratios=(2, 1))
    t = resp["t"]
    for j, (ax_name, unit) in enumerate((("v", "m/s"), ("w", "rad/s"))):
        sym = "ω" if ax_name == "w" else "v"
        top, bot = axes[0, j], axes[1, j]
        top.plot(t, resp[f"u_{ax_name}"], color="grey", linewidth=0.8, label="applied command")
        top.plot(t, resp[f"y_{ax_name}"], color=color(0), linewidth=1.4, label="measured (log)")
        top.plot(t, resp[f"m_{ax_name}"], color=color(1), linewidth=1.2, linestyle="--", label="identified model")
        top.set_ylabel(f"{sym} [{unit}]")
        top.set_title(f"{sym}: model response against the log", fontsize="medium")
        top.legend(loc="best", fontsize="small")
        bot.plot(t, resp[f"y_{ax_name}"] - resp[f"m_{ax_name}"], color=color(2), linewidth=1.0)
        bot.axhline(0.0, color="black", linewidth=0.6)
        bot.set_ylabel(f"residual {sym} [{unit}]")
        bot.set_xlabel("t [s]")
    fig.suptitle(title)
    return fig


# ---------------------------------------------------------------------------------------------
# replay
# ---------------------------------------------------------------------------------------------


def plot_replay(data: Mapping[str, Any]) -> Figure:
    """A replay's report (``replay.json``): ρ over time (logged, closed loop), then Δv and Δω
    of the open loop (replayed − logged) each on its own axis, the tolerance dotted and the
    first differing tick marked."""
    s = data["series"]
    ol = data["open_loop"]
    t = _floats(s["t"])
    fig, axes = new_figure(3, sharex=True)
    a_rho, a_dv, a_dw = axes[:, 0]
    logged, replayed = style.law_color(ol["logged_law"]), style.law_color(ol["law"])
    a_rho.plot(t, _floats(s["rho_logged"]), color=logged, linewidth=1.4, label="logged")
    if "rho_closed" in s:
        rc = _floats(s["rho_closed"])
        a_rho.plot(t[: len(rc)], rc, color=replayed, linewidth=1.3, linestyle="--", label="closed loop")
    a_rho.set_ylabel("ρ [m]")
    a_rho.set_title("error norm ρ = ‖hd − h‖", fontsize="medium")
    tol = float(ol["tol"])
    for ax, key, lab, unit in ((a_dv, "dv", "Δv", "m/s"), (a_dw, "dw", "Δω", "rad/s")):
        ax.plot(t, _floats(s[key]), color=replayed, linewidth=1.2, label=f"{lab} replayed − logged")
        for y in (tol, -tol):
            ax.axhline(y, color="black", linestyle=":", linewidth=0.8)
        ax.plot([], [], ":", color="black", linewidth=0.8, label=f"tolerance ±{tol:g}")
        ax.set_ylabel(f"{lab} [{unit}]")
        ax.set_title(f"open loop: {lab} of the replayed law", fontsize="medium")
    ft = ol.get("first_diff_t")
    for ax in (a_dv, a_dw):
        if _finite(ft):
            ax.axvline(ft, color="black", linestyle="--", linewidth=0.9, label=f"first difference, t = {ft:.3g} s")
        ax.legend(loc="best", fontsize="small")
    a_rho.legend(loc="best", fontsize="small")
    a_dw.set_xlabel("t [s]")
    fig.suptitle(
        f"Replay of {Path(str(data['log'])).name}, robot {ol['robot']}\n"
        f"{style.controller_label(ol['law'], ol.get('params') or {})} against the logged "
        f"{ol['controller']}"
    )
    return fig


__all__ = [
    "PALETTE",
    "REFERENCE",
    "new_figure",
    "plot_compare_paths",
    "plot_compare_rho",
    "plot_identify",
    "plot_replay",
    "plot_sweep",
    "plot_tune",
    "rho",
    "save",
    "sweep_grid",
]
