"""Running a sweep: each launch is one ``zentrack launch --lockstep`` subprocess, ``jobs`` at a
time (:class:`Runner`); its progress and outcome come from the launcher's ``result.json``
(:func:`read_result`), its rows from :func:`~zentrack.deploy.sweep.rows.analyze_launch`.
:func:`run_sweep` is the whole job: plan, run, analyse, write the outputs."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from zentrack.deploy.sweep.grid import Launch, check_plan, plan, plan_rows, scenario_doc, to_toml
from zentrack.deploy.sweep.outputs import SweepResult, host_info, sweep_meta, write_outputs
from zentrack.deploy.sweep.progress import Progress
from zentrack.deploy.sweep.rows import analyze_launch, failed_row, relative
from zentrack.deploy.sweep.spec import SweepDef

#: how often a running launch's ``result.json`` is read for the progress bar (s)
POLL_S = 0.5
#: the launcher's --ready-timeout: a loaded machine starts many processes slowly (s)
READY_TIMEOUT_S = 180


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


class Runner:
    """Runs the launches (``zentrack launch`` subprocesses), ``jobs`` at a time."""

    def __init__(
        self,
        sw: SweepDef,
        launches: list[Launch],
        out: Path,
        jobs: int,
        progress: Progress,
        retries: int = 1,
        verify: bool = True,
        log_level: str = "WARNING",
    ) -> None:
        self.sw = sw
        self.launches = launches
        self.out = out
        self.jobs = max(1, jobs)
        self.progress = progress
        self.retries = retries
        self.verify = verify
        self.log_level = log_level
        self.stopping = threading.Event()
        self._procs: dict[str, subprocess.Popen[bytes]] = {}
        self._lock = threading.Lock()
        self.outcomes: dict[str, LaunchOutcome] = {}
        self.rows: dict[str, list[dict[str, Any]]] = {}

    # -- one launch --------------------------------------------------------------------------

    def scenario_path(self, lc: Launch) -> Path:
        return self.out / "scenarios" / f"{lc.id}.toml"

    def run_dir(self, lc: Launch) -> Path:
        return self.out / "launches" / lc.id

    def _launch_once(self, lc: Launch, oc: LaunchOutcome) -> int:
        rd = self.run_dir(lc)
        if rd.exists():
            shutil.rmtree(rd)  # a stale folder from an earlier sweep into the same --out
        rd.mkdir(parents=True)
        argv = launch_argv(self.scenario_path(lc), rd, self.log_level)
        with open(rd / "launcher.out", "w", encoding="utf-8") as f:
            proc = subprocess.Popen(
                argv,
                stdin=subprocess.DEVNULL,
                stdout=f,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )
            with self._lock:
                self._procs[lc.id] = proc
            if self.stopping.is_set():
                self._interrupt(proc)
            while True:
                try:
                    rc = proc.wait(timeout=POLL_S)
                    break
                except subprocess.TimeoutExpired:
                    n, _, _ = read_result(rd)
                    self.progress.set(lc.id, n)
                    self.progress.draw()
            with self._lock:
                self._procs.pop(lc.id, None)
        _, oc.ticks_s, oc.failures = read_result(rd)
        return rc

    def do_launch(self, lc: Launch) -> LaunchOutcome:
        oc = LaunchOutcome(lc.id, lc.n)
        self.outcomes[lc.id] = oc
        t0 = time.monotonic()
        try:
            while not self.stopping.is_set() and oc.attempts <= self.retries:
                oc.attempts += 1
                oc.rc = self._launch_once(lc, oc)
                if oc.rc == 0 or self.stopping.is_set() or oc.attempts > self.retries:
                    break
                # keep the failed attempt's folder (its launch.log says why), then retry
                kept = self.run_dir(lc).with_name(f"{lc.id}.attempt{oc.attempts}")
                if kept.exists():
                    shutil.rmtree(kept)
                self.run_dir(lc).rename(kept)
                oc.retried.append(
                    {"rc": oc.rc, "failures": list(oc.failures), "folder": relative(kept, self.out)}
                )
            oc.wall_s = time.monotonic() - t0
            if oc.rc is not None:
                self.rows[lc.id] = analyze_launch(
                    self.sw,
                    lc,
                    self.run_dir(lc),
                    oc,
                    self.out,
                    self.verify,
                    self.scenario_path(lc),
                )
        except Exception as e:  # a broken launch or log must not stop the sweep
            oc.error = f"{type(e).__name__}: {e}"
            oc.wall_s = time.monotonic() - t0
            self.rows[lc.id] = [
                failed_row(c, f"sweep: {oc.error}", self.run_dir(lc), self.out) for c in lc.cases
            ]
        note = f"{lc.id}: exit {oc.rc}, {oc.wall_s:.1f} s" + (
            f" ({oc.attempts} attempts)" if oc.attempts > 1 else ""
        )
        self.progress.launch_done(lc.id, lc.n, note)
        return oc

    # -- all of them --------------------------------------------------------------------------

    def _interrupt(self, proc: subprocess.Popen[bytes]) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGINT)  # the launcher stops its children in order

    def stop(self) -> None:
        self.stopping.set()
        with self._lock:
            procs = list(self._procs.values())
        for p in procs:
            self._interrupt(p)

    def run(self) -> None:
        (self.out / "scenarios").mkdir(parents=True, exist_ok=True)
        for lc in self.launches:
            self.scenario_path(lc).write_text(to_toml(scenario_doc(self.sw, lc)))
        pending = list(self.launches)
        futures: set[Future[LaunchOutcome]] = set()
        with ThreadPoolExecutor(max_workers=self.jobs, thread_name_prefix="launch") as ex:
            while pending or futures:
                while pending and len(futures) < self.jobs and not self.stopping.is_set():
                    futures.add(ex.submit(self.do_launch, pending.pop(0)))
                if not futures:
                    break
                done, futures = wait(futures, timeout=POLL_S, return_when=FIRST_COMPLETED)
                for f in done:
                    f.result()
                self.progress.draw()
        for lc in pending:  # never started (interrupted)
            self.outcomes[lc.id] = LaunchOutcome(lc.id, lc.n, error="not started (interrupted)")
            self.rows[lc.id] = [
                failed_row(c, "not started (interrupted)", self.run_dir(lc), self.out)
                for c in lc.cases
            ]


def run_sweep(
    sw: SweepDef,
    out: Path,
    jobs: int | None = None,
    progress: bool = True,
    verify: bool = True,
    retries: int = 1,
    source: Path | None = None,
    raw: dict[str, Any] | None = None,
    argv: list[str] | None = None,
) -> SweepResult:
    """Plan, run and analyse a sweep into ``out``; returns the rows and the meta.

    Installs SIGINT/SIGTERM handlers when called from the main thread: an interrupt stops
    every running launch in order (the launcher's own shutdown) and writes what was done."""
    launches = plan(sw)
    check_plan(sw, launches)
    out.mkdir(parents=True, exist_ok=True)
    if source is not None:
        shutil.copyfile(source, out / "sweep.toml")
    elif raw is not None:
        (out / "sweep.toml").write_text(
            "# the sweep definition as run (overrides applied)\n" + to_toml(raw)
        )
    (out / "plan.json").write_text(json.dumps(plan_rows(launches), indent=1) + "\n")
    jobs = jobs or os.cpu_count() or 1
    prog = Progress(sw.n_runs, len(launches), enabled=progress)
    runner = Runner(sw, launches, out, jobs, prog, retries=retries, verify=verify)
    started = datetime.now().astimezone()
    t0 = time.monotonic()
    old: dict[int, Any] = {}
    interrupted = threading.Event()
    if threading.current_thread() is threading.main_thread():

        def on_signal(signum: int, frame: Any) -> None:
            interrupted.set()
            runner.stop()

        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        runner.run()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        prog.close()
    wall = time.monotonic() - t0
    rows = [r for lc in launches for r in runner.rows.get(lc.id, [])]
    rows.sort(key=lambda r: r["run"])
    meta = sweep_meta(
        sw,
        rows,
        launches=len(launches),
        launch_stats=[runner.outcomes[lc.id] for lc in launches if lc.id in runner.outcomes],
        jobs=jobs,
        wall_s=wall,
        started=started.isoformat(timespec="seconds"),
        interrupted=interrupted.is_set(),
        argv=argv,
        host=host_info(),
    )
    write_outputs(sw, rows, out, meta)
    return SweepResult(rows, meta, out, interrupted.is_set())


__all__ = ["LaunchOutcome", "Runner", "launch_argv", "read_result", "run_sweep"]
