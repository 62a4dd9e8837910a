"""A launch of the plan through the real processes: one ``zentrack launch --lockstep``
subprocess (every component its own process over Zenoh), its outcome from the launcher's
``result.json`` (:func:`read_result`), its rows from its MCAP log
(:func:`~zentrack.deploy.experiments.sweep.rows.analyze_launch`).

:func:`run_launch` is one engine task, and it is idempotent, because the engine may run it
again (a lost worker's tasks are rescheduled): the launcher writes into a fresh folder of its
own (``launches/.<id>.<random>``), which replaces ``launches/<id>`` only when the launcher has
exited; a folder left by an earlier, killed attempt is simply replaced.  The launcher is
started by the one supervisor's ``spawn`` (deploy/launch/supervise.py) with the parent-death
signal set (``PR_SET_PDEATHSIG`` = SIGINT, Linux): when the
worker that started it dies, the launcher stops its components in order instead of running on
as an orphan.  A launch told to stop (``stop()``: the worker is closing, or the task was
cancelled — ``engine.worker_closing``) interrupts its launcher and raises
:class:`LaunchStopped`: its partial rows are never a result, so nothing of it is journaled and
``--resume`` runs it again.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from zentrack.deploy.experiments.sweep.grid import Launch, scenario_doc, to_toml
from zentrack.deploy.experiments.sweep.rows import analyze_launch, failed_row, relative
from zentrack.deploy.experiments.sweep.spec import SweepDef
from zentrack.deploy.launch.supervise import spawn

#: the launcher's --ready-timeout: a loaded machine starts many processes slowly (s)
READY_TIMEOUT_S = 180
#: how often a running launch asks whether it should stop (s)
POLL_S = 0.5


class LaunchStopped(RuntimeError):
    """A launch stopped before its end (``stop()`` turned true: the worker is closing, or its
    task is no longer wanted).  Raised, never returned: its partial rows are not a result,
    so nothing of it is journaled and ``--resume`` runs it again."""


@dataclass
class LaunchOutcome:
    id: str
    robots: int
    rc: int | None = None
    attempts: int = 0
    wall_s: float = 0.0
    ticks_s: float | None = None
    failures: list[str] = field(default_factory=list)
    error: str | None = None
    #: earlier attempts that failed: rc, failure lines, where their run folder was kept
    retried: list[dict[str, Any]] = field(default_factory=list)


def read_result(run_dir: Path) -> tuple[int, float | None, list[str]]:
    """(robots done, seconds of ticking, failures) from a launch's ``result.json`` (written by
    the launcher at "go", as robots finish and at the end; zeros before it exists)."""
    try:
        res = json.loads((run_dir / "result.json").read_text())
    except (OSError, ValueError):
        return 0, None, []
    return len(res.get("robots_done", [])), res.get("run_s"), list(res.get("failures", []))


def launch_argv(scenario: Path, run_dir: Path, log_level: str) -> list[str]:
    """The launcher's command line for one launch."""
    return [
        sys.executable,
        "-m",
        "zentrack",
        "launch",
        str(scenario),
        "--lockstep",
        "--out",
        str(run_dir),
        "--quiet",
        "--log-level",
        log_level,
        "--ready-timeout",
        str(READY_TIMEOUT_S),
    ]


def _attempt(
    scenario: Path, final: Path, log_level: str, stop: Callable[[], bool]
) -> tuple[int, bool]:
    """One run of the launcher into a fresh folder, moved to ``final`` when it has exited:
    (its exit code, whether it was stopped).  When ``stop()`` turns true (the worker is
    closing, the task is no longer wanted), the launcher gets SIGINT."""
    work = final.with_name(f".{final.name}.{uuid.uuid4().hex[:8]}")
    work.mkdir(parents=True)
    with open(work / "launcher.out", "w", encoding="utf-8") as f:
        # its own session (signals to the worker's group do not reach it), SIGINT when the
        # worker dies, and SIGINT's default disposition (a local worker ignores it,
        # ``engine.open_client``; the launcher stops on it)
        proc = spawn(
            launch_argv(scenario, work, log_level), stdout=f, stderr=subprocess.STDOUT,
            deathsig=signal.SIGINT, default_sigint=True,
        )  # fmt: skip
        try:
            stopped = False
            while True:
                try:
                    rc = proc.wait(timeout=POLL_S)
                    break
                except subprocess.TimeoutExpired:
                    if not stopped and stop():
                        stopped = True
                        os.kill(proc.pid, signal.SIGINT)  # stops its children in order
        except BaseException:
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGINT)  # the launcher stops its children in order
            proc.wait()
            raise
    if final.exists():
        shutil.rmtree(final)  # an earlier attempt of this task (a rescheduled one)
    work.rename(final)
    return rc, stopped


def run_launch(
    sw: SweepDef,
    lc: Launch,
    out: Path,
    verify: bool = True,
    retries: int = 1,
    log_level: str = "WARNING",
    stop: Callable[[], bool] = lambda: False,
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run one launch through the processes; returns its rows and its outcome (as a dict).
    ``verify``: each robot is also run in process (``inproc_dev``); ``stop``: polled while
    the launcher runs, true to stop it (no retry then) — and then :class:`LaunchStopped` is
    raised instead of returning the partial rows."""
    oc = LaunchOutcome(lc.id, lc.n)
    t0 = time.monotonic()
    scenario = out / "scenarios" / f"{lc.id}.toml"
    run_dir = out / "launches" / lc.id
    try:
        scenario.parent.mkdir(parents=True, exist_ok=True)
        tmp = scenario.with_name(f".{scenario.name}.{uuid.uuid4().hex[:8]}")
        tmp.write_text(to_toml(scenario_doc(sw, lc)))
        os.replace(tmp, scenario)
        while oc.attempts <= retries:
            oc.attempts += 1
            oc.rc, stopped = _attempt(scenario, run_dir, log_level, stop)
            if stopped or stop():
                raise LaunchStopped(
                    f"launch {lc.id} stopped (attempt {oc.attempts}, exit {oc.rc}): "
                    "the worker is closing or the task is no longer wanted"
                )
            _, oc.ticks_s, oc.failures = read_result(run_dir)
            if oc.rc == 0 or oc.attempts > retries:
                break
            # keep the failed attempt's folder (its launch.log says why), then retry
            kept = run_dir.with_name(f"{lc.id}.attempt{oc.attempts}")
            if kept.exists():
                shutil.rmtree(kept)
            run_dir.rename(kept)
            oc.retried.append(
                {"rc": oc.rc, "failures": list(oc.failures), "folder": relative(kept, out)}
            )
        oc.wall_s = time.monotonic() - t0
        rows = analyze_launch(sw, lc, run_dir, oc, out, verify, scenario)
    except LaunchStopped:
        raise  # a stopped launch is never a result
    except Exception as e:  # a broken launch or log must not stop the sweep
        oc.error = f"{type(e).__name__}: {e}"
        oc.wall_s = time.monotonic() - t0
        rows = [failed_row(c, f"sweep: {oc.error}", run_dir, out) for c in lc.cases]
    return rows, asdict(oc)


__all__ = [
    "READY_TIMEOUT_S",
    "LaunchOutcome",
    "LaunchStopped",
    "launch_argv",
    "read_result",
    "run_launch",
]
