""":func:`run_sweep`, the whole job: plan, the tasks on the Dask cluster (``engine``), every
result journaled as it arrives (``journal``), the rows merged with their cross-check
(``crosscheck``), the outputs written (``outputs``)."""

from __future__ import annotations

import json
import math
import shutil
import signal
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from zentrack.deploy.experiments.sweep import crosscheck
from zentrack.deploy.experiments.sweep.engine import (
    Task,
    cells_task,
    launch_task,
    open_client,
    run_tasks,
    worker_count,
)
from zentrack.deploy.experiments.sweep.grid import (
    Case,
    Launch,
    check_plan,
    plan,
    plan_rows,
    to_toml,
)
from zentrack.deploy.experiments.sweep.journal import (
    JOURNAL,
    Journal,
    check_resume,
    header,
    read_journal,
)
from zentrack.deploy.experiments.sweep.outputs import (
    SweepResult,
    host_info,
    sweep_meta,
    write_outputs,
)
from zentrack.deploy.experiments.sweep.progress import Progress
from zentrack.deploy.experiments.sweep.rows import NOT_RUN, failed_row, not_run_row
from zentrack.deploy.experiments.sweep.spec import SweepDef

#: tasks per worker an in-process sweep is cut into (enough to balance the load and to lose
#: little to a kill; few enough that the per-task overhead stays small)
TASKS_PER_WORKER = 6


def cells_per_task(n_cells: int, workers: int, per_launch: int) -> int:
    """The batch of in-process cells of one task (at most a launch's worth)."""
    return max(1, min(per_launch, math.ceil(n_cells / max(1, workers * TASKS_PER_WORKER))))


def _chunks(cases: list[Case], size: int) -> list[list[Case]]:
    return [cases[i : i + size] for i in range(0, len(cases), size)]


def _tasks(
    sw: SweepDef,
    launches: list[Launch],
    out: Path,
    done: dict[str, set[str]],
    *,
    through_processes: bool,
    cross_check: float,
    logs: bool,
    verify: bool,
    retries: int,
    workers: int,
) -> list[Task]:
    """The tasks still to run (what the journal holds is skipped)."""
    outs = str(out.resolve())
    if through_processes:
        return [
            Task("launch", lc.id, lc.cases, launch_task, (sw, lc, outs, verify, retries))
            for lc in launches
            if lc.id not in done["launch"]
        ]
    cases = [c for lc in launches for c in lc.cases]
    size = cells_per_task(len(cases), workers, sw.robots_per_launch)
    tasks = []
    for lc in launches:
        todo = [c for c in lc.cases if str(c.run) not in done["cells"]]
        for chunk in _chunks(todo, size):
            args = (sw, lc.id, lc.seed, chunk, outs if logs else None)
            tasks.append(
                Task("cells", f"{lc.id}-r{chunk[0].run}", chunk, cells_task, args, drain=True)
            )
    # the cross-check launches beside the in-process cells from the start, at most one per
    # worker (engine.LAUNCH) and each on the worker's second thread, so the cells go on
    # meanwhile: submitted after the cells, they were the sweep's last ~20 s on idle-ish
    # cores; before the cells on every thread, they starved them (and a Ctrl-C kept few).
    # Their priority is needed: at the cells' priority the scheduler queues them behind
    # every batch of cells (measured: they then ran last)
    checks = crosscheck.check_launches(sw, cases, cross_check)
    tasks += [
        Task(
            "check",
            lc.id,
            lc.cases,
            launch_task,
            (sw, lc, outs, False, retries),
            computes=False,
            priority=1,
        )
        for lc in checks
        if lc.id not in done["check"]
    ]
    return tasks


def _journaled(recs: list[dict[str, Any]]) -> dict[str, set[str]]:
    """What the journal holds: cell runs, cross-check launch ids, launch ids."""
    done: dict[str, set[str]] = {"cells": set(), "check": set(), "launch": set()}
    for r in recs:
        if r["kind"] == "cells":
            done["cells"] |= {str(row["run"]) for row in r["rows"]}
        elif r["kind"] in ("check", "launch"):
            done[r["kind"]].add(r["id"])
    return done


def run_sweep(
    sw: SweepDef,
    out: Path,
    workers: int | None = None,
    cluster: str | None = None,
    progress: bool = True,
    verify: bool = True,
    retries: int = 1,
    through_processes: bool = False,
    cross_check: float = 0.05,
    logs: bool = False,
    resume: bool = False,
    source: Path | None = None,
    raw: dict[str, Any] | None = None,
    argv: list[str] | None = None,
    verbose: bool = False,
) -> SweepResult:
    """Plan, run and analyse a sweep into ``out``; returns the rows and the meta.

    By default every cell runs in process on a worker and ``cross_check`` of them (at least one
    per controller × trajectory) also through the launcher; ``through_processes``: every
    launch through the launcher (``verify``: each also in process).  ``resume``: go on with
    the journal in ``out`` (:class:`~zentrack.deploy.experiments.sweep.journal.ResumeError` if it is of
    another definition or mode).  A SIGINT/SIGTERM (from the main thread) stops the sweep and
    writes what was done: the in-process tasks running then are let finish and journaled
    (``engine.run_tasks``), the cells that never ran are ``not run`` rows.  ``verbose``: off
    a terminal, a progress line per finished task (else one now and then)."""
    launches = plan(sw)
    check_plan(sw, launches)
    mode = {
        "through_processes": through_processes,
        "cross_check": None if through_processes else cross_check,
        "logs": logs and not through_processes,
        # verify: each launch also in process (through processes only); retries: a launch
        # whose launcher failed is run again (the launches of either mode)
        "verify": verify if through_processes else None,
        "retries": retries,
    }
    jpath, head = out / JOURNAL, header(sw, mode)
    recs = _start_outputs(sw, launches, out, jpath, head, resume, source, raw)

    started = datetime.now().astimezone()
    t0 = time.monotonic()
    ran = _run_journaled(
        sw,
        launches,
        out,
        recs,
        Journal(jpath, head, resume),
        cluster=cluster,
        workers=workers,
        progress=progress,
        verbose=verbose,
        through_processes=through_processes,
        cross_check=cross_check,
        logs=logs,
        verify=verify,
        retries=retries,
    )
    wall = time.monotonic() - t0
    rows, stats, bad, counts = _assemble(
        sw, launches, out, recs, ran.failed, ran.interrupted, through_processes, cross_check
    )
    meta = sweep_meta(
        sw,
        rows,
        launches=len(launches),
        launch_stats=stats,
        jobs=ran.workers,
        wall_s=wall,
        started=started.isoformat(timespec="seconds"),
        interrupted=ran.interrupted,
        argv=argv,
        host=host_info(),
    )
    meta.update(
        _engine_meta(ran, cluster, through_processes, resume, counts, cross_check, bad)
    )
    write_outputs(sw, rows, out, meta)
    return SweepResult(rows, meta, out, ran.interrupted)


def _start_outputs(
    sw: SweepDef,
    launches: list[Launch],
    out: Path,
    jpath: Path,
    head: dict[str, Any],
    resume: bool,
    source: Path | None,
    raw: dict[str, Any] | None,
) -> list[dict[str, Any]]:
    """Write the definition as run and the plan into ``out`` (made); the journal's records when
    resuming (checked against ``head``), else none."""
    out.mkdir(parents=True, exist_ok=True)
    recs: list[dict[str, Any]] = []
    if resume:
        old_head, recs = read_journal(jpath)
        check_resume(old_head, head, jpath)
    if source is not None:
        shutil.copyfile(source, out / "sweep.toml")
    elif raw is not None:
        (out / "sweep.toml").write_text(
            "# the sweep definition as run (overrides applied)\n" + to_toml(raw)
        )
    (out / "plan.json").write_text(json.dumps(plan_rows(launches), indent=1) + "\n")
    return recs


@dataclass
class _Ran:
    """What running the tasks left: the tasks journaled before, whether a signal stopped it,
    the workers it had, why each task that raised did (not a lost worker: those are
    rescheduled), by task and by cell, and where each finished task ran."""

    journaled_before: int
    interrupted: bool = False
    workers: int = 0
    errors: dict[str, str] = field(default_factory=dict)
    failed: dict[str, dict[int, str]] = field(default_factory=dict)
    where: dict[str, str] = field(default_factory=dict)


def _run_journaled(
    sw: SweepDef,
    launches: list[Launch],
    out: Path,
    recs: list[dict[str, Any]],
    journal: Journal,
    *,
    cluster: str | None,
    workers: int | None,
    progress: bool,
    verbose: bool,
    through_processes: bool,
    cross_check: float,
    logs: bool,
    verify: bool,
    retries: int,
) -> _Ran:
    """Run the tasks not journaled in ``recs`` on the cluster, appending each finished one to
    ``recs`` and ``journal`` (closed at the end); a SIGINT/SIGTERM stops it."""
    ran = _Ran(journaled_before=len(recs))
    old: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():

        def on_term(signum: int, frame: Any) -> None:
            raise KeyboardInterrupt

        # SIGINT too: a script's background job (``zentrack sweep … &``) inherits it ignored
        old = {s: signal.signal(s, on_term) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        with open_client(cluster, workers) as client:
            ran.workers = worker_count(client)
            tasks = _tasks(
                sw,
                launches,
                out,
                _journaled(recs),
                through_processes=through_processes,
                cross_check=cross_check,
                logs=logs,
                verify=verify,
                retries=retries,
                workers=ran.workers,
            )
            n_done = sw.n_runs - sum(len(t.cases) for t in tasks if t.kind != "check")
            prog = Progress(sw.n_runs, len(tasks), enabled=progress, verbose=verbose)
            prog.set("journal", n_done)

            def on_done(t: Task, res: dict[str, Any] | None, err: str | None) -> None:
                if res is None:
                    ran.errors[f"{t.kind}:{t.id}"] = err or "?"
                    ran.failed.setdefault(t.kind, {}).update({c.run: err or "?" for c in t.cases})
                else:
                    rec = {"kind": t.kind, "id": t.id, **res}
                    recs.append(journal.append(rec))
                    ran.where[f"{t.kind}:{t.id}"] = res["worker"]
                n = 0 if t.kind == "check" else len(t.cases)
                prog.task_done(
                    f"{t.kind}:{t.id}",
                    n,
                    f"{t.kind} {t.id}"
                    + (f": {err}" if err else f" on {res['worker'] if res else '?'}"),
                )

            try:
                run_tasks(client, tasks, on_done, say=prog.note)
            except KeyboardInterrupt:
                ran.interrupted = True
            finally:
                prog.close()
    except KeyboardInterrupt:
        ran.interrupted = True
    finally:
        journal.close()
        for s, h in old.items():
            signal.signal(s, h)
    # the table is the journal's: a Ctrl-C between a record's write (its fsync) and its
    # append to ``recs`` left it out of ``recs`` only (one CI run beside a busy core)
    recs[:] = read_journal(journal.path)[1]
    return ran


def _engine_meta(
    ran: _Ran,
    cluster: str | None,
    through_processes: bool,
    resume: bool,
    counts: dict[str, int],
    cross_check: float,
    bad: list[dict[str, Any]],
) -> dict[str, Any]:
    """The meta's ``engine``, ``cells`` and ``cross_check`` entries."""
    return {
        "engine": {
            "cluster": cluster or "local",
            "workers": ran.workers,
            "mode": "through processes" if through_processes else "in process",
            "resumed": resume,
            "tasks_journaled_before": ran.journaled_before,
            "task_errors": ran.errors,
            "workers_used": sorted(set(ran.where.values())),
        },
        "cells": {k: counts[k] for k in ("ran", "cross_checked", "not_run")},
        "cross_check": {
            "fraction": None if through_processes else cross_check,
            "cells": counts["cross_checked"],
            "sampled": counts["sampled"],
            "mismatches": bad,
        },
    }


def _assemble(
    sw: SweepDef,
    launches: list[Launch],
    out: Path,
    recs: list[dict[str, Any]],
    failed: dict[str, dict[int, str]],
    interrupted: bool,
    through_processes: bool,
    cross_check: float,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[dict[str, Any]], dict[str, int]]:
    """The table from the journal's records: (rows, launch outcomes, cross-check mismatches,
    the cells' counts: ran, cross-checked, not run, sampled).  A cell with no row is failed
    if its task raised (``failed``: the error by task kind, then run), else not run (the
    sweep was interrupted first).  A sampled cell is cross-checked only when both of its rows
    ran: a cell or a cross-check launch that never ran is no mismatch."""
    by_run: dict[int, dict[str, Any]] = {}
    checked: dict[int, dict[str, Any]] = {}
    stats: list[dict[str, Any]] = []
    for r in recs:
        if r["kind"] in ("cells", "launch"):
            by_run.update({row["run"]: row for row in r["rows"]})
        else:
            checked.update({row["run"]: row for row in r["rows"]})
        if r.get("outcome"):
            stats.append(r["outcome"])
    own = failed.get("launch" if through_processes else "cells", {})
    why = "interrupted before it ran" if interrupted else "its task never ended"
    cases = [c for lc in launches for c in lc.cases]
    for lc in launches:
        for c in lc.cases:
            if c.run not in by_run:
                err = own.get(c.run)
                by_run[c.run] = (
                    failed_row(c, f"sweep: {err}", out / "launches" / lc.id, out)
                    if err
                    else not_run_row(c, why)
                )
    bad: list[dict[str, Any]] = []
    compared: dict[int, dict[str, Any]] = {}
    n_sampled = 0
    if not through_processes:
        sample = crosscheck.check_launches(sw, cases, cross_check)
        n_sampled = sum(xl.n for xl in sample)
        for xl in sample:
            for c in xl.cases:
                if by_run[c.run]["status"] == NOT_RUN:
                    continue  # nothing to compare with
                lrow = checked.get(c.run)
                err = failed.get("check", {}).get(c.run)
                if lrow is None and err:  # a cross-check that raised is a failed cross-check
                    lrow = failed_row(c, f"sweep: {err}", out / "launches" / xl.id, out)
                if lrow is not None:
                    compared[c.run] = lrow
        bad = crosscheck.merge(by_run, compared)
    rows = [by_run[c.run] for c in sorted(cases, key=lambda c: c.run)]
    counts = {
        "ran": sum(r["status"] != NOT_RUN for r in rows),
        "cross_checked": len(compared),
        "not_run": sum(r["status"] == NOT_RUN for r in rows),
        "sampled": n_sampled,
    }
    return rows, stats, bad, counts


__all__ = ["TASKS_PER_WORKER", "cells_per_task", "run_sweep"]
