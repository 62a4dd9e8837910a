"""``zentrack sweep SWEEP.toml [--workers N | --cluster ADDRESS] [--out DIR] [--resume OUT]
[--cross-check F | --through-processes] [--logs] [--no-figures] [--set k=v …]``: a grid of
lockstep runs.

A sweep file (``deploy/sweeps/*.toml``) names the axes of a grid — controllers × trajectories
× plant variants × offsets (translations of the trajectory) × seeds.  Every grid point (a
cell) is one robot with one controller.  The cells are tasks on a Dask ``distributed``
cluster: a local one of one process worker per core by default (``--workers N``), or a
running one (``--cluster tcp://host:port`` of a ``dask scheduler``, with ``dask worker``
processes on any hosts that reach it; every worker needs zentrack installed).  A worker lost
mid-sweep has its tasks run again on the others.

By default each cell runs in process on a worker (``control.simulate``: the control core with
the scenario table the launcher would get, so the in-process cell and a launched robot cannot
differ) and a sample of the cells — ``--cross-check F`` of them (default 0.05), at least one
per controller × trajectory, chosen by a fixed seed — is also run through the real launcher
(``zentrack launch --lockstep``: the sample packed per seed, ``robots_per_launch`` to a
launch, a launch's robots sharing one sim, one trajectory and one process per controller name
— ``robots_per_process``, unless the sweep's ``[scenario]`` sets it — every message over
Zenoh).  Each cross-checked row must equal its in-process row (status, and every metric
within 1e-6): a mismatch makes the row failed, is listed in
``results.md`` and ``sweep.json`` and makes the exit status 1.  ``--through-processes`` runs
every cell through the launcher instead (the grid packed into launches of at most
``robots_per_launch`` robots sharing a seed; each launch is also run in process unless
``--no-verify``: the ``inproc_dev`` column).  The cross-check launches run beside the
in-process cells from the start (on a local cluster at most one per worker, on its second
thread: the cells go on meanwhile; on a running cluster they are given threads first).  A
progress bar goes to stderr (in a log, not a terminal: a line each 10 % of the runs or 30 s;
``--verbose``: a line per finished task and its worker).

Every finished task's rows are journaled (``journal.jsonl``, fsync'd line by line) as they
arrive; ``--resume OUT`` goes on with a sweep killed at any point (the same sweep file and
options: it refuses otherwise), runs only the cells the journal does not hold, and ends with
the table an uninterrupted run gives.  A Ctrl-C (SIGINT; a SIGTERM to the sweep alike) lets
the batches of in-process cells then running finish (a second one stops at once), cancels
the rest, writes the tables and exits 130: the cells that never ran are ``not run`` rows —
not failed, no cross-check mismatch — and the summary says how many cells ran, were
cross-checked, did not run.  A row that failed on a worker names it (``on worker tcp://…``): a plugin or package
missing on one worker of a cluster shows as such.

Output folder (default ``runs/sweep-<name>-<YYYYmmdd-HHMMSS>/``)::

    sweep.toml            the sweep definition (copy)           plan.json   every grid point
    journal.jsonl         every finished task's rows, as they arrived (for --resume)
    scenarios/<id>.toml   the generated scenario of each launch (cross-check: x-s<seed>…)
    launches/<id>/        the launcher's run folder: run.mcap, launch.log, scenario.json …
    cells/<id>/<robot>.mcap   with --logs: the log of an in-process cell
    results.csv / results.json / results.md   one row per grid point
    results_iae.png / .svg   the IAE over the grid: a heatmap per trajectory (controllers ×
                          plants, offsets; the mean over seeds), the cross-checked cells
                          outlined, diverged/failed ones grey (--no-figures: not written)
    sweep.json            timing, host, engine (workers, mode), cross-check, status counts

A launch's log is analysed with ``zentrack.analysis`` (the same code as ``zentrack analyze``);
an in-process cell's row is made by the same functions from the in-process arrays.

Status of a row (thresholds in the sweep's ``[status]`` table):

- ``failed``: the harness did not produce a trustworthy run of that robot — no data in the
  log, a component of that robot (or the router/logger) failed, lockstep timeouts (a controller
  answer missing, so the run is not the scenario's deterministic one), messages missing
  from the log, a task that raised, or a cross-check mismatch;
- ``diverged``: the error grew — ρ not finite (or a gain not finite), max ρ > ``diverged_max``
  (5 m), or the final ρ larger than the initial ρ(0);
- ``unconverged``: bounded, but not settled: final ρ > ``unconverged_final`` (1 m);
- ``ok``: otherwise;
- ``not run``: an interrupted sweep's cell that never ran (no verdict; ``--resume`` runs it).
"""

# The package, one job a module: ``spec`` (the sweep file, typed), ``grid`` (grid → launches →
# scenario TOML), ``cells`` (a cell in process), ``launches`` (a launch subprocess, the
# launcher's ``result.json``), ``engine`` (the Dask client and tasks), ``journal`` (resume),
# ``crosscheck`` (the sample and the comparison), ``run`` (the whole job), ``progress`` (the
# bar), ``rows`` (a launch's log → rows and their status), ``outputs`` (the tables,
# ``sweep.json``, the summary), ``cli`` (the command).  This module's doc is the user
# doc (``zentrack sweep --help``); the names below are what callers import.  (Not ``plan.py``
# and ``classify.py``: the functions ``plan`` and ``classify`` re-exported here would hide
# those modules behind the package's attributes.)

from zentrack.deploy.experiments.sweep.cells import run_cells
from zentrack.deploy.experiments.sweep.cli import build_parser, main
from zentrack.deploy.experiments.sweep.crosscheck import compare
from zentrack.deploy.experiments.sweep.engine import open_client
from zentrack.deploy.experiments.sweep.grid import (
    Case,
    Launch,
    check_plan,
    plan,
    scenario_doc,
    to_toml,
)
from zentrack.deploy.experiments.sweep.journal import ResumeError
from zentrack.deploy.experiments.sweep.launches import (
    LaunchOutcome,
    LaunchStopped,
    read_result,
    run_launch,
)
from zentrack.deploy.experiments.sweep.outputs import (
    SweepResult,
    load_results,
    render_md,
    summary_text,
    write_outputs,
)
from zentrack.deploy.experiments.sweep.progress import Progress
from zentrack.deploy.experiments.sweep.rows import (
    COLUMNS,
    EXTRA_COLUMNS,
    ID_COLUMNS,
    METRICS,
    NOT_RUN,
    STATUSES,
    analyze_launch,
    classify,
    failed_row,
)
from zentrack.deploy.experiments.sweep.run import run_sweep
from zentrack.deploy.experiments.sweep.spec import (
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
    "NOT_RUN",
    "STATUSES",
    "Case",
    "ControllerVariant",
    "Launch",
    "LaunchOutcome",
    "LaunchStopped",
    "Progress",
    "ResumeError",
    "SweepDef",
    "SweepError",
    "SweepResult",
    "Thresholds",
    "Variant",
    "analyze_launch",
    "build_parser",
    "check_plan",
    "classify",
    "compare",
    "failed_row",
    "load_results",
    "load_sweep",
    "main",
    "open_client",
    "parse_sweep",
    "plan",
    "read_result",
    "render_md",
    "run_cells",
    "run_launch",
    "run_sweep",
    "scenario_doc",
    "slug",
    "summary_text",
    "to_toml",
    "write_outputs",
]
