"""The process graph of a run, as data: ``plan(scenario, host) -> [ProcessSpec]``.

One place decides what a launch starts on a host: the router, the logger, the live view
(``--view``), every robot's trajectory and controllers, and the robots (``sim``, or ``bridge
<backend>``) — each a :class:`ProcessSpec` with the command line it is started with, the keys
it answers and puts (messages/wire.py :class:`Keys`), the liveliness token(s) it is ready with,
its restart rule, its mid-run start (``start_at``) and the host it runs on.  A spec of a
component placed on another host is ``remote`` and has no command line here: this host only
waits for its token.

Pure: no process is started, no file written and no session opened (``deploy/launch/launcher.py``
turns the specs into supervised children, deploy/launch/children.py; ``zentrack launch --plan``
prints them).  Groups: ``robots_per_process`` puts consecutive simulated robots on the same
host in one sim, one trajectory process and one process per controller name
(:func:`robot_groups`).

``ProcessSpec`` is a frozen dataclass like the scenario's records it is planned from
(src/zentrack/config/scenario.py) and the other deploy/ specs: a plain typed value the launcher reads;
``msgspec.json.encode`` writes it as JSON (``--plan --json``) without a second schema.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import msgspec

from zentrack.components.common import MESH_RUNTIME, SessionConfig, robots_label
from zentrack.components.controller import controller_config
from zentrack.components.kinds import config_argv, kinds
from zentrack.components.logger import LoggerConfig
from zentrack.components.robot_process import RobotProcessConfig, config_json
from zentrack.components.trajectory import trajectory_config
from zentrack.config.backends import backends
from zentrack.config.scenario import RobotScenario, Scenario, home, router_connect
from zentrack.deploy.launch.operator import LAUNCHER_NAME, LOGGER_NAME
from zentrack.messages.wire import Keys, run_alive

#: the kinds of process that drive a robot (a robot is done when its process ended well)
ROBOT_KINDS = ("sim", "bridge")


@dataclass(frozen=True)
class ProcessSpec:
    """One process of a run.  ``argv``: the ``zentrack`` subcommand and flags it is started
    with (empty when ``remote``: it runs on another host); ``robots``: the robots it serves
    (one, several with ``robots_per_process``, none for a run-level process); ``tokens``: its
    liveliness keys, one per robot served (none: ready once it printed ``ZENTRACK_READY`` —
    the router, the view); ``inputs``: per robot served, the keys it answers together (a
    controller: pose and reference; a trajectory: the pose; none for a robot, the clock of the
    run, nor for the logger and the view, which answer nothing); ``outputs``: the keys it puts
    on every tick — the hung-component watchdog reads both (deploy/launch/policy.py ``Heartbeats``)."""

    kind: str  # router | logger | view | trajectory | controller | sim | bridge
    label: str  # "router", "logger", "r1/trajectory", "r1/mit", "r1/sim", "r1+3/sim"
    argv: tuple[str, ...]
    host: str | None = None  # a scenario [hosts] name; None on a one-host run
    remote: bool = False
    robots: tuple[str, ...] = ()
    tokens: tuple[str, ...] = ()
    inputs: tuple[tuple[str, ...], ...] = ()
    outputs: tuple[str, ...] = ()
    restart: bool = False
    start_at: float | None = None
    #: the CPUs it runs on (:func:`place`; empty: any)
    cpus: tuple[int, ...] = ()


@dataclass(frozen=True)
class RunContext:
    """Where the planned processes meet: the run folder (``scenario.json`` the robot processes
    and the view read; the trajectory, controller and logger get ``--config-json``),
    the local router's client endpoint, the children's log level, the ``--secure`` plan (its
    client config paths; None: not secure), the live view (``--view PORT``; None: none) and
    the peer links' folder (None: none).
    ``zentrack launch --plan`` plans with the defaults: placeholders for what is chosen when the
    run starts."""

    run_dir: Path = Path("RUN")
    endpoint: str = "tcp/127.0.0.1:PORT"
    log_level: str = "INFO"
    security: Any = None
    view: int | None = None
    view_host: str = "127.0.0.1"
    #: peer links (config/scenario.py ``peer_links``): the folder of the processes' unix
    #: sockets (a short path: a socket's is at most 107 bytes); None: every link through the router
    links: str | None = None
    #: CPUs of this host to place the processes on (config/scenario.py ``pinned``; 0 or 1:
    #: no placement)
    cpus: int = 0


def _label(robots: list[RobotScenario]) -> str:
    return robots_label([r.name for r in robots])


def robot_groups(sc: Scenario) -> list[list[RobotScenario]]:
    """The robots, in groups that share processes (``robots_per_process``): consecutive
    simulated robots on the same host; a bridge, a restarting robot and every robot of a
    secure run (one identity per robot) are alone."""
    size = sc.robots_per_process
    out: list[list[RobotScenario]] = []
    open_group: dict[str, list[RobotScenario]] = {}
    for r in sc.robots:
        if size == 1 or r.backend != "sim" or r.restart or sc.secure:
            out.append([r])
            continue
        host = home(sc, r.host)
        g = open_group.get(host)
        if g is None or len(g) >= size:
            g = open_group[host] = []
            out.append(g)
        g.append(r)
    return out


@dataclass
class _Planner:
    """The plan of one host; its methods build one spec each (kept small, one per kind)."""

    sc: Scenario
    host: str
    ctx: RunContext
    specs: list[ProcessSpec] = field(default_factory=list)
    #: peer links: the endpoints of the processes planned so far that the next one of the
    #: current group links to (the launcher's, the logger's, then the group's, in start order)
    linked: list[str] = field(default_factory=list)
    socks: int = 0

    def __post_init__(self) -> None:
        if self.ctx.links is not None:
            self.linked = [launcher_link(self.ctx.links)]

    @property
    def prefix(self) -> str:
        return self.sc.prefix

    @property
    def scen(self) -> str:
        return str(self.ctx.run_dir / "scenario.json")

    def common(self, robot: str | None, name: str) -> list[str]:
        a = ["--prefix", self.prefix, "--name", name, "--mode", "client",
             "--connect", self.ctx.endpoint, "--timing", self.sc.timing,
             "--log-level", self.ctx.log_level]  # fmt: skip
        return (["--robot", robot] if robot else []) + a

    def auth(self, role: str, robot: str | None = None, name: str | None = None) -> list[str]:
        """``--secure``: the identity's client config (a file path; the password is inside)."""
        if self.ctx.security is None:
            return []
        return ["--zenoh-config", str(self.ctx.security.client_config_path(role, robot, name))]

    def add(self, where: str, kind: str, label: str, argv: list[str], **kw: Any) -> ProcessSpec:
        """A spec placed on the scenario host ``where`` ("" : the default one)."""
        host = home(self.sc, where) if self.host else None
        remote = bool(self.host) and host != self.host
        spec = ProcessSpec(kind, label, () if remote else tuple(argv), host, remote, **kw)
        self.specs.append(spec)
        return spec

    def router(self) -> None:
        c = self.ctx
        argv = ["router", "--listen", c.endpoint, "--log-level", c.log_level]
        if self.host:
            argv[1:1] = ["--name", self.host]
            for ep in self.sc.hosts[self.host].listen:
                argv += ["--listen", ep]
            for ep in router_connect(self.sc, self.host):
                argv += ["--connect", ep]
        if c.security is not None:
            argv += ["--zenoh-config", str(c.security.router_config_path)]
        self.specs.append(ProcessSpec("router", "router", tuple(argv), self.host or None))

    def session(
        self, role: str, robot: str | None = None, name: str | None = None, link: bool = False
    ) -> SessionConfig:
        """A child's session: a client of the local router (``--secure``: its identity's
        client config).  ``link`` with peer links (``ctx.links``): a peer of the router that
        listens on a socket of its own and links to every process of its group started before
        it (the group's later ones link to it)."""
        c = self.ctx
        zc = None if c.security is None else str(c.security.client_config_path(role, robot, name))
        if not link or c.links is None:
            return SessionConfig(prefix=self.prefix, mode="client", connect=(c.endpoint,),
                                 zenoh_config=zc, log_level=c.log_level)  # fmt: skip
        sock = f"unixsock-stream/{c.links}/{self.socks}.sock"
        self.socks += 1
        peers = tuple(self.linked)
        self.linked.append(sock)
        return SessionConfig(prefix=self.prefix, mode="peer", connect=(c.endpoint,),
                             listen=(sock,), peers=peers, zenoh_config=zc,
                             log_level=c.log_level, runtime=MESH_RUNTIME)  # fmt: skip

    def logger(self) -> ProcessSpec:
        rd, lg = self.ctx.run_dir, self.sc.logging
        cfg = LoggerConfig(
            session=self.session("logger", link=True), out=str(rd / "run.mcap"), name=LOGGER_NAME,
            metadata_json=str(rd / "metadata.json"), split_size=lg.split_size_mb,
            split_duration=lg.split_duration_s,  # [logging] roll-over bounds (none: one file)
        )  # fmt: skip
        token = run_alive(self.prefix, "logger", LOGGER_NAME)
        return self.add(self.sc.logger_host, "logger", LOGGER_NAME, config_argv("logger", cfg),
                        tokens=(token,), restart=True)  # fmt: skip

    def view(self) -> None:
        """``zentrack view`` on this host (a client of its router: across hosts it sees every
        host's keys through the routers).  No token: it is ready once it printed its
        ``ZENTRACK_READY`` line, and the logger's drain never waits for it."""
        c = self.ctx
        argv = ["view", "--bind", c.view_host, "--ws-port", str(c.view), "--scenario", self.scen,
                *self.common(None, "view"), *self.auth("view")]  # fmt: skip
        self.specs.append(ProcessSpec("view", "view", tuple(argv), self.host or None))

    def trajectory(self, rs: list[RobotScenario], where: str, restart: bool) -> ProcessSpec:
        keys = [Keys(r.name, self.prefix) for r in rs]
        names = [r.name for r in rs]
        cfg = trajectory_config(self.session("trajectory", names[0], link=True), self.sc, names,
                                names, self.sc.timing)  # fmt: skip
        return self.add(
            where, "trajectory", f"{_label(rs)}/trajectory", config_argv("trajectory", cfg),
            robots=tuple(names),
            tokens=tuple(k.alive("trajectory", r.name) for k, r in zip(keys, rs, strict=True)),
            inputs=tuple((k.pose,) for k in keys), outputs=tuple(k.reference for k in keys),
            restart=restart,
        )  # fmt: skip

    def component(self, where: str, kind: str, label: str, config: Any, **kw: Any) -> ProcessSpec:
        """A spec of a component kind run from its config (``where``: a scenario host, "": the
        default one): what a kind's planner entry returns (components/kinds.ComponentKind)."""
        return self.add(where, kind, label, config_argv(kind, config), **kw)

    def controller(
        self, robots: list[str], name: str, law: str, where: str, restart: bool,
        start_at: float | None = None,
    ) -> ProcessSpec:  # fmt: skip
        keys = [Keys(r, self.prefix) for r in robots]
        cfg = controller_config(self.session("controller", robots[0], name, link=True), self.sc,
                                robots, name, law, self.sc.timing)  # fmt: skip
        return self.add(
            where, "controller", f"{robots_label(robots)}/{name}", config_argv("controller", cfg),
            robots=tuple(robots), tokens=tuple(k.alive_controller(name) for k in keys),
            inputs=tuple((k.pose, k.reference) for k in keys),
            outputs=tuple(k.cmd(name) for k in keys), restart=restart, start_at=start_at,
        )  # fmt: skip

    def robot(self, group: list[RobotScenario], wait_for: list[str]) -> None:
        """The group's robot process: ``sim`` for a backend that can step (sim, mujoco, a
        physics plugin), else ``bridge <backend>`` — started with its whole config as one
        argument, ``--config-json`` (components/robot_process.py)."""
        names = [r.name for r in group]
        r = group[0]
        kind: Literal["sim", "bridge"] = "sim" if backends()[r.backend].steppable else "bridge"
        # lockstep: the pre-stamped switches it waits for (see operator.arm_schedule)
        lockstep = self.sc.timing == "lockstep"
        cfg = RobotProcessConfig(
            session=self.session("robot", r.name, link=True),
            robots=tuple(names),
            component=kind,
            backend=None if kind == "sim" else r.backend,
            name=r.name,
            scenario=self.scen,
            timing=self.sc.timing,
            wait_for=tuple(wait_for),
            expect_selects={x.name: len(x.switches) for x in group if lockstep and x.switches},
        )
        argv = [kind] if kind == "sim" else [kind, r.backend]
        argv += ["--config-json", config_json(cfg)]
        self.add(
            r.host, kind, f"{_label(group)}/{kind}", argv, robots=tuple(names),
            tokens=tuple(Keys(n, self.prefix).alive(kind, n) for n in names),
            outputs=tuple(Keys(n, self.prefix).pose for n in names), restart=r.restart,
        )  # fmt: skip

    def group(self, group: list[RobotScenario], logger: ProcessSpec) -> None:
        """A group's trajectory and controller processes, then its robot process, which
        waits for the logger's, the launcher's and their tokens (not a mid-run start's).
        Peer links: each links to the logger and the group's processes started before it —
        the mid-run starts, planned last, to all of them."""
        self.linked = self.linked[:2]  # the launcher's and the logger's (peer links; else none)
        wait_for = [*logger.tokens, run_alive(self.prefix, "launcher", LAUNCHER_NAME)]
        # one trajectory process per (host, restart) of the group's generators
        by_traj: dict[tuple[str, bool], list[RobotScenario]] = {}
        for r in group:
            by_traj.setdefault((home(self.sc, r.trajectory_host), r.trajectory_restart), []).append(r)
        for (where, restart), rs in by_traj.items():
            wait_for += self.trajectory(rs, where, restart).tokens
        # one process per controller name (and law, host, restart) of the group; a mid-run
        # start (start_at) is its own process
        by_ctrl: dict[tuple[str, str, str, bool], list[str]] = {}
        for r in group:
            for c in r.controllers:
                if c.start_at is None:
                    key = (c.name, c.law, home(self.sc, c.host), c.restart)
                    by_ctrl.setdefault(key, []).append(r.name)
        for (cname, law, where, restart), rnames in by_ctrl.items():
            wait_for += self.controller(rnames, cname, law, where, restart).tokens
        self.robot(group, wait_for)
        for r in group:
            for c in r.controllers:
                if c.start_at is not None:
                    self.controller([r.name], c.name, c.law, c.host, c.restart, c.start_at)


def launcher_link(links: str) -> str:
    """Peer links: the launcher's socket in the links folder ``links`` (its session listens
    there before any child starts; each child links to it, so the poses the launcher counts
    and the Selects it puts take no router hop)."""
    return f"unixsock-stream/{links}/launcher.sock"


def plan(sc: Scenario, host: str = "", ctx: RunContext | None = None) -> list[ProcessSpec]:
    """Every process of ``sc`` that host ``host`` ("" on a one-host run) starts or waits for,
    in start order: the router, the logger, the view (``ctx.view``), then per robot group its
    trajectory and controller processes and its robot process, then those of the component
    kinds with a planner entry (components/kinds.py: a plugin's, e.g. docs/extending.md's
    heartbeat)."""
    p = _Planner(sc, host, ctx or RunContext())
    p.router()
    logger = p.logger()
    if p.ctx.view is not None:
        p.view()
    for group in robot_groups(sc):
        p.group(group, logger)
    for kind in kinds().values():  # the kinds that plan themselves (a plugin's)
        if kind.plan is not None:
            kind.plan(sc, p)  # each spec through p.component
    return place(p.specs, p.ctx.cpus)


def launcher_cpus(specs: list[ProcessSpec]) -> tuple[int, ...]:
    """The CPUs the launcher itself runs on: with what the tick feeds (the logger's
    placement: it counts the poses too); empty: any."""
    return next((s.cpus for s in specs if s.kind == "logger" and not s.remote), ())


def place(specs: list[ProcessSpec], cpus: int) -> list[ProcessSpec]:
    """The specs on ``cpus`` CPUs (fewer than 2: as they are): each robot group's robot
    process and its controllers on CPU ``g % cpus`` for the g-th group — the two ends of a
    lockstep tick then wake each other on one CPU — and, with one group, every other process
    on the remaining CPUs (the logger, the trajectory, the router, the view, a plugin's: what
    the tick feeds, off the tick's CPU); with more groups those run anywhere."""
    if cpus < 2:
        return specs
    robots = [s for s in specs if s.kind in ROBOT_KINDS and not s.remote]
    cpu_of = {r: i % cpus for i, s in enumerate(robots) for r in s.robots}
    others = tuple(c for c in range(cpus) if c != 0) if len(robots) == 1 else ()
    out = []
    for s in specs:
        mine = {cpu_of[r] for r in s.robots if r in cpu_of}
        if s.remote:
            out.append(s)
        elif s.kind in (*ROBOT_KINDS, "controller") and len(mine) == 1:
            out.append(replace(s, cpus=(mine.pop(),)))
        else:
            out.append(replace(s, cpus=others))
    return out


# -- showing a plan (zentrack launch --plan) --------------------------------------------------


def plan_json(specs: list[ProcessSpec]) -> bytes:
    """The specs as a JSON array (``zentrack launch --plan --json``)."""
    return msgspec.json.encode(specs)


def _short(keys: Any, prefix: str) -> str:
    cut = len(prefix) + 1
    return ",".join(k[cut:] if k.startswith(prefix + "/") else k for k in keys) or "-"


def plan_table(specs: list[ProcessSpec], prefix: str) -> str:
    """A compact table of the plan: one line per process (keys shown under ``prefix/``)."""
    rows = [("label", "kind", "host", "token", "inputs -> outputs", "restart", "start_at",
             "cpus")]  # fmt: skip
    for s in specs:
        ins = " + ".join(_short(g, prefix) for g in s.inputs) or "-"
        token = _short(s.tokens, prefix) if s.tokens else "(ready line)"
        host = (s.host or "-") + (" (remote)" if s.remote else "")
        start = "-" if s.start_at is None else f"{s.start_at:g} s"
        cpus = ",".join(map(str, s.cpus)) or "any"
        rows.append((s.label, s.kind, host, token, f"{ins} -> {_short(s.outputs, prefix)}",
                     "yes" if s.restart else "no", start, cpus))  # fmt: skip
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=False)) + "  " + r[-1]
             for r in rows]  # fmt: skip
    return "\n".join(x.rstrip() for x in lines)


__all__ = ["ROBOT_KINDS", "ProcessSpec", "RunContext", "plan", "plan_json", "plan_table",
           "robot_groups"]  # fmt: skip
