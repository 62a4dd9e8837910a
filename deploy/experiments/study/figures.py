"""The study's figures, drawn from the runs' logs with the figure code of ``zentrack analyze``.

:func:`write_study_figures` replaces the PNGs of a folder and returns them by kind (``paths``,
``errors``, ``velocities``, ``gains``, ``translation``) for the page's figure blocks.
"""

from __future__ import annotations

from pathlib import Path

from zentrack.analysis.figures import plot_paths, write_figures
from zentrack.deploy.experiments.study.rows import Results, Sweep, figure_rows
from zentrack.deploy.experiments.sweep import slug

Figures = dict[str, list[Path]]


def write_study_figures(p: Sweep, t: Sweep, results: Results, figdir: Path) -> Figures:
    """The nominal runs' figures per trajectory (one line per main controller), and per
    translated offset the paths of every controller on the last trajectory."""
    figdir.mkdir(parents=True, exist_ok=True)
    for old in figdir.glob("*.png"):
        old.unlink()
    nominal, moved = figure_rows(p, t)
    figs: Figures = {}
    runs = [results[(p.name, r["log"], r["robot"])] for r in nominal]
    for path in write_figures(runs, figdir, [r["controller"] for r in nominal], formats=("png",)):
        shrink_png(path)
        figs.setdefault(path.stem.split("_", 1)[1], []).append(path)
    for (tr, o), rows in moved.items():
        fig = plot_paths(
            [results[(t.name, r["log"], r["robot"])] for r in rows],
            [r["controller"] for r in rows],
            f"{tr} at {o} m",
        )
        path = figdir / f"translation_{tr}_{slug(o)}.png"
        fig.savefig(path)
        shrink_png(path)
        figs.setdefault("translation", []).append(path)
    return figs


def shrink_png(path: Path, colors: int = 96) -> None:
    """Re-save a figure as a palette PNG (line plots need few colours): ~3× smaller."""
    try:
        from PIL import Image
    except ImportError:  # matplotlib brings Pillow; keep the RGBA file if it is missing
        return
    with Image.open(path) as im:
        q = im.convert("RGB").quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
    q.save(path, optimize=True)
