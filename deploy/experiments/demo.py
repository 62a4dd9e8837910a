"""``zentrack demo [--out DIR]``: the paper comparison end to end, as separate processes.

Runs ``paper_circle``, ``paper_lemniscate`` and ``paper_lissajous`` through the launcher in
lockstep (one Zenoh router, every component its own process, MCAP logs), one subfolder each,
each for one whole period of its path (25, 40, 90 s; ``--set duration=25`` for the paper's
25 s), then — where ``zentrack.analysis.report`` is installed — each run's report
(``<run>/report/``) and the demo's page, the paper's whole comparison (``report/report.md``
and ``report/report.html``, figures embedded).
"""

from __future__ import annotations

import importlib
import shlex
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any

from zentrack.config.scenario import ScenarioError, add_set_flag, load_scenario
from zentrack.deploy import shipped
from zentrack.deploy.launch import cli as launch_cmd
from zentrack.deploy.launch.runfiles import previous_run
from zentrack.options import Parser, add_out, examples, fail

PROG = "zentrack demo"

SCENARIOS = ("paper_circle", "paper_lemniscate", "paper_lissajous")


def scenario_path(name: str) -> Path:
    """A scenario shipped with the package (deploy/*.toml)."""
    return shipped(f"{name}.toml")


def _analysis():
    """zentrack.analysis.report, or None where it is not installed."""
    try:
        return importlib.import_module("zentrack.analysis.report")
    except ImportError:
        return None


def period_of(name: str, overrides: list[str]) -> tuple[float, float | None]:
    """(the longest trajectory period of a scenario's robots, the duration ``--set`` gave or
    None)."""
    sc = load_scenario(scenario_path(name), [*overrides, "timing=lockstep"])
    period = max(r.trajectory.period for r in sc.robots)
    given = next((o.split("=", 1)[1] for o in reversed(overrides) if o.startswith("duration=")), None)
    return period, sc.duration if given is not None else None


def _launch_argv(
    name: str,
    run_dir: Path,
    overrides: list[str],
    period: float,
    given: float | None,
    force: bool,
    verbose: bool,
) -> list[str]:
    """``zentrack launch``'s arguments for scenario ``name``: lockstep into ``run_dir``, the
    ``--set`` overrides, a whole ``period`` unless a duration was ``given``."""
    largv = [
        str(scenario_path(name)),
        "--lockstep",
        "--out",
        str(run_dir),
        "--log-level",
        "WARNING",
    ]
    largv += [a for o in overrides for a in ("--set", o)]
    if given is None:
        largv += ["--set", f"duration={period:g}"]
    if force:
        largv.append("--force")
    if not verbose:
        largv.append("--quiet")
    return largv


def _analyse_run(report: Any, run: dict[str, Any], command: list[str]) -> None:
    """Analyse ``run``'s log into its report folder and fill in ``run``'s rows, controllers,
    seed, start errors, shape, figures and report; a failure is said on stderr (the run and
    its log stand on their own)."""
    run_dir = run["run_dir"]
    folder = run_dir / report.REPORT_DIR
    try:
        log = report.read_log(run_dir / "run.mcap")
        run["rows"] = report.analyze_log(log, folder, command)
        run["controllers"] = report.scenario_controllers(log.scenario)
        run["seed"] = (log.scenario or {}).get("seed")
        run["rho0"] = report.start_errors(log.scenario)
        run["shape"] = next(iter({r.get("trajectory") for r in run["rows"]}), None)
        run["figs"] = sorted(folder.glob("*.png"))
        run["report"] = folder
    except Exception as e:
        print(f"demo: analysis of {run['name']} failed: {type(e).__name__}: {e}", file=sys.stderr)


def _comparison_page(
    report: Any, out: Path, runs: list[dict[str, Any]], command: list[str]
) -> list[Path]:
    """The demo's comparison page in ``out`` (its files), or none when writing it failed (said
    on stderr; the runs' own reports stand)."""
    notes = [] if all(r["duration"] >= r["period"] for r in runs) else [
        "a path ran for less than its period (--set duration=…): its figures show an arc of it"
    ]
    try:
        page: list[Path] = report.write_demo_page(out / report.REPORT_DIR, runs, command, notes)
    except Exception as e:
        print(f"demo: the comparison page failed: {type(e).__name__}: {e}", file=sys.stderr)
        return []
    return page


def _print_runs(runs: list[dict[str, Any]]) -> None:
    """One block per run: its state, wall time, log, output and report."""
    print("\nzentrack demo: the paper comparison, lockstep, every component its own process")
    for run in runs:
        state = "ok" if run["rc"] == 0 else f"FAILED (exit {run['rc']})"
        print(f"  {run['name']:18s} {state:10s} {run['seconds']:5.1f} s  log: {run['run_dir'] / 'run.mcap'}")
        print(f"  {'':18s} {'':10s} {'':7s}  output: {run['run_dir'] / 'launch.log'}")
        if run["report"] is not None:
            print(f"  {'':18s} {'':10s} {'':7s}  report: {run['report'] / 'report.md'}")


DESCRIPTION = """\
The paper comparison end to end, as separate processes: paper_circle,
paper_lemniscate and paper_lissajous through the launcher in lockstep (one
Zenoh router, every component its own process, MCAP logs), each for one whole
period of its path, then each run's report and the demo's page (report.md,
report.html).  Details: README.md (quick start)."""


def main(argv: list[str] | None = None) -> int:
    ap = Parser(
        prog=PROG,
        description=DESCRIPTION,
        epilog=examples("zentrack demo", "zentrack demo --set duration=25 --out runs/demo --force"),
    )
    add_out(ap, "DIR", "demo folder (default runs/demo-<YYYYmmdd-HHMMSS>/)")
    add_set_flag(ap, "a field of every scenario", "duration=10")
    ap.add_argument("--verbose", action="store_true", help="every process's output on stdout")
    ap.add_argument(
        "--force",
        action="store_true",
        help="replace the runs of an earlier demo in --out (refused without it)",
    )
    args = ap.parse_args(argv)
    for name in SCENARIOS:  # a bad --set: said once, before any folder or run
        try:
            load_scenario(scenario_path(name), [*args.overrides, "timing=lockstep"])
        except ScenarioError as e:
            fail(PROG, str(e))
    out = Path(args.out or f"runs/demo-{datetime.now().strftime('%Y%m%d-%H%M%S')}")
    earlier = [name for name in SCENARIOS if previous_run(out / name)]
    if earlier and not args.force:  # said once, before any run (launch would refuse each)
        fail(
            PROG,
            f"--out {out}: holds an earlier demo's runs ({', '.join(earlier)}); "
            "give --force to replace them, or another --out",
        )
    out.mkdir(parents=True, exist_ok=True)
    report = _analysis()
    command = ["zentrack", "demo", *(sys.argv[1:] if argv is None else argv)]
    runs: list[dict[str, Any]] = []
    for name in SCENARIOS:
        run_dir = out / name
        period, given = period_of(name, args.overrides)
        # a whole period of the path, unless --set duration= said otherwise
        duration = given if given is not None else period
        t0 = time.monotonic()
        largv = _launch_argv(name, run_dir, args.overrides, period, given, args.force, args.verbose)
        print(f"== {name} ({duration:g} s)", flush=True)
        rc = launch_cmd.main(largv)
        run: dict[str, Any] = {
            "name": name,
            "run_dir": run_dir,
            "rc": rc,
            "duration": duration,
            "period": period,
            "command": "zentrack launch " + shlex.join(largv),
            "rows": [],
            "controllers": {},
            "figs": [],
            "report": None,
        }
        if rc == 0 and report is not None:
            _analyse_run(report, run, command)
        if not run.get("shape"):
            run["shape"] = name.removeprefix("paper_")
        run["seconds"] = time.monotonic() - t0
        runs.append(run)
    page: list[Path] = []
    if report is not None and any(r["rows"] for r in runs):
        page = _comparison_page(report, out, runs, command)
    _print_runs(runs)
    if report is not None:
        table = report.demo_text(runs)
        if table:
            print("\n" + table)
    if page:
        print(f"\nthe comparison, one page: {page[0]} and {page[1]} (figures embedded)")
    if report is None:
        print(
            "  figures: zentrack.analysis.report is not available in this install; "
            "the MCAP logs open in Foxglove or with the mcap library"
        )
    return 0 if all(r["rc"] == 0 for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
