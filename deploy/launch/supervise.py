"""Process supervision for ``zentrack launch``: spawn, watch, escalate, sweep.

Nothing here knows what a scenario or a robot is.  A :class:`Child` is a command line with a
label; the :class:`Supervisor` starts it in its own process group (SIGTERM to it if the
launcher dies, Linux ``PR_SET_PDEATHSIG``), copies its output line by line to the run's log,
and turns what happens into typed events on one queue — :class:`Ready` (the child printed
``ZENTRACK_READY``), :class:`Exited`, :class:`Signalled` (SIGINT/SIGTERM to the launcher) — that
the orchestration (``deploy/launch/launcher.py``) consumes with :meth:`Supervisor.next_event`.  Other
parts of the launcher post their own events (:class:`Alive`, :class:`StartDue`,
:class:`RobotDone`) on the same queue, so the run has one loop.

Stopping is an escalation, waited on exit events (no polling): SIGINT → grace → SIGTERM →
grace → SIGUSR1 (every component dumps its threads' stacks from C, without the GIL — so the
log shows where a process that ignored both signals is stuck) → SIGKILL;
:meth:`Supervisor.sweep` kills any process group still there at the end.

The lifecycle exists once, here, for every process zentrack starts and stops — the launcher's
children (:class:`Supervisor`), certify's controller commands (deploy/tools/certify.py), the
sweeps' launchers (deploy/experiments/sweep/launches.py) and the benchmarks' processes
(bench/_common.py): :func:`spawn` (stdin closed, its own process group, the parent-death
signal), :func:`escalate` (each step a signal and a grace period, waited on exits), and
:func:`kill_groups` (the final sweep of process groups).  The restart policy and the hung
watchdog the launcher applies are in deploy/launch/policy.py.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from zentrack.components.common import SUMMARY_TAG, StopSignal, parse_summaries
from zentrack.components.router import READY_TAG
from zentrack.deploy.bytecode import compile_own

#: longest the main thread blocks at once (see next_event)
SLICE = 0.2
#: how long a child that ignored SIGINT and SIGTERM gets to write its stacks before SIGKILL
DUMP_WAIT = 1.0
#: the first line of a faulthandler dump ("Thread 0x…" / "Current thread 0x…")
_DUMP_HEAD = ("Thread 0x", "Current thread 0x")
PR_SET_PDEATHSIG = 1
P = TypeVar("P")
#: SIGINT → grace → SIGTERM → grace → SIGKILL: how every process zentrack started is stopped
ESCALATION = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)


def _load_prctl() -> Any:
    """libc's prctl, loaded here once (no dlopen between fork and exec); None off Linux."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _load_prctl()


def _preexec(
    deathsig: int | None, default_sigint: bool, cpus: tuple[int, ...] = ()
) -> Callable[[], None] | None:
    """preexec_fn: ``deathsig`` to the child when the thread that started it dies (Linux
    ``PR_SET_PDEATHSIG``), SIGINT's default disposition (``default_sigint``: a parent that
    ignores SIGINT must not pass that on to a child that stops on it) and the CPUs it may run
    on (``cpus``; empty: any); None: nothing to do."""
    prctl = _PRCTL if deathsig is not None else None
    if prctl is None and not default_sigint and not cpus:
        return None

    def preexec() -> None:
        if default_sigint:
            signal.signal(signal.SIGINT, signal.SIG_DFL)
        if prctl is not None:
            prctl(PR_SET_PDEATHSIG, int(deathsig or 0), 0, 0, 0)
        if cpus:
            with contextlib.suppress(OSError):  # a CPU gone (hotplug): it runs anywhere
                os.sched_setaffinity(0, cpus)

    return preexec


def spawn(
    argv: list[str],
    *,
    stdout: Any,
    stderr: Any,
    env: dict[str, str] | None = None,
    cwd: Path | str | None = None,
    deathsig: int | None = signal.SIGTERM,
    default_sigint: bool = False,
    text: bool = False,
    cpus: tuple[int, ...] = (),
) -> subprocess.Popen[Any]:
    """Start ``argv`` the one way zentrack starts a process: stdin closed, unbuffered Python
    output, its own session and process group (a signal to ours does not reach it; it is
    stopped with everything it started), and ``deathsig`` when the thread that started it dies
    (None: none), on ``cpus`` (empty: any).  zentrack's modules are byte-compiled first, once
    per process (deploy/bytecode.py).  Raises OSError when it cannot be started."""
    compile_own()
    env = {**(os.environ if env is None else env), "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        argv,
        stdin=subprocess.DEVNULL,
        stdout=stdout,
        stderr=stderr,
        env=env,
        cwd=cwd,
        text=text,
        bufsize=1 if text else -1,
        start_new_session=True,
        preexec_fn=_preexec(deathsig, default_sigint, cpus),
    )


def escalate(
    live: Callable[[], list[P]],
    send: Callable[[P, int], None],
    wait: Callable[[list[P], float], None],
    steps: tuple[tuple[int | None, float], ...],
    before: Callable[[int, list[P]], None] | None = None,
) -> list[P]:
    """Stop processes by escalation: per step, ``send`` its signal to each ``live()`` one
    (``None``: no signal, only wait) and ``wait`` at most its grace for them to exit, until
    none is left.  ``before(sig, alive)`` runs before a step's signal goes out.  Returns those
    that were still running after the first step (they needed more than it)."""
    needed: list[P] = []
    for i, (sig, grace) in enumerate(steps):
        alive = live()
        if not alive:
            break
        if i:
            needed += [p for p in alive if p not in needed]
        if sig is not None:
            if before is not None:
                before(sig, alive)
            for p in alive:
                send(p, sig)
        wait(alive, grace)
    return needed


def steps_of(grace: float, first: int | None = signal.SIGINT) -> tuple[tuple[int | None, float], ...]:
    """The escalation with one grace for every step: ``first`` (SIGINT; None: only wait), then
    SIGTERM, then SIGKILL."""
    return ((first, grace), (signal.SIGTERM, grace), (signal.SIGKILL, grace))


def signal_group(pgid: int, sig: int) -> None:
    """``sig`` to process group ``pgid`` (gone or not ours: nothing)."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, sig)


def kill_groups(pgids: list[int]) -> list[int]:
    """SIGKILL every process group of ``pgids`` still there (a group outlives its leader when
    the leader died first or backgrounded a child): the ones that were."""
    swept = []
    for pgid in pgids:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(pgid, signal.SIGKILL)
            swept.append(pgid)
    return swept


@dataclass
class Child:
    """One supervised process (or, with ``remote``, one that runs on another host: it has a
    token to wait for and nothing to start)."""

    label: str  # "r1/sim", "r1/fixed", "logger", "router"
    kind: str  # router | logger | trajectory | controller | sim | bridge
    argv: list[str]
    robot: str | None = None
    token: str | None = None  # liveliness key of the child once it is ready
    restart: bool = False
    start_at: float | None = None
    #: the host it runs on (a scenario's [hosts] name), None on a one-host run
    host: str | None = None
    remote: bool = False
    proc: subprocess.Popen[str] | None = None
    generation: int = 0
    restarts: int = 0
    rc: int | None = None
    signalled: bool = False  # we asked it to stop
    failed: str | None = None
    ready: threading.Event = field(default_factory=threading.Event)
    #: set when its output shows a stack dump (after SIGUSR1)
    dumped: threading.Event = field(default_factory=threading.Event)
    summaries: list[dict[str, Any]] = field(default_factory=list)
    pgids: list[int] = field(default_factory=list)
    #: a process serving several robots (``robots_per_process``): all of them and all their
    #: tokens (ready once every one is alive); else ``(robot,)`` and ``(token,)``
    robots: tuple[str, ...] = ()
    tokens: tuple[str, ...] = ()
    #: the CPUs it runs on (planner ``place``; empty: any)
    cpus: tuple[int, ...] = ()
    #: keys it puts on every tick of a running robot, and what it answers: per robot served,
    #: the input keys it needs together (a controller: pose and reference; a trajectory: the
    #: pose; none for a robot) — the hung-component watchdog's view (deploy/launch/policy.py
    #: ``Heartbeats``)
    outputs: tuple[str, ...] = ()
    inputs: tuple[tuple[str, ...], ...] = ()
    #: (exit, start) times of each restart (launcher clock, s since the launch began)
    restart_log: list[tuple[float, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.robots and self.robot is not None:
            self.robots = (self.robot,)
        if not self.tokens and self.token is not None:
            self.tokens = (self.token,)

    @property
    def running(self) -> bool:
        return self.proc is not None and self.rc is None

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None


# -- events ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Ready:
    child: Child


@dataclass(frozen=True)
class Exited:
    child: Child
    generation: int
    rc: int


@dataclass(frozen=True)
class Signalled:
    signum: int | None


@dataclass(frozen=True)
class Alive:
    """A liveliness token appeared (``alive``) or went away."""

    key: str
    alive: bool


@dataclass(frozen=True)
class StartDue:
    """A mid-run start (``start_at``) is due."""

    child: Child


@dataclass(frozen=True)
class RestartDue:
    """A crashed child's restart delay (its backoff) is over."""

    child: Child
    generation: int


@dataclass(frozen=True)
class Hung:
    """A child is alive but has put nothing on its output keys for too long."""

    child: Child
    generation: int
    detail: str


@dataclass(frozen=True)
class RobotDone:
    """A robot published its ``done`` Event (how a robot on another host is seen to end)."""

    robot: str


@dataclass(frozen=True)
class LinkEvent:
    """A robot on another host went silent or was heard again (an Event for the log)."""

    robot: str
    kind: str
    detail: str
    stamp: float


RunEvent = Ready | Exited | Signalled | Alive | StartDue | RestartDue | Hung | RobotDone | LinkEvent


class Output:
    """Prefixed, line-atomic output: every line to launch.log; to the terminal, errors (on
    stderr) always, ``show`` lines (the launcher's own) unless ``quiet``, every line (the
    children's too) with ``verbose``.  ``console``: where stdout lines go instead while a
    progress bar is drawn (deploy/launch/progress.py)."""

    def __init__(self, path: Path, quiet: bool = False, verbose: bool = False) -> None:
        self._f = open(path, "a", buffering=1, encoding="utf-8")  # noqa: SIM115
        self._quiet = quiet
        self._verbose = verbose
        self._lock = threading.Lock()
        self.console: Callable[[str], None] | None = None

    def line(self, label: str, text: str, show: bool = False, error: bool = False) -> None:
        """Write one line to launch.log, and to the terminal as the class says."""
        s = f"[{label}] {text.rstrip()}\n"
        with self._lock:
            self._f.write(s)
            if error:
                self._write(sys.stderr, s)
            elif self._verbose or (show and not self._quiet):
                if self.console is not None:
                    self.console(s)
                else:
                    self._write(sys.stdout, s)

    @staticmethod
    def _write(stream: Any, s: str) -> None:
        with contextlib.suppress(Exception):  # a closed terminal: no output, no crash
            stream.write(s)
            stream.flush()

    def close(self) -> None:
        with self._lock:
            self._f.close()


class Supervisor:
    """Starts children, reports what they do as events, stops them by escalation."""

    def __init__(
        self,
        out: Output,
        env: dict[str, str] | None = None,
        program: tuple[str, ...] = (sys.executable, "-m", "zentrack"),
    ) -> None:
        self.out = out
        #: what a child's ``argv`` is appended to
        self.program = program
        self.env = dict(os.environ if env is None else env)
        self.events: queue.Queue[RunEvent] = queue.Queue()
        self.children: list[Child] = []
        #: how many stop signals the launcher got, and the first one
        self.signals = 0
        self.stop_signum: int | None = None
        self._sig_r, self._sig_w = os.pipe()

    def say(self, text: str, detail: bool = False, error: bool = False) -> None:
        """A launcher line: on stdout unless ``--quiet``, ``detail`` lines only in launch.log
        (and with ``--verbose``), ``error`` lines also on stderr."""
        self.out.line("launch", text, show=not detail, error=error)

    def post(self, ev: RunEvent) -> None:
        self.events.put(ev)

    # -- processes ---------------------------------------------------------------------------

    def spawn(self, c: Child) -> None:
        """Start (or restart) a child; main thread only (PDEATHSIG is per thread)."""
        if c not in self.children:
            self.children.append(c)
        c.generation += 1
        c.rc = None
        c.signalled = False
        c.ready.clear()
        proc = spawn(
            [*self.program, *c.argv], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            env=self.env, text=True, cpus=c.cpus,
        )  # fmt: skip
        c.proc = proc
        c.pgids.append(proc.pid)
        on = f" on CPU {','.join(map(str, c.cpus))}" if c.cpus else ""
        self.say(f"started {c.label} (pid {proc.pid}{on}): zentrack {' '.join(c.argv)}",
                 detail=True)  # fmt: skip
        threading.Thread(
            target=self._pump, args=(c, proc, c.generation), daemon=True, name=f"pump-{c.label}"
        ).start()

    def _pump(self, c: Child, proc: subprocess.Popen[str], gen: int) -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            self.out.line(c.label, line)
            if line.startswith(READY_TAG):
                c.ready.set()
                self.post(Ready(c))
            elif SUMMARY_TAG in line:
                c.summaries.extend(parse_summaries(line))
            elif line.startswith(_DUMP_HEAD):
                c.dumped.set()
        rc = proc.wait()
        self.post(Exited(c, gen, rc))

    def signal_child(self, c: Child, sig: int) -> None:
        if c.running and c.proc is not None:
            c.signalled = True
            with contextlib.suppress(ProcessLookupError):
                os.kill(c.proc.pid, sig)

    def post_later(self, delay: float, ev: RunEvent) -> None:
        """Post ``ev`` in ``delay`` s (a daemon timer: a run that ends first never sees it)."""
        t = threading.Timer(delay, self.post, args=(ev,))
        t.daemon = True
        t.start()

    def ask_stacks(self, c: Child, proc: subprocess.Popen[str] | None) -> None:
        """SIGUSR1 to ``proc`` (``c``'s process): it writes every thread's stack, ``c.dumped``
        is set once its output shows them.  Not a stop signal: ``c.signalled`` stays."""
        c.dumped.clear()
        # Popen.send_signal does nothing once the process is reaped (no reused pid)
        if proc is not None:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(StopSignal.DUMP_SIGNAL)

    def kill_hung(self, c: Child) -> None:
        """A hung child: its stacks (SIGUSR1; a SIGSTOPped process cannot write them), then
        SIGKILL, from a thread (the event loop goes on).  Not a stop: its exit is a crash, and
        the restart rule applies."""
        proc = c.proc
        if proc is None:
            return

        def kill() -> None:
            self.ask_stacks(c, proc)
            c.dumped.wait(DUMP_WAIT)
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGKILL)

        threading.Thread(target=kill, daemon=True, name=f"kill-{c.label}").start()

    # -- signals to the launcher and the event loop --------------------------------------------

    @contextlib.contextmanager
    def signals_handled(self) -> Iterator[None]:
        """SIGINT/SIGTERM become :class:`Signalled` events for the duration."""
        threading.Thread(target=self._forward_signals, daemon=True, name="signals").start()
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            os.close(self._sig_w)  # the forwarding thread sees EOF and closes its end

    def _on_signal(self, signum: int, frame: Any) -> None:
        # runs in the main thread, possibly while it holds the queue's lock: take no lock,
        # only set flags and write a byte to a pipe; a helper thread forwards it to the queue
        self.signals += 1
        if self.stop_signum is None:
            self.stop_signum = signum
        with contextlib.suppress(OSError):
            os.write(self._sig_w, bytes([signum & 0xFF]))

    def _forward_signals(self) -> None:
        while True:
            try:
                data = os.read(self._sig_r, 64)
            except OSError:
                data = b""
            if not data:
                with contextlib.suppress(OSError):
                    os.close(self._sig_r)
                return
            self.post(Signalled(self.stop_signum))

    def next_event(self, deadline: float | None) -> RunEvent | None:
        """The next event, or None at the deadline.  Waits in bounded slices: CPython runs a
        signal handler only in the main thread, and only once it is back in the interpreter
        (the kernel may deliver the signal to another thread)."""
        while True:
            left = SLICE if deadline is None else min(SLICE, deadline - time.monotonic())
            if left <= 0:
                return None
            try:
                return self.events.get(timeout=left)
            except queue.Empty:
                continue

    # -- stopping ----------------------------------------------------------------------------

    def stop_children(
        self,
        children: list[Child],
        grace: float,
        on_exit: Callable[[Exited], None],
        on_other: Callable[[RunEvent], None] | None = None,
    ) -> list[str]:
        """SIGINT → grace → SIGTERM → grace → SIGKILL, waiting on exit events (no polling).
        Returns what went wrong (a child that needed more than SIGINT)."""

        def before(sig: int, alive: list[Child]) -> None:
            if sig == signal.SIGINT:
                return
            self.say(f"{signal.Signals(sig).name} to {[c.label for c in alive]}")
            for c in alive:
                c.failed = c.failed or f"{c.label} did not stop on SIGINT"
            if sig == signal.SIGKILL:
                self.say(f"stacks of {[c.label for c in alive]} (SIGUSR1) before SIGKILL:")
                for c in alive:
                    self.ask_stacks(c, c.proc)

                def dumping(c: Child) -> bool:
                    return c.running and not c.dumped.is_set()

                self._wait_exits(alive, DUMP_WAIT, on_exit, on_other, dumping)

        escalate(
            lambda: [c for c in children if c.running],
            self.signal_child,
            lambda alive, g: self._wait_exits(alive, 0.5 if self.signals > 1 else g, on_exit,
                                              on_other),
            steps_of(grace),
            before,
        )  # fmt: skip
        return [c.failed for c in children if c.failed]

    def _wait_exits(
        self,
        children: list[Child],
        timeout: float,
        on_exit: Callable[[Exited], None],
        on_other: Callable[[RunEvent], None] | None,
        waiting: Callable[[Child], bool] | None = None,
    ) -> None:
        """Handle events until no child is ``waiting`` (default: running) or the timeout;
        a signal to the launcher shortens the wait to half a second."""
        pending = waiting or (lambda c: c.running)
        deadline = time.monotonic() + timeout
        while any(pending(c) for c in children) and time.monotonic() < deadline:
            # a dump has no event of its own: wake in slices to see it
            ev = self.next_event(min(deadline, time.monotonic() + SLICE) if waiting else deadline)
            if isinstance(ev, Exited):
                on_exit(ev)
            elif isinstance(ev, Signalled):
                deadline = min(deadline, time.monotonic() + 0.5)
            elif ev is not None and on_other is not None:
                on_other(ev)

    def sweep(self) -> None:
        """Kill any process group of ours that is still there."""
        for c in self.children:
            for pgid in kill_groups(c.pgids):
                self.say(f"swept process group {pgid} ({c.label})")
            if c.proc is not None and c.proc.poll() is None:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    c.proc.wait(timeout=2)


__all__ = [
    "ESCALATION",
    "Alive",
    "Child",
    "Exited",
    "Hung",
    "LinkEvent",
    "Output",
    "Ready",
    "RestartDue",
    "RobotDone",
    "RunEvent",
    "Signalled",
    "StartDue",
    "Supervisor",
    "escalate",
    "kill_groups",
    "signal_group",
    "spawn",
    "steps_of",
]
