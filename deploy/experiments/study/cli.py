"""``zentrack study [--out docs/reproduction.md] [--from DIR] [--runs DIR] [--workers N]
[--through-processes] [--cross-check F] [--only physics]``.

Regenerates the reproduction report of Osmankovic & Velagic (2013) from runs it makes: the
three sweeps of ``deploy/sweeps/`` (``paper``: the comparison across plant realism;
``translation``: the same scenarios moved by several metres; ``fixed_gains``: a scan of the
fixed gain) on the sweep engine — every cell in process on the Dask workers, with the
cross-check sample (``--cross-check F``, default 0.05) also run through the real launcher,
and an MCAP log per cell of ``paper`` and ``translation`` for the figures
(``--through-processes``: every cell through the launcher, the old way).  Then the fair
comparison: the fixed gain, gainadapt's k and mit's k0 tuned on the nominal plant with
``zentrack tune``'s code (``deploy/tunes/study_*.toml``), a sweep written with the tuned values
(``<runs>/fair.toml``; copied to ``deploy/sweeps/fair.toml`` only when the study writes the
docs, ``--out docs/reproduction.md``, the default) and run the same way.  Then the physics
sweep: the worlds of ``deploy/sweeps/worlds.toml`` (MuJoCo robots beside the analytic plants)
with the paper's laws and the tuned ones (``<runs>/physics.toml``, copied to
``deploy/sweeps/physics.toml`` like the fair sweep).  Or it reads a folder of finished runs
(``--from``); ``--from DIR --only physics`` runs the physics sweep again into that folder (with
its tunes' values) and rewrites the page from it and the folder's other sweeps.  It writes the Markdown report, its figures (``<out>/../reproduction/*.png``,
from the nominal runs' MCAP logs, with the figure code of ``zentrack analyze``) and a copy of
each sweep's table (``reproduction/<sweep>.csv``, every row naming its log and robot) and of
the tunes' reports (``reproduction/tune_<law>.json``).  Every number in the report is computed
here from those tables, reports and logs; nothing is typed in.
"""

from __future__ import annotations

import shutil
import sys
import time
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any

from zentrack.analysis.align import to_result
from zentrack.analysis.log import read_log
from zentrack.deploy import HERE, shipped
from zentrack.deploy.experiments import sweep as sweepmod
from zentrack.deploy.experiments.study.fair import (
    TUNED,
    fair_doc,
    fair_header,
    load_tunes,
    run_tunes,
)
from zentrack.deploy.experiments.study.figures import write_study_figures
from zentrack.deploy.experiments.study.physics import PHYS_CTLS, WORLDS, physics_doc, physics_header
from zentrack.deploy.experiments.study.render import context, render
from zentrack.deploy.experiments.study.rows import SWEEPS, Sweep, log_rows
from zentrack.options import Parser, add_out, add_quiet, add_workers, examples, fail

#: the sweeps whose cells' logs the page reads (figures, gains): run with ``--logs``
LOGGED = ("paper", "translation")


def sweep_file(name: str) -> Path:
    return shipped("sweeps", f"{name}.toml")


def run_one(
    name: str,
    sw: Any,
    folder: Path,
    jobs: int | None,
    progress: bool,
    through: bool,
    cross_check: float,
    src: Path,
) -> None:
    logs = name in LOGGED and not through
    mode = ["--through-processes"] if through else ["--cross-check", f"{cross_check:g}"]
    mode += ["--logs"] if logs else []
    print(f"== sweep {name}: {sw.n_runs} runs -> {folder / name}", flush=True)
    res = sweepmod.run_sweep(
        sw,
        folder / name,
        workers=jobs,
        through_processes=through,
        cross_check=cross_check,
        logs=logs,
        progress=progress,
        source=src,
        argv=["zentrack", "sweep", str(src), *mode, "--out", str(folder / name)],
    )
    print(sweepmod.summary_text(res), flush=True)
    if res.interrupted:
        raise KeyboardInterrupt


#: the shipped copies of the fair and physics sweeps (written only by a study that writes
#: the docs)
FAIR_SHIPPED = "deploy/sweeps/fair.toml"
PHYSICS_SHIPPED = "deploy/sweeps/physics.toml"


def docs_report() -> Path:
    """The repository's reproduction page: the study "writes the docs" when ``--out`` is it."""
    return HERE.parent / "docs" / "reproduction.md"


def writes_docs(out: Path) -> bool:
    return out.resolve() == docs_report().resolve()


def run_sweeps(
    folder: Path,
    jobs: int | None,
    progress: bool,
    through: bool = False,
    cross_check: float = 0.05,
    fair_toml: Path | None = None,
) -> None:
    """The three sweeps, the tunes, and the fair sweep (written to ``fair_toml``, default
    ``<folder>/fair.toml``; the source tree's copy is :func:`write_report`'s business)."""
    for name in SWEEPS:
        if name in ("fair", "physics"):
            continue
        src = sweep_file(name)
        sw, _ = sweepmod.load_sweep(src)
        run_one(name, sw, folder, jobs, progress, through, cross_check, src)
    tunes = run_tunes(folder / "tune", jobs)
    _, paper = sweepmod.load_sweep(sweep_file("paper"))
    _, drift = sweepmod.load_sweep(sweep_file("drift"))
    doc = fair_doc(paper, drift, tunes)
    fair_toml = fair_toml or folder / "fair.toml"
    fair_toml.parent.mkdir(parents=True, exist_ok=True)
    fair_toml.write_text(fair_header(tunes) + sweepmod.to_toml(doc))
    sw, _ = sweepmod.load_sweep(fair_toml)
    run_one("fair", sw, folder, jobs, progress, through, cross_check, fair_toml)
    run_physics(folder, jobs, progress, through, cross_check, tunes)


def run_physics(
    folder: Path,
    jobs: int | None,
    progress: bool,
    through: bool = False,
    cross_check: float = 0.05,
    tunes: dict[str, dict[str, Any]] | None = None,
) -> None:
    """The physics sweep (``<folder>/physics.toml``: the worlds with the laws, the tuned ones
    at ``tunes``' values — default the folder's tune reports) into ``<folder>/physics``."""
    tunes = tunes if tunes is not None else load_tunes(folder)
    missing = [law for law, (_, label) in TUNED.items() if label in PHYS_CTLS and law not in tunes]
    if missing:
        raise sweepmod.SweepError(
            f"{folder / 'tune'}: no tune report of {', '.join(missing)} (the physics sweep runs "
            "the tuned laws: run the whole study)"
        )
    _, worlds = sweepmod.load_sweep(sweep_file(WORLDS))
    path = folder / "physics.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(physics_header(tunes) + sweepmod.to_toml(physics_doc(worlds, tunes)))
    sw, _ = sweepmod.load_sweep(path)
    if (folder / "physics").exists():  # a run again: the new one whole, not a resume
        shutil.rmtree(folder / "physics")
    run_one("physics", sw, folder, jobs, progress, through, cross_check, path)


def load_sweeps(folder: Path) -> dict[str, Sweep]:
    """The finished sweeps of a study folder (paper, translation, fixed_gains, fair,
    physics)."""
    sweeps = {}
    for name in SWEEPS:
        if not (folder / name / "results.json").exists():
            raise SystemExit(
                f"zentrack study: {folder / name} is not a finished sweep (no results.json)"
            )
        rows, meta = sweepmod.load_results(folder / name)
        if meta.get("interrupted"):  # its cells that never ran are "not run" rows
            raise SystemExit(f"zentrack study: {folder / name} is an interrupted sweep")
        sweeps[name] = Sweep.of(name, str(folder / name), rows, meta)
    return sweeps


def read_results(sweeps: dict[str, Sweep]) -> dict[tuple[str, str, str], Any]:
    """The results of the runs whose logs the page reads (each log read once)."""
    logs: dict[Path, Any] = {}
    results: dict[tuple[str, str, str], Any] = {}
    for name, row in log_rows(sweeps["paper"], sweeps["translation"]):
        path = Path(sweeps[name].folder) / row["log"]
        if path not in logs:
            logs[path] = read_log(path)
        results[(name, row["log"], row["robot"])] = to_result(logs[path], row["robot"])
    return results


def write_report(folder: Path, out: Path) -> Path:
    """The page ``out`` and its folder from the finished runs in ``folder``.  Writing the
    docs (``out`` is docs/reproduction.md), the fair sweep as run (``<folder>/fair/sweep.toml``)
    is copied to deploy/sweeps/fair.toml and the page names that; otherwise the source tree
    is left alone and the page names the folder's copy."""
    sweeps = load_sweeps(folder)
    fair_run = folder / "fair" / "sweep.toml"
    phys_run = folder / "physics" / "sweep.toml"
    if writes_docs(out):
        for run, name in ((fair_run, "fair"), (phys_run, "physics")):
            if run.exists():
                shutil.copyfile(run, sweep_file(name))
        fair_ref, phys_ref = FAIR_SHIPPED, PHYSICS_SHIPPED
    else:
        fair_ref, phys_ref = str(fair_run), str(phys_run)
    figdir = out.parent / out.stem
    results = read_results(sweeps)
    figures = write_study_figures(sweeps["paper"], sweeps["translation"], results, figdir)
    generated = datetime.now().astimezone().isoformat(timespec="seconds")
    tunes = load_tunes(folder)
    text = render(
        context(sweeps, results, figures, str(folder), out, generated, tunes, fair_ref, phys_ref)
    )
    for name in SWEEPS:
        shutil.copyfile(folder / name / "results.csv", figdir / f"{name}.csv")
    for law in tunes:
        shutil.copyfile(folder / "tune" / law / "tune.json", figdir / f"tune_{law}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return out


DESCRIPTION = """\
Regenerate docs/reproduction.md: run the study's sweeps and tunes (paper,
translation, fixed gains, fair, physics, tune) and write the page, its figures
and tables from their results; --from DIR writes it from finished runs
instead."""


def main(argv: list[str] | None = None) -> int:
    ap = Parser(
        prog="zentrack study",
        description=DESCRIPTION,
        epilog=examples(
            "zentrack study -j 2",
            "zentrack study --from runs/study-20260101-120000 --out /tmp/reproduction.md",
            "zentrack study --from runs/study-20260101-120000 --only physics",
        ),
    )
    add_out(ap, "FILE.md", "the report (Markdown)", default="docs/reproduction.md")
    ap.add_argument(
        "--from",
        dest="src",
        default=None,
        metavar="DIR",
        help="read finished runs DIR/{paper,translation,fixed_gains,fair,tune} instead of "
        "running them",
    )
    ap.add_argument(
        "--runs",
        default=None,
        metavar="DIR",
        help="where to run the sweeps (default runs/study-<YYYYmmdd-HHMMSS>/)",
    )
    add_workers(ap, "launches at once (default: core count)")
    ap.add_argument(
        "--through-processes",
        action="store_true",
        help="every cell through the launcher (default: in process, with a cross-check sample)",
    )
    ap.add_argument(
        "--cross-check",
        type=float,
        default=0.05,
        metavar="F",
        help="the fraction of in-process cells also run through the launcher (default 0.05)",
    )
    ap.add_argument(
        "--only",
        choices=["physics"],
        default=None,
        help="with --from DIR: run only this sweep again into DIR (the others as they are there)",
    )
    add_quiet(ap, "no progress bar on stderr")
    args = ap.parse_args(argv)
    t0 = time.monotonic()
    if args.only and not args.src:
        ap.error("--only needs --from DIR (the finished study whose other sweeps the page reads)")
    run: Callable[..., None] | None
    if args.src:
        folder, run = Path(args.src), (run_physics if args.only else None)
    else:
        folder = Path(args.runs or f"runs/study-{datetime.now().strftime('%Y%m%d-%H%M%S')}")
        run = run_sweeps
    if run is not None:
        try:
            run(
                folder,
                args.workers,
                not args.quiet,
                through=args.through_processes,
                cross_check=args.cross_check,
            )
        except KeyboardInterrupt:
            print("zentrack study: interrupted", file=sys.stderr)
            return 130
        except sweepmod.SweepError as e:
            fail("zentrack study", str(e))
    out = write_report(folder, Path(args.out))
    print(
        f"zentrack study: wrote {out} and {out.parent / out.stem}/ ({time.monotonic() - t0:.0f} s)"
    )
    return 0
