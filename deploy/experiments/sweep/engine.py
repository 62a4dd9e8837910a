"""Where a sweep's tasks run: a Dask ``distributed`` cluster.

:func:`open_client` gives a client of a local cluster sized to the machine (one process
worker per core: the cells are pure Python and hold the GIL) or of a running
cluster (``--cluster tcp://host:port`` of a ``dask scheduler``, its ``dask worker`` processes
on any host that can reach it).  :func:`run_tasks` submits the tasks and hands each result to
the caller as it arrives (``distributed.as_completed``).

Why Dask (``distributed``) and not Ray or a home-made pool: it is pure pip with a small
footprint (no object store or raylet daemons, no bundled binaries); ``LocalCluster`` gives
process workers on one machine with no setup, and the same code drives a real cluster over
plain TCP across hosts (``dask scheduler`` / ``dask worker``, nothing else to install or
open); ``Client.as_completed`` streams results back in completion order; a worker that dies
has its tasks rescheduled on the others by the scheduler (the tasks here are idempotent, see
``cells`` and ``launches``).  The home-made runner it replaces had none of the last two.

The tasks are module-level functions of this package (:func:`cells_task`,
:func:`launch_task`), so every worker must have zentrack installed (the same version); the
results are plain rows.  An in-process task needs nothing else on the worker; a
through-processes task (and ``--logs``) writes into the sweep folder, which must then be the
same path on every worker (one machine, or a shared file system).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from zentrack.deploy.bytecode import compile_own
from zentrack.deploy.experiments.sweep.cells import run_cells
from zentrack.deploy.experiments.sweep.grid import Case, Launch
from zentrack.deploy.experiments.sweep.launches import run_launch
from zentrack.deploy.experiments.sweep.spec import SweepDef, SweepError

if TYPE_CHECKING:
    from distributed import Client

#: seconds to wait for a running cluster's scheduler (and for --workers N to connect)
CONNECT_TIMEOUT_S = 60
#: seconds an interrupted sweep waits for its running in-process tasks (a batch of cells, a
#: few seconds) to finish and be journaled; a second Ctrl-C stops at once
DRAIN_S = 60
#: the resource a local worker has one of: a task that computes takes it, a cross-check
#: launch (which mostly waits on its subprocess while that starts its processes) does not
CPU = "cpu"
#: the other resource a local worker has one of: a task that waits on a subprocess (a
#: cross-check launch) takes it, so a worker runs at most one launch beside its computing
#: task and a launch never takes the thread a batch of cells would run on
LAUNCH = "launch"


@contextlib.contextmanager
def open_client(cluster: str | None = None, workers: int | None = None) -> Iterator[Client]:
    """A Dask client: of the running cluster at ``cluster`` (``tcp://host:port``; with
    ``workers``, once that many workers are connected), or of a local cluster of ``workers``
    process workers (default: the core count), closed at the end.  A local worker has two
    threads, one :data:`CPU` and one :data:`LAUNCH`: one computing task at a time, and beside
    it one task that waits on a subprocess (a cross-check launch), so the cells go on while
    the launcher starts its processes.  A running cluster's workers are used as they are.

    A local cluster's workers are started with multiprocessing's *spawn*: a script that opens
    one needs the usual ``if __name__ == "__main__":`` guard (``zentrack`` has it).  They
    ignore SIGINT (:func:`_sigint_ignored`): a Ctrl-C on the terminal reaches the whole
    process group, and it is the client's to act on (:func:`run_tasks`), not theirs to die
    of; they end when the client closes them (or dies: distributed's parent watch)."""
    from distributed import Client, LocalCluster

    if cluster:
        try:
            client = Client(cluster, timeout=CONNECT_TIMEOUT_S)
        except OSError as e:
            raise SweepError(f"--cluster {cluster}: cannot reach the scheduler: {e}") from None
        with client:
            if workers:
                client.wait_for_workers(workers, timeout=CONNECT_TIMEOUT_S)
            yield client
        return
    n = workers or os.cpu_count() or 1
    compile_own()  # before the workers import zentrack (deploy/bytecode.py)
    with _sigint_ignored():  # inherited by the workers (and their nanny's restarts)
        lc = LocalCluster(
            n_workers=n,
            threads_per_worker=2,
            resources={CPU: 1, LAUNCH: 1},
            processes=True,
            dashboard_address=None,
            # a task's error comes back through its future; what the workers log themselves is
            # noise at the end (a heartbeat to a scheduler already closing after a Ctrl-C)
            silence_logs=logging.CRITICAL,
            host="127.0.0.1",
        )
    with lc, Client(lc) as client:
        yield client


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while the block runs (in the main thread; elsewhere nothing changes): the
    processes started meanwhile inherit it.  (A launcher a worker starts restores the default:
    ``launches._child_setup``.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def worker_count(client: Client) -> int:
    return len(client.scheduler_info(n_workers=-1).get("workers", {}))


#: a worker's states of a task that is no longer wanted (cancelled by the client — e.g. the
#: sweep was interrupted — released or forgotten by the scheduler)
UNWANTED = frozenset({"cancelled", "released", "forgotten"})


def worker_closing() -> bool:
    """Whether the current task should stop (False outside a worker): the worker running it
    is closing (the client went away, the cluster is shut down), or the task is no longer
    wanted — the worker's own state of the task's key (``Worker.state.tasks``, a dict look-up,
    cheap to poll) is one of :data:`UNWANTED`, as after ``client.cancel`` on a running cluster
    (whose workers outlive the sweep)."""
    try:
        from distributed import get_worker
        from distributed.core import Status

        w = get_worker()
        if w.status not in (Status.running, Status.paused):
            return True
        ts = w.state.tasks.get(w.get_current_task())
        return ts is None or ts.state in UNWANTED
    except (ImportError, ValueError, KeyError):
        return False


def worker_address() -> str:
    """The address of the worker running the current task ("local" outside a worker)."""
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return "local"


# ---------------------------------------------------------------------------------------------
# the tasks (run on the workers)
# ---------------------------------------------------------------------------------------------


def named(rows: list[dict[str, Any]], worker: str) -> list[dict[str, Any]]:
    """The rows, a failed row's note naming the worker it failed on (a plugin or a package
    missing on one worker of a cluster is then found)."""
    for r in rows:
        if r.get("status") == "failed":
            r["note"] = f"{r.get('note') or 'failed'} (on worker {worker})"
    return rows


def cells_task(
    sw: SweepDef, launch: str, seed: int, cases: list[Case], log_out: str | None
) -> dict[str, Any]:
    """In-process cells of one launch of the plan."""
    out = Path(log_out) if log_out else None
    w = worker_address()
    return {"worker": w, "rows": named(run_cells(sw, launch, seed, cases, out), w)}


def launch_task(sw: SweepDef, lc: Launch, out: str, verify: bool, retries: int) -> dict[str, Any]:
    """One launch through the processes."""
    rows, outcome = run_launch(sw, lc, Path(out), verify, retries, stop=worker_closing)
    w = worker_address()
    return {"worker": w, "rows": named(rows, w), "outcome": outcome}


# ---------------------------------------------------------------------------------------------
# submitting and gathering
# ---------------------------------------------------------------------------------------------


@dataclass
class Task:
    """One unit of work: ``kind`` (cells, check, launch), its id, the cells it covers."""

    kind: str
    id: str
    cases: list[Case]
    fn: Callable[..., dict[str, Any]]
    args: tuple[Any, ...]
    #: higher runs first (of the tasks submitted)
    priority: int = 0
    #: takes a worker's CPU (on a local cluster; see open_client)
    computes: bool = True
    #: short: if it is running when the sweep is interrupted, it is let finish (and journaled)
    drain: bool = False


def compute_resources(client: Client) -> dict[str, float] | None:
    """What a computing task asks of a worker: one :data:`CPU` on a local cluster of
    :func:`open_client` (whose workers have a second thread for waiting tasks), nothing on a
    running cluster (its workers are used as they are)."""
    return {CPU: 1} if client.cluster is not None else None


def wait_resources(client: Client) -> dict[str, float] | None:
    """What a task that waits on a subprocess asks of a worker: one :data:`LAUNCH` on a local
    cluster (its second thread), nothing on a running cluster."""
    return {LAUNCH: 1} if client.cluster is not None else None


def _erred_on(key: str, dask_scheduler: Any = None) -> list[str]:
    """(On the scheduler) the workers a task raised on."""
    ts = dask_scheduler.tasks.get(key)
    return sorted(ts.erred_on or ()) if ts is not None else []


def _executing(dask_worker: Any = None) -> list[str]:
    """(On a worker) the keys of the tasks it is running now."""
    return [k for k, ts in dask_worker.state.tasks.items() if ts.state == "executing"]


def erred_on(client: Client, key: object) -> str:
    """The worker(s) a task raised on, as text ("?" when the scheduler does not say)."""
    try:
        return ", ".join(client.run_on_scheduler(_erred_on, key)) or "?"
    except Exception:
        return "?"


def running_keys(client: Client) -> set[str]:
    """The keys of the tasks the workers are running now (none known: empty)."""
    try:
        return {k for keys in client.run(_executing, on_error="ignore").values() for k in keys}
    except Exception:
        return set()


def run_tasks(
    client: Client,
    tasks: list[Task],
    on_done: Callable[[Task, dict[str, Any] | None, str | None], None],
    say: Callable[[str], None] = lambda line: None,
    drain_s: float = DRAIN_S,
) -> None:
    """Run ``tasks`` on the cluster; ``on_done(task, result, error)`` as each one ends (in
    the caller's thread; an error names the worker it raised on).  Every task is submitted
    at the start (``priority`` orders them, the resources bound what runs at once).

    A KeyboardInterrupt: every task that had ended is handed over; the ``drain`` tasks that
    are running are let finish (at most ``drain_s``; ``say`` tells it) and handed over too;
    everything else is cancelled (a running launch stops its launcher: ``worker_closing``);
    then the KeyboardInterrupt goes on.  A second one while draining stops at once."""
    from distributed import Future, as_completed

    run = uuid.uuid4().hex[:8]
    cpu, wait = compute_resources(client), wait_resources(client)
    futures: dict[Future, Task] = {}
    handed: set[Future] = set()

    def submit(t: Task) -> Future:
        fut = client.submit(
            t.fn,
            *t.args,
            key=f"zentrack-{t.kind}-{t.id}-{run}",
            pure=False,
            priority=t.priority,
            resources=cpu if t.computes else wait,
        )
        futures[fut] = t
        return fut

    def hand(fut: Future) -> None:
        handed.add(fut)
        t = futures[fut]
        try:
            res = fut.result()
        except Exception as e:
            on_done(t, None, f"on worker {erred_on(client, fut.key)}: {type(e).__name__}: {e}")
        else:
            on_done(t, res, None)

    ac = as_completed([submit(t) for t in tasks])
    try:
        try:
            for fut in ac:
                hand(fut)
        except KeyboardInterrupt:
            for fut in [f for f in futures if f.done() and f not in handed]:
                if fut.status in ("finished", "error"):
                    hand(fut)
            running = running_keys(client)
            left = [f for f in futures if f not in handed]
            keep = [f for f in left if futures[f].drain and f.key in running]
            client.cancel([f for f in left if f not in keep])
            if keep:
                say(
                    f"interrupted: finishing the {len(keep)} in-process tasks running "
                    "(Ctrl-C again to stop now)"
                )
                with contextlib.suppress(TimeoutError):
                    for fut in as_completed(keep, timeout=drain_s):
                        hand(fut)
            raise
    finally:
        left = [f for f in futures if not f.done()]
        if left:
            client.cancel(left)


__all__ = [
    "Task",
    "cells_task",
    "compute_resources",
    "erred_on",
    "launch_task",
    "named",
    "open_client",
    "run_tasks",
    "running_keys",
    "wait_resources",
    "worker_address",
    "worker_count",
]
