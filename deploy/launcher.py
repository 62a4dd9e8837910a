"""``zentrack launch deploy/<scenario>.toml [--realtime|--lockstep] [--out DIR] [--set k=v …]``.

Starts every process of a scenario on one Zenoh network and runs it to the end:

1. the run folder (default ``runs/<scenario>-<YYYYmmdd-HHMMSS>/``): ``scenario.toml`` (the copy),
   ``scenario.json`` (resolved: overrides and timing applied; what every child reads),
   ``metadata.json``, ``run.mcap``, ``launch.log`` (every child's output, prefixed
   ``[r1/sim] …``, also on stdout) and ``summaries.json`` (the children's summary lines);
2. ONE Zenoh router (its own process, a free loopback port, scouting off); every other child
   is a client of it;
3. the logger, then every robot's trajectory and controllers; it waits (liveliness) until each
   one is alive, then starts the robots (``sim``, or ``bridge ros2``), waits for them, puts the
   scheduled switches (lockstep: all at once, pre-stamped, so the run is deterministic;
   realtime: when the robot's pose stamp passes the tick before ``t``), and declares its own
   token, the robots' start signal;
4. when every robot is done: SIGINT to controllers and trajectories, then the logger (it drains
   until the others' tokens are gone), then the router.  Ctrl-C/SIGTERM: the same order, each
   child SIGINT → SIGTERM → SIGKILL after a grace period; children run in their own process
   groups and get SIGTERM if the launcher dies; a final sweep kills any group still there.

A crashed component whose scenario entry says ``restart = true`` is restarted (at most
``MAX_RESTARTS`` times); one that is not restarted is reported and the run goes on (the
robot's safety layer handles a missing controller), except the router, without which the run
stops.  The logger is always restarted, into ``run.<n>.mcap`` (its loss never stops the
robots).  Every unexpected exit and every restart is also an Event in the log (``failed``,
``restarted``; source ``launcher/launcher``, on the robot's ``event`` key, or every robot's).

``--secure`` (or ``secure = true`` in the scenario): a :class:`SecurityPlan` for the run (every
controller of every robot listed), the router started with its ACL config, every child with
its own identity's client config (``--zenoh-config``, a file path: no secret on a command line)
and a scrubbed environment, the launcher's session as ``operator``; the credentials are deleted
when the run ends (docs/security.md).  Exit status: 0 when every component ended well, 1 if one failed,
2 for a bad scenario or flag, 128+signal when interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import json
import os
import queue
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from zentrack.components.common import SUMMARY_TAG, parse_summaries
from zentrack.components.router import READY_TAG
from zentrack.control.spec import n_ticks
from zentrack.deploy.scenario import Scenario, ScenarioError, load_scenario, scenario_to_dict
from zentrack.messages.wire import Event, Keys, Pose, Select, alive_all, decode, run_alive

MAX_RESTARTS = 3
#: SIGINT → (grace) → SIGTERM → (grace) → SIGKILL
GRACE = 5.0
LOGGER_GRACE = 20.0
LAUNCHER_NAME = "launcher"
#: longest the main thread blocks at once (see next_event)
SLICE = 0.2
LOGGER_NAME = "logger"
PR_SET_PDEATHSIG = 1


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago on ``host``."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def _pdeathsig_preexec() -> Callable[[], None] | None:
    """preexec_fn: SIGTERM the child if the launcher dies (Linux); None elsewhere."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None

    def preexec() -> None:
        prctl(PR_SET_PDEATHSIG, signal.SIGTERM)

    return preexec


_PREEXEC = _pdeathsig_preexec()


# ---------------------------------------------------------------------------------------------
# children
# ---------------------------------------------------------------------------------------------


@dataclass
class Child:
    label: str  # "r1/sim", "r1/fixed", "logger", "router"
    kind: str  # router | logger | trajectory | controller | sim | bridge
    argv: list[str]
    robot: str | None = None
    token: str | None = None  # liveliness key of the child once it is ready
    restart: bool = False
    start_at: float | None = None
    proc: subprocess.Popen | None = None
    generation: int = 0
    restarts: int = 0
    rc: int | None = None
    signalled: bool = False  # we asked it to stop
    failed: str | None = None
    ready: threading.Event = field(default_factory=threading.Event)
    summaries: list[dict[str, Any]] = field(default_factory=list)
    pgids: list[int] = field(default_factory=list)

    @property
    def running(self) -> bool:
        return self.proc is not None and self.rc is None


class Output:
    """Prefixed, line-atomic output to launch.log and stdout."""

    def __init__(self, path: Path, quiet: bool = False) -> None:
        self._f = open(path, "a", buffering=1, encoding="utf-8")  # noqa: SIM115
        self._quiet = quiet
        self._lock = threading.Lock()

    def line(self, label: str, text: str, show: bool = False) -> None:
        """Write one line; with ``quiet``, only ``show`` lines also reach stdout."""
        s = f"[{label}] {text.rstrip()}\n"
        with self._lock:
            self._f.write(s)
            if not self._quiet or show:
                with contextlib.suppress(Exception):
                    sys.stdout.write(s)
                    sys.stdout.flush()

    def close(self) -> None:
        with self._lock:
            self._f.close()


# ---------------------------------------------------------------------------------------------
# the launcher
# ---------------------------------------------------------------------------------------------


class Launcher:
    def __init__(
        self, sc: Scenario, run_dir: Path, args: argparse.Namespace, source: Path | None
    ) -> None:
        self.sc = sc
        self.run_dir = run_dir
        self.args = args
        self.source = source
        self.prefix = sc.prefix
        self.out = Output(run_dir / "launch.log", quiet=getattr(args, "quiet", False))
        self.events: queue.Queue[tuple[Any, ...]] = queue.Queue()
        self.children: list[Child] = []
        self.signals = 0
        self.stop_signum: int | None = None
        self.session: Any = None
        self.watch: Any = None
        self.endpoint = ""
        self.failures: list[str] = []
        #: a failure the run cannot go on without (the router): stop everything
        self.abort = False
        #: --secure: the run's credentials and ACL (components/security.py)
        self.secure = bool(getattr(args, "secure", False) or sc.secure)
        self.plan: Any = None
        self._t_go: float | None = None
        self._event_pubs: dict[str, Any] = {}
        #: launcher Events waiting for a logger to record them (robot, kind, detail, stamp)
        self._pending_events: list[tuple[str, str, str, float]] = []
        #: set when the logger process exits: its token may still look alive for a moment, so
        #: Events wait until a (restarted) logger declares its token again
        self._logger_down = False
        self._token: Any = None
        self._pose_subs: list[Any] = []
        self._select_pubs: dict[str, Any] = {}
        self._pending_switches: dict[str, list[tuple[float, str]]] = {}
        self._pending_starts: dict[str, list[Child]] = {}
        self._sched_lock = threading.Lock()
        self._sig_r, self._sig_w = os.pipe()

    # -- output and processes --------------------------------------------------------------

    def say(self, text: str, detail: bool = False) -> None:
        """A launcher line; ``detail`` lines go to launch.log only when ``--quiet``."""
        self.out.line("launch", text, show=not detail)

    def common(self, robot: str | None, name: str) -> list[str]:
        a = [
            "--prefix",
            self.prefix,
            "--name",
            name,
            "--mode",
            "client",
            "--connect",
            self.endpoint,
            "--timing",
            self.sc.timing,
            "--log-level",
            self.args.log_level,
        ]
        return (["--robot", robot] if robot else []) + a

    def auth(self, role: str, robot: str | None = None, name: str | None = None) -> list[str]:
        """``--secure``: the identity's client config (a file path; the password is inside)."""
        if self.plan is None:
            return []
        return ["--zenoh-config", str(self.plan.client_config_path(role, robot, name))]

    def spawn(self, c: Child) -> None:
        """Start (or restart) a child; main thread only (PDEATHSIG is per thread)."""
        c.generation += 1
        c.rc = None
        c.signalled = False
        c.ready.clear()
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        if self.secure:  # no RUST_LOG (Zenoh would print its config, password included)
            from zentrack.components.security import scrub_env

            env = {**scrub_env(os.environ), "PYTHONUNBUFFERED": "1"}
        proc = subprocess.Popen(
            [sys.executable, "-m", "zentrack", *c.argv],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            env=env,
            start_new_session=True,
            preexec_fn=_PREEXEC,
        )
        c.proc = proc
        c.pgids.append(proc.pid)
        self.say(f"started {c.label} (pid {proc.pid}): zentrack {' '.join(c.argv)}", detail=True)
        threading.Thread(
            target=self._pump, args=(c, proc, c.generation), daemon=True, name=f"pump-{c.label}"
        ).start()

    def _pump(self, c: Child, proc: subprocess.Popen, gen: int) -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            self.out.line(c.label, line)
            if line.startswith(READY_TAG):
                c.ready.set()
                self.events.put(("ready", c))
            elif SUMMARY_TAG in line:
                c.summaries.extend(parse_summaries(line))
        rc = proc.wait()
        self.events.put(("exit", c, gen, rc))

    def signal_child(self, c: Child, sig: int) -> None:
        if c.running and c.proc is not None:
            c.signalled = True
            with contextlib.suppress(ProcessLookupError):
                os.kill(c.proc.pid, sig)

    # -- main-loop helpers ------------------------------------------------------------------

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
            self.events.put(("signal", self.stop_signum))

    def next_event(self, deadline: float | None) -> tuple[Any, ...] | None:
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

    def handle_exit(self, c: Child, gen: int, rc: int, phase: str) -> None:
        if gen != c.generation:
            return
        if c.kind == "logger":
            self._logger_down = True
        c.rc = rc
        expected = c.signalled or (c.kind in ("sim", "bridge") and rc == 0)
        ok_rc = rc in (0, -signal.SIGINT, -signal.SIGTERM) if c.signalled else rc == 0
        if expected and ok_rc:
            self.say(f"{c.label} exited ({rc})", detail=True)
            return
        what = f"{c.label} exited with {rc}" + ("" if not c.signalled else " after a stop signal")
        if (
            phase != "stop"
            and c.restart
            and not c.signalled
            and c.restarts < MAX_RESTARTS
            and self.stop_signum is None
        ):
            c.restarts += 1
            self.say(f"{what}; restarting ({c.restarts}/{MAX_RESTARTS})")
            self.report(c, "failed", what)
            if c.kind == "logger":  # never overwrite what the killed one recorded
                i = c.argv.index("--out") + 1
                cut = c.argv[i]
                c.argv[i] = str(self.run_dir / f"run.{c.restarts}.mcap")
                self.say(
                    f"logger: recording goes on in {c.argv[i]}; {cut} was cut short "
                    f"(zentrack recover {cut} fixed.mcap)"
                )
            self.spawn(c)
            self.report(c, "restarted", f"{c.label} ({c.restarts}/{MAX_RESTARTS})")
            return
        c.failed = what
        self.failures.append(what)
        self.say(f"FAILED: {what}")
        if phase != "stop":
            self.report(c, "failed", what)
        if c.kind == "router" and phase != "stop":
            self.abort = True

    # -- launcher Events in the log ------------------------------------------------------------

    def report(self, c: Child, kind: str, detail: str) -> None:
        """An Event (source ``launcher/launcher``) on the child's robot's ``event`` key, or on
        every robot's for a run-level child; kept until a logger is alive to record it."""
        if self._t_go is not None and self.sc.timing == "realtime":
            stamp = max(0.0, time.monotonic() - self._t_go)
        else:
            stamp = 0.0
        robots = [c.robot] if c.robot else [r.name for r in self.sc.robots]
        self._pending_events += [(r, kind, detail, stamp) for r in robots]
        self._flush_events()

    def _flush_events(self) -> None:
        if self.session is None or self.watch is None or self._logger_down:
            return
        if run_alive(self.prefix, "logger", LOGGER_NAME) not in self.watch:
            return  # the logger is down: these wait for the restarted one
        from zentrack.components.common import SeqPublisher

        pending, self._pending_events = self._pending_events, []
        for robot, kind, detail, stamp in pending:
            pub = self._event_pubs.get(robot)
            if pub is None:
                pub = self._event_pubs[robot] = SeqPublisher(
                    self.session, Keys(robot, self.prefix).event
                )
            with contextlib.suppress(Exception):
                pub.put(
                    Event(
                        stamp=stamp,
                        seq=pub.next_seq(),
                        kind=kind,
                        detail=detail,
                        source=f"launcher/{LAUNCHER_NAME}",
                    )
                )

    def wait_ready(self, children: list[Child], timeout: float) -> bool:
        """Wait until each child is ready (router: its stdout line; others: liveliness)."""
        deadline = time.monotonic() + timeout
        while True:
            waiting = [c for c in children if not self._is_ready(c)]
            if not waiting:
                return True
            dead = [c for c in waiting if c.rc is not None and c.failed]
            if dead or self.stop_signum is not None:
                return False
            if time.monotonic() >= deadline:
                self.say(f"not ready after {timeout:.0f} s: {[c.label for c in waiting]}")
                return False
            # liveliness changes and child exits both post to the queue
            ev = self.next_event(min(deadline, time.monotonic() + 1.0))
            if ev is not None:
                self.dispatch(ev, "start")

    def _is_ready(self, c: Child) -> bool:
        if c.token is None:
            return c.ready.is_set()
        return self.watch is not None and c.token in self.watch

    def dispatch(self, ev: tuple[Any, ...], phase: str) -> None:
        kind = ev[0]
        if kind == "exit":
            self.handle_exit(ev[1], ev[2], ev[3], phase)
        elif kind == "start" and self.stop_signum is None:
            c = ev[1]
            if c.proc is None:
                self.say(f"mid-run start of {c.label} (start_at = {c.start_at:g} s)")
                self.spawn(c)
        elif kind == "alive" and ev[2]:
            if ev[1] == run_alive(self.prefix, "logger", LOGGER_NAME):
                self._logger_down = False
            if self._pending_events:
                self._flush_events()  # a (restarted) logger is there: record what happened
        # "signal" only wakes the loop

    # -- building the children ---------------------------------------------------------------

    def router_child(self) -> Child:
        argv = ["router", "--listen", self.endpoint, "--log-level", self.args.log_level]
        if self.plan is not None:
            argv += ["--zenoh-config", str(self.plan.router_config_path)]
        return Child("router", "router", argv)

    def build(self) -> tuple[Child, list[Child], list[Child]]:
        rd = self.run_dir
        scen = str(rd / "scenario.json")
        logger_argv = [
            "logger",
            "--out",
            str(rd / "run.mcap"),
            "--metadata-json",
            str(rd / "metadata.json"),
            *self.common(None, LOGGER_NAME),
            *self.auth("logger"),
        ]
        logger = Child(
            LOGGER_NAME,
            "logger",
            logger_argv,
            token=run_alive(self.prefix, "logger", LOGGER_NAME),
            restart=True,
        )
        workers: list[Child] = []
        robots: list[Child] = []
        for r in self.sc.robots:
            keys = Keys(r.name, self.prefix)
            traj = Child(
                f"{r.name}/trajectory",
                "trajectory",
                [
                    "trajectory",
                    "--scenario",
                    scen,
                    *self.common(r.name, r.name),
                    *self.auth("trajectory", r.name),
                ],
                robot=r.name,
                token=keys.alive("trajectory", r.name),
                restart=r.trajectory_restart,
            )
            workers.append(traj)
            wait_for = [traj.token, logger.token, run_alive(self.prefix, "launcher", LAUNCHER_NAME)]
            for c in r.controllers:
                ch = Child(
                    f"{r.name}/{c.name}",
                    "controller",
                    [
                        "controller",
                        "--scenario",
                        scen,
                        "--controller-name",
                        c.name,
                        "--law",
                        c.law,
                        *self.common(r.name, c.name),
                        *self.auth("controller", r.name, c.name),
                    ],
                    robot=r.name,
                    token=keys.alive_controller(c.name),
                    restart=c.restart,
                    start_at=c.start_at,
                )
                workers.append(ch)
                if c.start_at is None:
                    wait_for.append(ch.token)
            waits = [a for k in wait_for for a in ("--wait-for", k)]
            if self.sc.timing == "lockstep" and r.switches:  # pre-stamped, see arm_schedule
                waits += ["--expect-selects", str(len(r.switches))]
            if r.backend == "sim":
                argv = ["sim", "--scenario", scen, *self.common(r.name, r.name)]
                argv += [*self.auth("robot", r.name), *waits]
                robots.append(
                    Child(
                        f"{r.name}/sim",
                        "sim",
                        argv,
                        robot=r.name,
                        token=keys.alive("sim", r.name),
                        restart=r.restart,
                    )
                )
            else:
                argv = [
                    "bridge",
                    r.backend,
                    "--scenario",
                    scen,
                    *self.common(r.name, r.name),
                    *self.auth("robot", r.name),
                    *waits,
                ]
                robots.append(
                    Child(
                        f"{r.name}/bridge",
                        "bridge",
                        argv,
                        robot=r.name,
                        token=keys.alive("bridge", r.name),
                        restart=r.restart,
                    )
                )
        return logger, workers, robots

    # -- Zenoh side --------------------------------------------------------------------------

    def open_session(self) -> None:
        import zenoh

        from zentrack.components.node import LivenessWatch

        if self.plan is not None:  # the launcher is the run's operator
            conf = zenoh.Config.from_file(str(self.plan.client_config_path("operator")))
        else:
            conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps("client"))
        conf.insert_json5("connect/endpoints", json.dumps([self.endpoint]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(conf)
        logger_key = run_alive(self.prefix, "logger", LOGGER_NAME)
        self.watch = LivenessWatch(
            self.session,
            [alive_all(self.prefix), logger_key],
            lambda key, alive: self.events.put(("alive", key, alive)),
        )

    def arm_schedule(self, robots: list[Child], workers: list[Child]) -> None:
        """Scheduled switches and mid-run starts (see the module doc)."""
        from zentrack.components.common import SeqPublisher

        for r in self.sc.robots:
            keys = Keys(r.name, self.prefix)
            pub = SeqPublisher(self.session, keys.select)
            self._select_pubs[r.name] = pub
            sw = sorted((s.t, s.controller) for s in r.switches)
            if self.sc.timing == "lockstep":
                for t, name in sw:  # pre-stamped: the robot applies each at its tick
                    pub.put(Select(stamp=t, seq=pub.next_seq(), controller=name))
                if sw:
                    self.say(f"{r.name}: {len(sw)} switches scheduled (pre-stamped)")
                sw = []
            starts = [c for c in workers if c.robot == r.name and c.start_at is not None]
            self._pending_switches[r.name] = sw
            self._pending_starts[r.name] = sorted(starts, key=lambda c: c.start_at)
            if sw or starts:
                cb = self._pose_callback(r.name)
                self._pose_subs.append(self.session.declare_subscriber(keys.pose, cb))

    def _pose_callback(self, robot: str) -> Callable[[Any], None]:
        T = self.sc.T

        def on_pose(sample: Any) -> None:
            try:
                stamp = decode(Pose, sample.payload.to_bytes()).stamp
            except ValueError:
                return
            with self._sched_lock:
                sw = self._pending_switches[robot]
                while sw and stamp >= sw[0][0] - T - 1e-9:
                    t, name = sw.pop(0)
                    pub = self._select_pubs[robot]
                    pub.put(Select(stamp=t, seq=pub.next_seq(), controller=name))
                st = self._pending_starts[robot]
                while st and stamp >= st[0].start_at - 1e-9:
                    self.events.put(("start", st.pop(0)))

        return on_pose

    def declare_go(self) -> None:
        self._token = self.session.liveliness().declare_token(
            run_alive(self.prefix, "launcher", LAUNCHER_NAME)
        )

    def close_session(self) -> None:
        for s in self._pose_subs:
            with contextlib.suppress(Exception):
                s.undeclare()
        if self._token is not None:
            with contextlib.suppress(Exception):
                self._token.undeclare()
            self._token = None
        if self.watch is not None:
            self.watch.undeclare()
        if self.session is not None:
            with contextlib.suppress(Exception):
                self.session.close()
            self.session = None

    # -- stopping ----------------------------------------------------------------------------

    def stop_children(self, children: list[Child], grace: float) -> None:
        """SIGINT → grace → SIGTERM → grace → SIGKILL, waiting on exit events (no polling)."""
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, grace), (signal.SIGKILL, grace)):
            alive = [c for c in children if c.running]
            if not alive:
                return
            if sig != signal.SIGINT:
                self.say(f"{signal.Signals(sig).name} to {[c.label for c in alive]}")
                for c in alive:
                    c.failed = c.failed or f"{c.label} did not stop on SIGINT"
            for c in alive:
                self.signal_child(c, sig)
            deadline = time.monotonic() + (0.5 if self.signals > 1 else wait)
            while any(c.running for c in alive) and time.monotonic() < deadline:
                ev = self.next_event(deadline)
                if ev is not None and ev[0] == "exit":
                    self.handle_exit(ev[1], ev[2], ev[3], "stop")
                elif ev is not None and ev[0] == "signal":
                    deadline = min(deadline, time.monotonic() + 0.5)
        for c in children:
            if c.failed and c.failed not in self.failures:
                self.failures.append(c.failed)

    def sweep(self) -> None:
        """Kill any process group of ours that is still there."""
        for c in self.children:
            for pgid in c.pgids:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(pgid, signal.SIGKILL)
                    self.say(f"swept process group {pgid} ({c.label})")
            if c.proc is not None and c.proc.poll() is None:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    c.proc.wait(timeout=2)

    # -- the run -----------------------------------------------------------------------------

    def run(self) -> int:
        threading.Thread(target=self._forward_signals, daemon=True, name="signals").start()
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            return self._run()
        finally:
            self.sweep()
            if self.plan is not None:  # the run's credentials are useless now: delete them
                self.plan.remove()
                self.say(f"secure: removed {self.plan.directory}", detail=True)
            self.write_summaries()
            for s, h in old.items():
                signal.signal(s, h)
            os.close(self._sig_w)  # the forwarding thread sees EOF and closes its end
            self.out.close()

    def _start_router(self) -> Child | None:
        tries = 1 if self.args.port else 3
        for _ in range(tries):
            port = self.args.port or free_port()
            self.endpoint = f"tcp/127.0.0.1:{port}"
            if self.secure:
                self.make_plan()
            router = self.router_child()
            self.children.append(router)
            self.spawn(router)
            if self.wait_ready([router], self.args.ready_timeout):
                self.say(f"router ready on {self.endpoint}")
                return router
            if self.stop_signum is not None:
                return None
            self.stop_children([router], 1.0)
            self.failures = [f for f in self.failures if not f.startswith("router")]
        self.failures.append("router did not start")
        return None

    def make_plan(self) -> None:
        """Fresh credentials and ACL for this endpoint, in ``<run>/security`` (0700/0600)."""
        from zentrack.components.security import SecurityPlan

        if self.plan is not None:
            self.plan.remove()
        robots = {r.name: [c.name for c in r.controllers] for r in self.sc.robots}
        self.plan = SecurityPlan.for_scenario(self.prefix, robots, self.endpoint, self.run_dir)
        for line in self.plan.describe():  # who may put what: no password in it
            self.say(line, detail=True)

    def _run(self) -> int:
        sc = self.sc
        n = n_ticks(sc.duration, sc.T)
        self.say(
            f"scenario {sc.name}: {len(sc.robots)} robots, {sc.timing}, "
            f"{sc.duration:g} s ({n} ticks of {sc.T:g} s) -> {self.run_dir}"
        )
        self.write_files()
        router = self._start_router()
        if router is None:
            return self.finish([], None, None)
        logger, workers, robots = self.build()
        self.children += [logger, *workers, *robots]
        self.open_session()
        self.spawn(logger)
        if not self.wait_ready([logger], self.args.ready_timeout):
            return self.finish([*workers, *robots], logger, router)
        first = [c for c in workers if c.start_at is None]
        for c in first:
            self.spawn(c)
        if not self.wait_ready(first, self.args.ready_timeout):
            return self.finish([*workers, *robots], logger, router)
        self.say(f"{len(first)} trajectories/controllers alive")
        for c in robots:
            self.spawn(c)
        if not self.wait_ready(robots, self.args.ready_timeout):
            return self.finish([*workers, *robots], logger, router)
        self.arm_schedule(robots, workers)
        self.declare_go()
        t_go = self._t_go = time.monotonic()
        self.say(f"go: {len(robots)} robots running")

        deadline = t_go + self.run_timeout(n)
        while self.stop_signum is None:
            if all(c.rc is not None and not c.running for c in robots) or self.abort:
                break
            ev = self.next_event(deadline)
            if ev is None:
                self.failures.append(f"run timed out after {self.run_timeout(n):.0f} s")
                self.abort = True
                self.say(f"FAILED: {self.failures[-1]}")
                break
            self.dispatch(ev, "run")
        if self.stop_signum is None and not self.abort:
            self.say(f"all robots done in {time.monotonic() - t_go:.2f} s")
        return self.finish([*workers, *robots], logger, router)

    def run_timeout(self, n: int) -> float:
        if self.args.timeout is not None:
            return self.args.timeout
        if self.sc.timing == "realtime":
            return self.sc.duration + 60.0
        return n * self.sc.lockstep_timeout + 60.0

    def finish(self, others: list[Child], logger: Child | None, router: Child | None) -> int:
        if self.stop_signum is not None:
            self.say(f"{signal.Signals(self.stop_signum).name}: stopping every process")
        self.stop_children([c for c in others if c.kind in ("sim", "bridge")], GRACE)
        self.stop_children([c for c in others if c.kind not in ("sim", "bridge")], GRACE)
        if self._token is not None:
            with contextlib.suppress(Exception):
                self._token.undeclare()
            self._token = None
        if logger is not None:
            self.stop_children([logger], LOGGER_GRACE)
        self.close_session()
        if router is not None:
            self.stop_children([router], GRACE)
        rc = 1 if self.failures else 0
        if self.stop_signum is not None:
            rc = 128 + self.stop_signum
        for f in self.failures:
            self.say(f"failure: {f}")
        self.say(f"run folder: {self.run_dir} (exit {rc})")
        return rc

    # -- files -------------------------------------------------------------------------------

    def write_files(self) -> None:
        rd = self.run_dir
        if self.source is not None:
            shutil.copyfile(self.source, rd / "scenario.toml")
        resolved = scenario_to_dict(self.sc)
        (rd / "scenario.json").write_text(json.dumps(resolved, indent=2) + "\n")
        meta = {
            "scenario": resolved,
            "scenario_file": str(self.source) if self.source else None,
            "overrides": list(self.args.overrides),
            "timing": self.sc.timing,
            "started": datetime.now().astimezone().isoformat(timespec="seconds"),
            "argv": list(self.args.argv),
            "run_dir": str(rd),
        }
        (rd / "metadata.json").write_text(json.dumps(meta, indent=2) + "\n")

    def write_summaries(self) -> None:
        rows = []
        for c in self.children:
            for s in c.summaries:
                rows.append({"label": c.label, "rc": c.rc, "restarts": c.restarts, **s})
        with contextlib.suppress(OSError):
            (self.run_dir / "summaries.json").write_text(json.dumps(rows, indent=2) + "\n")


# ---------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="zentrack launch",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("scenario", help="scenario TOML file, e.g. deploy/paper_circle.toml")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument(
        "--realtime",
        dest="timing",
        action="store_const",
        const="realtime",
        help="10 Hz wall clock (default: the scenario's timing)",
    )
    mode.add_argument(
        "--lockstep",
        dest="timing",
        action="store_const",
        const="lockstep",
        help="the robot is the clock: deterministic, as fast as messages go",
    )
    ap.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="run folder (default runs/<scenario>-<YYYYmmdd-HHMMSS>/)",
    )
    ap.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario field (repeatable), e.g. duration=10",
    )
    ap.add_argument(
        "--port", type=int, default=None, help="router port on 127.0.0.1 (default: a free one)"
    )
    ap.add_argument(
        "--timeout",
        type=float,
        default=None,
        help="fail the run if the robots are not done after this many seconds",
    )
    ap.add_argument(
        "--ready-timeout",
        type=float,
        default=60.0,
        help="bound on each wait for components to be alive (s)",
    )
    ap.add_argument(
        "--log-level",
        default="INFO",
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="the children's logging level",
    )
    ap.add_argument(
        "--quiet",
        action="store_true",
        help="only the launcher's own lines on stdout (everything in launch.log)",
    )
    ap.add_argument(
        "--secure",
        action="store_true",
        help="per-run credentials and a default-deny ACL for every process (also: secure = "
        "true in the scenario; docs/security.md)",
    )
    return ap


def prepare(args: argparse.Namespace) -> tuple[Scenario, Path]:
    overrides = list(args.overrides)
    if args.timing:
        overrides.append(f"timing={args.timing}")
    sc = load_scenario(args.scenario, overrides)
    if args.out:
        run_dir = Path(args.out)
    else:
        run_dir = Path("runs") / f"{sc.name}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    run_dir.mkdir(parents=True, exist_ok=True)
    return sc, run_dir


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    try:
        sc, run_dir = prepare(args)
    except ScenarioError as e:
        print(f"zentrack launch: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"zentrack launch: {e}", file=sys.stderr)
        return 2
    return Launcher(sc, run_dir, args, Path(args.scenario)).run()


__all__ = ["Launcher", "build_parser", "free_port", "main", "prepare"]
