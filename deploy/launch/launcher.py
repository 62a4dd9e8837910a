"""``zentrack launch deploy/<scenario>.toml [--realtime|--lockstep] [--host NAME] [--out DIR] [--set k=v …]``.

Starts every process of a scenario (on a run across hosts: every process placed on this host)
and runs it to the end:

1. the run folder (default ``runs/<scenario>-<YYYYmmdd-HHMMSS>/``): ``scenario.toml`` (the copy),
   ``scenario.json`` (resolved: overrides and timing applied; what every child reads),
   ``metadata.json``, ``run.mcap`` (and its pieces ``run.p001.mcap``, … with ``[logging]``
   split bounds), ``launch.log`` (every child's output, prefixed ``[r1/sim] …``; on
   stdout only with ``--verbose``: the terminal gets the launcher's own lines and a progress
   line, deploy/launch/progress.py), ``summaries.json`` (the children's summary lines) and
   ``result.json`` (machine-readable: status, exit code, failures, robots done, every child's
   pid/exit/restarts; rewritten at "go", as robots finish and at the end);
2. ONE Zenoh router for the host (its own process, a free loopback port for this host's
   components, scouting off; across hosts also the host's ``listen`` endpoints, and it dials
   the other hosts' routers); every other child is a client of it;
3. the processes of the host's plan (deploy/launch/planner.py; ``--plan`` prints it and starts
   nothing): the logger, then every robot's trajectory and controllers; it waits
   (liveliness) until each one is alive — wherever it runs — then starts the robots
   (``sim``, or ``bridge ros2``), waits for them, and, on the operator's host, puts the
   scheduled switches and declares its token, the robots' start signal (deploy/launch/operator.py);
4. when every robot is done (this host's: their process ended; another host's: its ``done``
   Event): SIGINT to controllers and trajectories, then the logger (it drains until the
   others' tokens are gone), then the router — on a host without the logger only once the
   logger has acknowledged this host's record (below).

Across hosts, a host without the logger keeps what its components publish (deploy/launch/operator.py
``RecordKeeper``, its token ``@run/alive/record/<host>``) and at the end hands it over to the
logger (a query it acknowledges; the logger merges what it missed, components/logger.py); it
holds its router and the record until then, at most ``RECORD_HOLD`` from the first try,
and failing that writes it to ``record.mcap`` and exits 1 naming the host it lost.  A launcher
waiting for a robot on another host whose keeper's token is gone ends after ``PEER_LOST``
(exit 1, one line naming the host and the robots not done).  docs/deployment.md "Partitions".
   Ctrl-C/SIGTERM: the same order, each child SIGINT → SIGTERM → SIGKILL after a grace period
   (deploy/launch/supervise.py); children run in their own process groups and get SIGTERM if the
   launcher dies; a final sweep kills any group still there.

A crashed component whose scenario entry says ``restart = true`` is restarted after a
backoff (``[supervision]``: ``restart_delay`` doubled per restart within ``restart_interval``,
at most ``restart_delay_max``; the crash after ``restart_burst`` restarts in the window is final —
deploy/launch/policy.py); one that is not restarted is reported and the run goes on (the robot's
safety layer handles a missing controller).  The router, once it was ready, is always
restarted, on the same endpoints (its clients and the other hosts' routers reconnect by
themselves); if it cannot be, the run stops.  The logger is always restarted, into
``run.<n>.mcap`` (its loss never stops the robots).  Realtime with ``hung_after`` > 0: a
component alive but silent that long while the inputs it answers go on (a frozen process keeps
its token; a controller needs a pose and its reference) is hung — its stacks are logged
(SIGUSR1), it is killed and the restart rule applies; every (re)start is watched again from
when the child is ready.  Every unexpected exit, hang
and restart is also an Event in the log (``failed``, ``hung``, ``restarted``; source
``launcher/launcher``, on the robot's ``event`` key, or every robot's).

``--secure`` (or ``secure = true`` in the scenario): a :class:`SecurityPlan` for the run (every
controller of every robot listed), the router started with its ACL config, every child with
its own identity's client config (``--zenoh-config``, a file path: no secret on a command line)
and a scrubbed environment, the launcher's session as ``operator``; the credentials are deleted
when the run ends (docs/security.md).  Across hosts (``--host``): ``--secure --site DIR``
(``zentrack site init``), the routers linked over mutual TLS (docs/deployment.md).  With ``--view``
the view connects as the plan's subscribe-only ``view``.  Exit status: 0 when every
component ended well, 1 if one failed, 2 for a bad scenario or flag, 128+signal when
interrupted.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import msgspec

from zentrack.components.common import free_port
from zentrack.components.kinds import CONFIG_FLAG
from zentrack.components.security import SecurityPlan, scrub_env
from zentrack.config.scenario import (
    Scenario,
    home,
    peer_links,
    pinned,
    scenario_to_dict,
)
from zentrack.control.spec import n_ticks
from zentrack.deploy.launch.children import child_of, split
from zentrack.deploy.launch.operator import OperatorSession, RecordKeeper
from zentrack.deploy.launch.planner import (
    ROBOT_KINDS,
    ProcessSpec,
    RunContext,
    launcher_cpus,
    launcher_link,
    plan,
)
from zentrack.deploy.launch.policy import Heartbeats, RestartPolicy
from zentrack.deploy.launch.progress import Meter, PoseCounter, ProgressLine, meter
from zentrack.deploy.launch.runfiles import (
    RUN_ROUTER,
    child_record,
    metadata,
    router_record,
    summary_rows,
    write_json,
    write_record,
)
from zentrack.deploy.launch.site import load_site
from zentrack.deploy.launch.supervise import (
    Alive,
    Child,
    Exited,
    Hung,
    LinkEvent,
    Output,
    Ready,
    RestartDue,
    RobotDone,
    RunEvent,
    StartDue,
    Supervisor,
)
from zentrack.messages.wire import Keys

#: SIGINT → (grace) → SIGTERM → (grace) → SIGKILL
GRACE = 5.0
LOGGER_GRACE = 20.0
#: a host without the logger holds its record this long (s) from its first hand-over try, for
#: the logger to take it (beyond Zenoh's 10 s lease and the routers' reconnection)
RECORD_HOLD = 30.0
#: each hand-over try waits this long (s) for the logger's acknowledgement
HAND_OVER_TRY = 2.0
#: a robot on another host is given up this long (s) after that host's keeper token went
PEER_LOST = 15.0


def logger_out(argv: list[str], out: str) -> tuple[str, list[str]]:
    """(the file it wrote, its command line writing ``out`` instead) of a logger's command
    line: its config's ``out`` field (``--config-json``, what the planner gives) or its
    ``--out`` flag."""
    argv = list(argv)
    if CONFIG_FLAG in argv:
        i = argv.index(CONFIG_FLAG) + 1
        cfg = json.loads(argv[i])
        old, cfg["out"] = cfg["out"], out
        argv[i] = json.dumps(cfg, separators=(",", ":"))
        return old, argv
    i = argv.index("--out") + 1
    old, argv[i] = argv[i], out
    return old, argv


class LaunchOptions(msgspec.Struct, frozen=True, kw_only=True):
    """How one ``zentrack launch`` was asked to run (its flags, resolved once in
    ``launch/cli.py``'s ``main``; the scenario itself is the :class:`Scenario`)."""

    #: this machine's name in the scenario's [hosts] ("" on a one-host run)
    host: str = ""
    #: print only errors (the progress line off)
    quiet: bool = False
    #: also show the children's output (it always goes to launch.log)
    verbose: bool = False
    #: the children's log level
    log_level: str = "INFO"
    #: the live view's WebSocket port (None: no view)
    view: int | None = None
    #: the live view's bind address
    view_host: str = "127.0.0.1"
    #: bound on each readiness wait (s)
    ready_timeout: float = 60.0
    #: the router's port on 127.0.0.1 (None: a free one)
    port: int | None = None
    #: --secure across hosts: the site folder (routers' TLS)
    site: str | None = None
    #: bound on the whole run (s; None: from the scenario's duration)
    timeout: float | None = None
    #: the --set overrides, as given (for metadata.json)
    overrides: tuple[str, ...] = ()
    #: the command line, as given (for metadata.json)
    argv: tuple[str, ...] = ()


class Launcher:
    """One run on this host: its plan started phase by phase, watched, stopped and recorded.
    Long because: the run's lifecycle (start, exits and restarts, peers, hand-over, the run
    folder's files) shares one state — children, peers, the operator session, the event queue —
    across ~40 short methods; split by phase, that state would be passed between objects.
    """

    def __init__(
        self, sc: Scenario, run_dir: Path, opts: LaunchOptions, source: Path | None
    ) -> None:
        self.sc = sc
        self.run_dir = run_dir
        self.opts = opts
        self.source = source
        self.prefix = sc.prefix
        #: this machine's name in the scenario's [hosts] ("" on a one-host run)
        self.host: str = opts.host
        self.operator = home(sc, sc.operator_host) == self.host
        self.secure = sc.secure  # --secure is the scenario's secure = true (launch/cli.py prepare)
        env = dict(os.environ)
        if self.secure:  # no RUST_LOG (Zenoh would print its config, password included)

            env = scrub_env(os.environ)
        self.out = Output(run_dir / "launch.log", quiet=opts.quiet,
                          verbose=opts.verbose)  # fmt: skip
        self.sup = Supervisor(self.out, env)
        self.say = self.sup.say
        self.ops: OperatorSession | None = None
        self.endpoint = ""
        self.failures: list[str] = []
        #: a failure the run cannot go on without (the router): stop everything
        self.abort = False
        #: --secure: the run's credentials and ACL (components/security.py)
        self.plan: Any = None
        #: the process graph of this host (deploy/launch/planner.py), planned at each router start
        self.specs: list[ProcessSpec] = []
        self._t_go: float | None = None
        self._t_done: float | None = None
        self.status = "starting"
        self.rc: int | None = None
        #: robots of the run that are done (this host's: exited; others': their done Event)
        self.robots_done: set[str] = set()
        #: launcher Events waiting for a logger to record them (robot, kind, detail, stamp)
        self._pending_events: list[tuple[str, str, str, float]] = []
        #: set when the logger process exits: its token may still look alive for a moment, so
        #: Events wait until a (restarted) logger declares its token again
        self._logger_down = False
        #: ends the link watch (deploy/launch/operator.py) when the run ends
        self._links_stop = threading.Event()
        self.t0 = time.monotonic()
        #: peer links (config/scenario.py ``peer_links``): the folder of the children's unix
        #: sockets, made when the run starts, removed at its end (None: through the router)
        self.links: str | None = None
        #: ``[supervision]``: restart backoff, and (realtime, ``hung_after`` > 0) the watchdog
        self.policy = RestartPolicy.of(sc.supervision)
        self.beats: Heartbeats | None = None
        #: a host without the logger (not --secure: the ACL denies queries): its record
        self.keeper: RecordKeeper | None = None
        #: another host -> when its keeper's token went (while robots of it are not done)
        self._peer_gone: dict[str, float] = {}
        #: the progress line, from "go" to the end of the run (deploy/launch/progress.py)
        self.progress: ProgressLine | None = None
        self.poses = PoseCounter(sc.prefix)
        #: crashes, restarts and hangs seen (the progress line's faults)
        self.faults = 0

    @property
    def children(self) -> list[Child]:
        return self.sup.children

    def here(self, host: str) -> bool:
        return home(self.sc, host) == self.host

    def run_context(self) -> RunContext:
        """Where this host's processes meet, once the router's endpoint is known."""
        return RunContext(
            self.run_dir, self.endpoint, self.opts.log_level, self.plan,
            view=self.opts.view,
            view_host=self.opts.view_host,
            links=self.links,
            cpus=(os.cpu_count() or 1) if pinned(self.sc) else 0,
        )  # fmt: skip

    def make_specs(self) -> list[ProcessSpec]:
        """What this host starts and waits for (deploy/launch/planner.py), on this router
        endpoint; the launcher itself on the CPUs the plan gives it (none: any)."""
        self.specs = plan(self.sc, self.host, self.run_context())
        cpus = launcher_cpus(self.specs)
        if cpus:
            with contextlib.suppress(OSError):
                os.sched_setaffinity(0, cpus)
        return self.specs

    def build(self) -> tuple[Child, list[Child], list[Child]]:
        """The planned children after the router: the logger, the workers, the robots."""
        return split([child_of(s) for s in self.specs if s.kind != "router"])

    # -- arguments of the children -------------------------------------------------------------

    def handle_exit(self, ev: Exited, phase: str) -> None:
        c, rc = ev.child, ev.rc
        if ev.generation != c.generation:
            return
        if c.kind == "logger":
            self._logger_down = True
        c.rc = rc
        expected = c.signalled or (c.kind in ROBOT_KINDS and rc == 0)
        ok_rc = rc in (0, -signal.SIGINT, -signal.SIGTERM) if c.signalled else rc == 0
        now = self.clock()
        may_restart = (
            not (expected and ok_rc)
            and phase != "stop"
            and c.restart
            and not c.signalled
            and self.sup.stop_signum is None
        )
        delay = self.policy.next_delay([b for _, b in c.restart_log], now) if may_restart else None
        restart = delay is not None
        if self.beats is not None:
            self.beats.disarm(c.label)
        if c.kind in ROBOT_KINDS and not restart:
            for robot in c.robots:
                self._robot_done(robot)
        if expected and ok_rc:
            self.say(f"{c.label} exited ({rc})", detail=True)
            return
        what = f"{c.label} exited with {rc}" + ("" if not c.signalled else " after a stop signal")
        if delay is not None:
            c.restarts += 1
            burst = self.policy.burst
            self.say(f"{what}; restarting ({c.restarts}/{burst}) in {delay:.2f} s")
            self.report(c, "failed", what)
            if c.kind == "logger":  # never overwrite what the killed one recorded
                new = str(self.run_dir / f"run.{c.restarts}.mcap")
                cut, c.argv = logger_out(c.argv, new)
                self.say(
                    f"logger: recording goes on in {new}; {cut} was cut short "
                    f"(zentrack recover {cut} fixed.mcap)"
                )
            c.restart_log.append((now, now + delay))  # the start time is set at the start
            self.sup.post_later(delay, RestartDue(c, c.generation))
            return
        if may_restart:  # the burst is used up
            n = self.policy.recent((b for _, b in c.restart_log), now)
            what += f"; not restarted again ({n} restarts in the last {self.policy.interval:g} s)"
        c.failed = what
        self.failures.append(what)
        self.say(f"FAILED: {what}", error=True)
        if phase != "stop":
            self.report(c, "failed", what)
        if c.kind == "router" and phase != "stop":
            self.abort = True

    def restart_due(self, ev: RestartDue) -> None:
        c = ev.child
        if ev.generation != c.generation or c.running or self.sup.stop_signum is not None:
            return
        exit_at, _ = c.restart_log[-1]
        c.restart_log[-1] = (exit_at, self.clock())
        self.sup.spawn(c)
        self.report(c, "restarted", f"{c.label} ({c.restarts}/{self.policy.burst})")

    def hung(self, ev: Hung) -> None:
        c = ev.child
        if ev.generation != c.generation or not c.running:
            return
        if not c.restart:
            self.say(f"{c.label} is hung ({ev.detail}); not restartable, left running")
            self.report(c, "hung", ev.detail)
            return
        self.say(f"{c.label} is hung ({ev.detail}): its stacks (SIGUSR1), then SIGKILL")
        self.report(c, "hung", ev.detail)
        self.sup.kill_hung(c)

    def clock(self) -> float:
        """The launcher's clock: seconds since it began."""
        return time.monotonic() - self.t0

    def _robot_done(self, robot: str) -> None:
        if robot not in self.robots_done:
            self.robots_done.add(robot)
            if self.ops is not None:
                self.ops.link_done(robot)
            if self._t_go is not None:
                self.write_result()

    def dispatch(self, ev: RunEvent, phase: str) -> None:
        if isinstance(ev, Exited):
            self.handle_exit(ev, phase)
        elif isinstance(ev, StartDue) and self.sup.stop_signum is None:
            c = ev.child
            if c.proc is None and not c.remote:
                self.say(f"mid-run start of {c.label} (start_at = {c.start_at:g} s)")
                self.sup.spawn(c)
        elif isinstance(ev, RestartDue):
            self.restart_due(ev)
        elif isinstance(ev, Hung):
            self.hung(ev)
        elif isinstance(ev, Ready) and phase == "run":
            self.arm_when_ready(ev.child)  # a restarted router or view
        elif isinstance(ev, RobotDone):
            robot = next(c for c in self.children if c.kind in ROBOT_KINDS and ev.robot in c.robots)
            if robot.remote:  # this host's robots are done when their process ends
                self.say(f"{ev.robot} (on host {robot.host}) is done", detail=True)
                self._robot_done(ev.robot)
        elif isinstance(ev, LinkEvent):
            self.say(f"{ev.robot}: {ev.kind}: {ev.detail}")
            self._pending_events.append((ev.robot, ev.kind, ev.detail, ev.stamp))
            self._flush_events()
        elif isinstance(ev, Alive) and self.ops is not None and self.ops.is_record_key(ev.key):
            self.peer_alive(ev.key.rsplit("/", 1)[1], ev.alive)
        elif isinstance(ev, Alive) and ev.alive and self.ops is not None:
            if ev.key == self.ops.logger_key:
                self._logger_down = False
            if phase == "run":  # a restarted (or mid-run started) child declared its token
                for c in self.children:
                    if ev.key in c.tokens:
                        self.arm_when_ready(c)
            if self._pending_events:
                self._flush_events()  # a (restarted) logger is there: record what happened
        # Ready and Signalled only wake the loop

    # -- other hosts -------------------------------------------------------------------------

    def peer_alive(self, host: str, alive: bool) -> None:
        """Another host's keeper token came or went."""
        if host == self.host:
            return
        if alive:
            if self._peer_gone.pop(host, None) is not None:
                self.say(f"host {host} is back")
            return
        waiting = self.remote_robots(host) - self.robots_done
        if waiting and host not in self._peer_gone:
            self._peer_gone[host] = time.monotonic()
            self.say(
                f"host {host} is gone (its record keeper's token: a partition or a crash); "
                f"waiting at most {PEER_LOST:g} s for it to come back"
            )

    def remote_robots(self, host: str) -> set[str]:
        return {r for c in self.children if c.kind in ROBOT_KINDS and c.remote
                and c.host == host for r in c.robots}  # fmt: skip

    def peer_lost(self) -> str | None:
        """The failure line once a host with robots not done has been gone ``PEER_LOST``."""
        now = time.monotonic()
        for host, t in sorted(self._peer_gone.items()):
            waiting = sorted(self.remote_robots(host) - self.robots_done)
            if not waiting:
                continue
            if now - t < PEER_LOST:
                continue
            assert self.ops is not None
            ticks = {r: self.ops.last_tick(r) for r in waiting}
            what = ", ".join(
                r + ("" if k is None else f" (last pose here: tick {k})") for r, k in ticks.items()
            )
            return (
                f"lost host {host}: gone {now - t:.0f} s; no end from {what}; what it published "
                f"since is missing here (host {host} keeps it in its run folder's record.mcap)"
            )
        return None

    def peer_deadline(self) -> float:
        """When the next gone host with robots not done is given up (inf: none)."""
        return min(
            (t + PEER_LOST for h, t in self._peer_gone.items()
             if self.remote_robots(h) - self.robots_done),
            default=float("inf"),
        )  # fmt: skip

    # -- launcher Events in the log ------------------------------------------------------------

    def report(self, c: Child, kind: str, detail: str) -> None:
        """An Event (source ``launcher/launcher``) on the child's robot's ``event`` key, or on
        every robot's for a run-level child; kept until a logger is alive to record it."""
        if kind in ("failed", "hung"):
            self.faults += 1
        if self._t_go is not None and self.sc.timing == "realtime":
            stamp = max(0.0, time.monotonic() - self._t_go)
        else:
            stamp = 0.0
        robots = list(c.robots) or [r.name for r in self.sc.robots]
        self._pending_events += [(r, kind, detail, stamp) for r in robots]
        self._flush_events()

    def _flush_events(self) -> None:
        if self.ops is None or self._logger_down:
            return
        if self.ops.put_events(self._pending_events):
            self._pending_events = []

    # -- readiness ---------------------------------------------------------------------------

    def wait_ready(self, children: list[Child], timeout: float) -> bool:
        """Wait until each child is ready (router: its stdout line; others: liveliness)."""
        deadline = time.monotonic() + timeout
        while True:
            waiting = [c for c in children if not self._is_ready(c)]
            if not waiting:
                return True
            dead = [c for c in waiting if c.rc is not None and c.failed]
            if dead or self.sup.stop_signum is not None:
                return False
            if time.monotonic() >= deadline:
                self.failures.append(
                    f"not ready after {timeout:.0f} s: {[c.label for c in waiting]}"
                )
                self.say(f"FAILED: {self.failures[-1]}", error=True)
                return False
            # liveliness changes and child exits both post to the queue
            ev = self.sup.next_event(min(deadline, time.monotonic() + 1.0))
            if ev is not None:
                self.dispatch(ev, "start")

    def _is_ready(self, c: Child) -> bool:
        if not c.tokens:
            return c.ready.is_set()
        return self.ops is not None and all(self.ops.alive(t) for t in c.tokens)

    def start_phase(self, what: str, children: list[Child]) -> bool:
        """Spawn this host's ``children``, then wait for all of them (and the other hosts')."""
        for c in children:
            if not c.remote:
                self.sup.spawn(c)
        remote = [c.label for c in children if c.remote]
        if remote:
            self.say(f"waiting for {what} on other hosts: {remote}", detail=True)
        return self.wait_ready(children, self.opts.ready_timeout)

    # -- the run -----------------------------------------------------------------------------

    def run(self) -> int:
        with self.sup.signals_handled():
            try:
                self.rc = self._run()
                return self.rc
            finally:
                self.stop_progress()  # (an exception before the end: the bar ends too)
                self.sup.sweep()
                if self.plan is not None:  # the run's credentials are useless now: delete them
                    self.plan.remove()
                    self.say(f"secure: removed {self.plan.directory}", detail=True)
                if self.links is not None:
                    shutil.rmtree(self.links, ignore_errors=True)
                self.write_summaries()
                if self.status in ("starting", "running"):
                    self.status = "failed"
                self.write_result()
                self.out.close()

    def _start_router(self) -> Child | None:
        tries = 1 if self.opts.port else 3
        for _ in range(tries):
            port = self.opts.port or free_port()
            self.endpoint = f"tcp/127.0.0.1:{port}"
            if self.secure:
                self.make_plan()
            (router,) = [child_of(s) for s in self.make_specs() if s.kind == "router"]
            n_failures = len(self.failures)
            self.sup.spawn(router)
            if self.wait_ready([router], self.opts.ready_timeout):
                where = [self.endpoint, *(self.sc.hosts[self.host].listen if self.host else ())]
                self.say(f"router ready on {', '.join(where)}")
                write_json(self.run_dir / RUN_ROUTER, router_record(where[0], where[1:], self.secure))
                # from now on a lost router is restarted on the same endpoints: its clients
                # (and the other hosts' routers) reconnect to it by themselves
                router.restart = True
                return router
            if self.sup.stop_signum is not None:
                return None
            self.sup.stop_children([router], 1.0, lambda ev: self.handle_exit(ev, "stop"))
            del self.failures[n_failures:]  # another port is tried
        self.failures.append("router did not start")
        return None

    def make_plan(self) -> None:
        """Fresh credentials and ACL for this endpoint, in ``<run>/security`` (0700/0600);
        across hosts also the site's router certificate and shared secret (deploy/launch/site.py)."""
        if self.plan is not None:
            self.plan.remove()
        robots = {r.name: [c.name for c in r.controllers] for r in self.sc.robots}
        if self.host:
            assert self.opts.site is not None  # checked by launch's prepare, before the run
            site = load_site(self.opts.site, self.sc, self.host)
            listen = [self.endpoint, *self.sc.hosts[self.host].listen]
            self.plan = SecurityPlan.for_scenario(
                self.prefix, robots, self.endpoint, self.run_dir,
                listen=listen, tls=site.tls, peer=site.peer,
            )  # fmt: skip
        else:
            self.plan = SecurityPlan.for_scenario(self.prefix, robots, self.endpoint, self.run_dir)
        for line in self.plan.describe():  # who may put what: no password in it
            self.say(line, detail=True)

    def open_session(self) -> None:
        conf = None
        if self.plan is not None:  # the launcher is the run's operator
            conf = str(self.plan.client_config_path("operator"))
        listen = None if self.links is None else launcher_link(self.links)
        self.ops = OperatorSession(self.sc, self.endpoint, self.sup.post, conf, listen=listen)

    def _run(self) -> int:
        sc = self.sc
        n = n_ticks(sc.duration, sc.T)
        where = f" (host {self.host})" if self.host else ""
        self.say(
            f"scenario {sc.name}{where}: {len(sc.robots)} robots, {sc.timing}, "
            f"{sc.duration:g} s ({n} ticks of {sc.T:g} s) -> {self.run_dir}"
        )
        self.write_files()
        if peer_links(sc):  # in /tmp: a socket's path is short (at most 107 bytes)
            self.links = tempfile.mkdtemp(prefix="zentrack-links-")
            self.say(f"peer links: the run's processes link directly ({self.links})", detail=True)
        router = self._start_router()
        if router is None:
            return self.finish([], None, None)
        logger, workers, robots = self.build()
        self.children.extend([logger, *workers, *robots])
        self.open_session()
        assert self.ops is not None
        remote = [r for c in robots if c.remote for r in c.robots]
        self.ops.watch_done(remote)
        if self.host and logger.remote and not self.secure:
            self.keeper = RecordKeeper()
            self.ops.keep_record(self.host, self.kept_keys([*workers, *robots]), self.keeper)
        if not self.start_phase("the logger", [logger]):
            return self.finish([*workers, *robots], logger, router)
        first = [c for c in workers if c.start_at is None]
        if not self.start_phase("trajectories and controllers", first):
            return self.finish([*workers, *robots], logger, router)
        self.say(f"{len(first)} trajectories/controllers alive")
        # the operator needs every robot; another host only its own (they wait for "go")
        if not self.start_phase("robots", robots if self.operator else self.local(robots)):
            return self.finish([*workers, *robots], logger, router)
        if self.operator:
            self.ops.arm_schedule(self.local(workers), self.say)
            self.ops.declare_go()
        elif not self.wait_go():
            return self.finish([*workers, *robots], logger, router)
        else:  # this host's mid-run starts (start_at), on the robots' poses too
            self.ops.arm_schedule(self.local(workers), self.say, switches=False)
        t_go = self._t_go = time.monotonic()
        if sc.timing == "realtime":
            self.ops.watch_links(remote, sc.T, self._links_stop)
            if sc.supervision.hung_after > 0:
                self.watch_hung([c for c in self.local([*workers, *robots]) if c.outputs])
        self.status = "running"
        self.write_result()
        names = {r for c in robots for r in c.robots}
        self.say(f"go: {len(names)} robots running")
        self.start_progress()

        deadline = t_go + self.run_timeout(n)
        while self.sup.stop_signum is None:
            if names <= self.robots_done or self.abort:
                break
            lost = self.peer_lost()
            if lost is not None:
                self.failures.append(lost)
                self.abort = True
                self.say(f"FAILED: {lost}", error=True)
                break
            ev = self.sup.next_event(min(deadline, self.peer_deadline()))
            if ev is None and time.monotonic() < deadline:
                continue  # a peer's deadline: checked above
            if ev is None:
                self.failures.append(f"run timed out after {self.run_timeout(n):.0f} s")
                self.abort = True
                self.say(f"FAILED: {self.failures[-1]}", error=True)
                break
            self.dispatch(ev, "run")
        if self.sup.stop_signum is None and not self.abort:
            self._t_done = time.monotonic() - t_go
            self.say(f"all robots done in {self._t_done:.2f} s")
        return self.finish([*workers, *robots], logger, router)

    def watch_hung(self, children: list[Child]) -> None:
        """The hung-component watchdog (``[supervision] hung_after``) over this host's
        children: every arrival on their keys is a beat (deploy/launch/policy.py ``Heartbeats``)."""
        assert self.ops is not None
        beats = self.beats = Heartbeats(self.sc.supervision.hung_after)
        now = time.monotonic()
        for c in children:
            beats.watch(c.label, c.outputs, c.inputs)
            if c.running:
                beats.arm(c.label, now)
        by_label = {c.label: c for c in children}

        def hung(label: str, now: float) -> None:
            c = by_label[label]
            what = ", ".join(c.outputs)
            detail = f"nothing on {what} for {beats.silent_for(label, now):.1f} s"
            self.sup.post(Hung(c, c.generation, detail))

        self.ops.watch_beats(beats, self.sc.T, hung, self._links_stop)

    def arm_when_ready(self, c: Child) -> None:
        """The watchdog watches a child from when it is ready, after every (re)start of every
        kind: its token(s) declared, or (router, view) its ready line printed."""
        b = self.beats
        if b is None or not b.watched(c.label) or not c.running or c.label in b.armed:
            return
        if self._is_ready(c):
            b.arm(c.label, time.monotonic())

    @staticmethod
    def local(children: list[Child]) -> list[Child]:
        return [c for c in children if not c.remote]

    def wait_go(self) -> bool:
        """A host that is not the operator's: wait for the operator's go token."""
        assert self.ops is not None
        go = Child("operator", "operator", [], token=self.ops.go_key, remote=True)
        return self.wait_ready([go], self.opts.ready_timeout)

    def run_timeout(self, n: int) -> float:
        if self.opts.timeout is not None:
            return float(self.opts.timeout)
        if self.sc.timing == "realtime":
            return self.sc.duration + 60.0
        return n * self.sc.lockstep_timeout + 60.0

    def _stop(self, children: list[Child], grace: float) -> None:
        failures = self.sup.stop_children(
            self.local(children), grace, lambda ev: self.handle_exit(ev, "stop")
        )
        self.failures += [f for f in failures if f not in self.failures]

    def start_progress(self) -> None:
        """The progress line (a bar on a terminal), counting the robots' poses."""
        assert self.ops is not None
        self.ops.count_poses(self.poses)
        self.progress = ProgressLine(
            self.measure, lambda text, show: self.out.line("launch", text, show=show),
            enabled=not self.opts.quiet,
        )  # fmt: skip
        if self.progress.tty:
            self.out.console = self.progress.console

    def measure(self) -> Meter:
        counts, stamps = self.poses.snapshot()
        return meter(self.sc, counts, stamps, self.robots_done, self.faults)

    def stop_progress(self) -> None:
        if self.progress is not None:
            self.out.console = None
            self.progress.close()
            self.progress = None

    def finish(self, others: list[Child], logger: Child | None, router: Child | None) -> int:
        self.stop_progress()
        stop = self.sup.stop_signum
        if stop is not None:
            self.say(f"{signal.Signals(stop).name}: stopping every process")
        self._stop([c for c in others if c.kind in ROBOT_KINDS], GRACE)
        self._stop([c for c in others if c.kind not in ROBOT_KINDS], GRACE)
        self._links_stop.set()
        if self.ops is not None:
            self.ops.undeclare_go()
        if logger is not None and not logger.remote:
            self._stop([logger], LOGGER_GRACE)
        elif logger is not None and self.keeper is not None and self._t_go is not None:
            self.hand_over(logger, [*others])  # (before "go" nothing was published)
        elif logger is not None:
            self.wait_gone(logger, LOGGER_GRACE)
        if self.ops is not None:
            self.ops.close()
            self.ops = None
        if router is not None:
            self._stop([router], GRACE)
        rc = 1 if self.failures else 0
        if stop is not None:
            rc = 128 + stop
        self.status = "interrupted" if stop is not None else ("failed" if rc else "finished")
        for f in self.failures:
            self.say(f"failure: {f}")
        self.say(f"run folder: {self.run_dir} (exit {rc})")
        return rc

    def kept_keys(self, children: list[Child]) -> list[str]:
        """What this host's components publish: a robot's pose and Applied, a trajectory's
        reference, a controller's cmd and state, and the ``event`` key of each of their robots."""
        keys: dict[str, None] = {}
        for c in self.local(children):
            for r, token in zip(c.robots, c.tokens, strict=False):
                k = Keys(r, self.prefix)
                if c.kind in ROBOT_KINDS:
                    mine = [k.pose, k.applied]
                elif c.kind == "trajectory":
                    mine = [k.reference]
                else:  # a controller: its name is its token's last chunk
                    name = token.rsplit("/", 1)[1]
                    mine = [k.cmd(name), k.state(name)]
                keys.update(dict.fromkeys([*mine, k.event]))
        return list(keys)

    def hand_over(self, logger: Child, children: list[Child]) -> None:
        """Hand this host's record to the logger (on another host) and wait for its
        acknowledgement, retrying, at most ``RECORD_HOLD``; failing that, write it to
        ``record.mcap`` here.  The router stays up meanwhile."""
        assert self.ops is not None and self.keeper is not None
        keeper = self.keeper
        ran = [c for c in self.local(children) if c.rc is not None]
        sources = {"/".join(t.split("/")[-2:]) for c in ran for t in c.tokens}
        keeper.wait_done(sources, 2.0)  # their last samples, on their way through the router
        deadline = time.monotonic() + RECORD_HOLD
        samples = keeper.samples()
        said = False
        while self.sup.signals <= 1:
            # an empty record first: the whole one is sent only down a route that answers now.
            # Queued into a link that died unseen, its many batches keep the dead link's
            # transport closing (zenoh drains each batch with a lease/4 timeout) while the
            # other host's router reconnects into it — and gets none of this host's tokens
            # (docs/reliability.md "A reconnection into a dying transport")
            if self.ops.hand_over(self.host, [], HAND_OVER_TRY) and self.ops.hand_over(
                self.host, samples, HAND_OVER_TRY
            ):
                what = f"{len(samples)} samples of host {self.host}"
                self.say(f"the logger (host {logger.host}) took this host's record ({what})")
                robots = sorted({r for c in self.local(children) for r in c.robots})
                self.ops.record_taken(self.host, robots, f"the logger took {what}")
                # one more (empty) hand-over: its reply comes after the Event on the same
                # route, so the Event has left this host before its router stops
                self.ops.hand_over(self.host, [], HAND_OVER_TRY)
                return
            if time.monotonic() >= deadline:
                break
            if not said:
                said = True
                self.say(
                    f"the logger (host {logger.host}) did not take this host's record yet: "
                    f"holding it (and the router) at most {RECORD_HOLD:g} s"
                )
            self.sup.next_event(min(deadline, time.monotonic() + 1.0))
        path = self.run_dir / "record.mcap"
        counts = keeper.counts()
        written = write_record(path, self.prefix, self.host, samples)
        cut = len(self.prefix) + 1
        per_key = ", ".join(f"{k[cut:]} {n}" for k, n in sorted(counts.items()))
        self.failures.append(
            f"lost host {logger.host}: its logger did not take this host's record within "
            f"{RECORD_HOLD:g} s; the last kept samples per key ({per_key}) are in "
            + (str(path) if written else f"no file ({path} could not be written)")
        )
        self.say(f"FAILED: {self.failures[-1]}", error=True)

    def wait_gone(self, c: Child, timeout: float) -> None:
        """Keep this host's router up while the logger (on another host) may still be draining
        what this host published: until its token is gone, at most ``timeout``."""
        if self.ops is None or c.token is None or self.sup.signals > 1:
            return
        deadline = time.monotonic() + timeout
        while self.ops.alive(c.token) and time.monotonic() < deadline:
            self.sup.next_event(min(deadline, time.monotonic() + 0.5))
        if self.ops.alive(c.token):
            self.say(f"{c.label} (host {c.host}) still alive after {timeout:.0f} s; stopping")

    # -- files -------------------------------------------------------------------------------

    def write_files(self) -> None:
        rd = self.run_dir
        if self.source is not None:
            shutil.copyfile(self.source, rd / "scenario.toml")
        resolved = scenario_to_dict(self.sc)
        (rd / "scenario.json").write_text(json.dumps(resolved, indent=2) + "\n")
        write_json(rd / "metadata.json", metadata(resolved, self.source, self.opts, self.host, rd))

    def write_summaries(self) -> None:
        write_json(self.run_dir / "summaries.json", summary_rows(self.children))

    def result(self) -> dict[str, Any]:
        """What ``result.json`` holds (docs/runtime.md "result.json")."""
        return {
            "scenario": self.sc.name,
            "host": self.host or None,
            "status": self.status,
            "rc": self.rc,
            "failures": list(self.failures),
            "robots": [r.name for r in self.sc.robots],
            "robots_done": sorted(self.robots_done),
            "run_s": self._t_done,
            "children": [child_record(c) for c in self.children],
        }

    def write_result(self) -> None:
        write_json(self.run_dir / "result.json", self.result(), atomic=True)


__all__ = ["ROBOT_KINDS", "Launcher", "free_port"]
