"""``zentrack sweep SWEEP.toml [--jobs N] [--out DIR] [--set k=v …]``: a grid of lockstep runs.

A sweep file (``deploy/sweeps/*.toml``) names the axes of a grid — controllers × trajectories
× plant variants × offsets (translations of the trajectory) × seeds.  Every grid point is one
robot with one controller.  The robots are packed into launches: one ``zentrack launch
--lockstep`` per group of at most ``robots_per_launch`` robots that share a seed (the seed is
a scenario-level field), so the router, the logger and the launcher start once per launch,
not once per grid point.  Every component still runs as its own process, exactly as in any
other launch.  Up to ``--jobs`` launches (default: the core count) run at once; a progress bar
goes to stderr.

Output folder (default ``runs/sweep-<name>-<YYYYmmdd-HHMMSS>/``)::

    sweep.toml            the sweep definition (copy)           plan.json   every grid point
    scenarios/<id>.toml   the generated scenario of each launch
    launches/<id>/        the launcher's run folder: run.mcap, launch.log, scenario.json …
    results.csv / results.json / results.md   one row per grid point
    sweep.json            timing (wall time, per launch), host, status counts

Each launch's log is analysed with ``zentrack.analysis`` (the same code as ``zentrack
analyze``), and — unless ``--no-verify`` — its scenario is run once more in process
(``control.simulate``, no Zenoh) to check that the processes computed what the control core
computes (``inproc_dev``: the largest absolute difference of any metric).

Status of a row (thresholds in the sweep's ``[status]`` table):

- ``failed``: the harness did not produce a trustworthy run of that robot — no data in the
  log, a component of that robot (or the router/logger) failed, lockstep timeouts (a controller
  answer missing, so the run is not the scenario's deterministic one), or messages missing
  from the log;
- ``diverged``: the error grew — ρ not finite (or a gain not finite), max ρ > ``diverged_max``
  (5 m), or the final ρ larger than the initial ρ(0);
- ``unconverged``: bounded, but not settled: final ρ > ``unconverged_final`` (1 m);
- ``ok``: otherwise.
"""

# The package, one job a module: ``spec`` (the sweep file, typed), ``grid`` (grid → launches →
# scenario TOML), ``run`` (the launch subprocesses, the launcher's ``result.json``),
# ``progress`` (the bar), ``rows`` (a launch's log → rows and their status), ``outputs`` (the
# tables, ``sweep.json``, the summary), ``cli`` (the command).  This module's doc is the user
# doc (``zentrack sweep --help``); the names below are what callers import.  (Not ``plan.py``
# and ``classify.py``: the functions ``plan`` and ``classify`` re-exported here would hide
# those modules behind the package's attributes.)

from zentrack.deploy.sweep.cli import build_parser, main
from zentrack.deploy.sweep.grid import Case, Launch, check_plan, plan, scenario_doc, to_toml
from zentrack.deploy.sweep.outputs import (
    SweepResult,
    load_results,
    render_md,
    summary_text,
    write_outputs,
)
from zentrack.deploy.sweep.progress import Progress
from zentrack.deploy.sweep.rows import (
    COLUMNS,
    EXTRA_COLUMNS,
    ID_COLUMNS,
    METRICS,
    STATUSES,
    analyze_launch,
    classify,
    failed_row,
)
from zentrack.deploy.sweep.run import LaunchOutcome, Runner, read_result, run_sweep
from zentrack.deploy.sweep.spec import (
    ControllerVariant,
    SweepDef,
    SweepError,
    Thresholds,
    Variant,
    load_sweep,
    parse_sweep,
    slug,
)

__all__ = [
    "COLUMNS",
    "EXTRA_COLUMNS",
    "ID_COLUMNS",
    "METRICS",
    "STATUSES",
    "Case",
    "ControllerVariant",
    "Launch",
    "LaunchOutcome",
    "Progress",
    "Runner",
    "SweepDef",
    "SweepError",
    "SweepResult",
    "Thresholds",
    "Variant",
    "analyze_launch",
    "build_parser",
    "check_plan",
    "classify",
    "failed_row",
    "load_results",
    "load_sweep",
    "main",
    "parse_sweep",
    "plan",
    "read_result",
    "render_md",
    "run_sweep",
    "scenario_doc",
    "slug",
    "summary_text",
    "to_toml",
    "write_outputs",
]
