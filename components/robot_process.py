"""The robot process: one robot (or several, ``--robot r1,r2``) on a backend — the simulator
(``zentrack sim``), a physics plant, a ROS 2 robot or a plugin's (``zentrack bridge KIND``).
Both commands are entry points of this one process: flags (or the launcher's one JSON
argument) → :class:`RobotProcessConfig`, resolved once in ``main`` → :func:`run`.

:func:`run` loads the scenario once (or builds the typed standalone one:
:func:`standalone_scenario`), builds each robot's :class:`~zentrack.components.tick_loop.Robot`
and its backend as the backend's kind in the registry makes it (components/backend.py:
:func:`robot_backend`), and serves them on one session as :class:`SimNode`\\ s (the Node
context, components/node.py: subscribers before the token, ``done`` last, one summary line
per robot).  Lockstep runs for every backend that can step (``BackendKind.steppable``: the
robot tick steps its plant, as ``zentrack simulate`` does); realtime for every backend (the
backend measures and actuates).  Both loops decide each tick with the same pure call,
``control/robot.py``'s :func:`~zentrack.control.robot.decide_tick` (fallback → decide →
shadow).

The launcher gives a child its config as ONE argument, ``--config-json '{...}'`` (the JSON of
:class:`RobotProcessConfig`): a plan stays pure data (``zentrack launch --plan`` writes no
file; the argument is the config, visible in ``launch.log``), and no flag is re-serialised.
"""

from __future__ import annotations

import argparse
import math
import threading
from collections.abc import Callable, Mapping
from typing import Annotated, Any, Literal

import msgspec
import zenoh

from zentrack.components.backend import Backend, backends
from zentrack.components.common import (
    SessionConfig,
    StopSignal,
    Ticker,
    add_common_args,
    robots_label,
    session_config,
    setup_logging,
)
from zentrack.components.kinds import add_config_json, encode_config, parse_config
from zentrack.components.node import (
    LivenessWatch,
    RobotNode,
    add_scenario_args,
    load_scenario_arg,
    robot_names,
    serve_nodes,
)
from zentrack.components.tick_loop import Outputs, Robot, rtt_stats, run_lockstep, run_realtime
from zentrack.config.scenario import (
    ControllerScenario,
    RobotScenario,
    Scenario,
    load_scenario,
    scenario_to_dict,
    validate,
)
from zentrack.control import fallback as fb
from zentrack.control import shadow as shd
from zentrack.messages.wire import (
    EVENT_DONE,
    TOPIC_CMD,
    TOPIC_SELECT,
    TOPIC_STATE,
    ControllerState,
    Select,
    Twist,
)
from zentrack.options import fail

MakeBackend = Callable[[zenoh.Session, Outputs], Backend]
#: bound on the wait for the ``wait_for`` tokens and the expected selects (s)
WAIT_TIMEOUT = 60.0
#: the controller of a standalone robot (no scenario file): a fixed law
STANDALONE_LAW = "fixed"


def _d(text: str) -> msgspec.Meta:
    return msgspec.Meta(description=text)


class RobotProcessConfig(
    msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True, omit_defaults=True
):
    """Everything a robot process needs, resolved once in ``main`` (from its flags:
    :func:`config_from_args`; from the launcher: ``--config-json``)."""

    session: Annotated[SessionConfig, _d("the Zenoh session and key prefix")]
    robots: Annotated[tuple[str, ...], _d("the robots this process serves (scenario names)")]
    component: Annotated[
        Literal["sim", "bridge"],
        _d("the process kind in tokens and Event sources: sim (zentrack sim) or bridge"),
    ] = "sim"
    backend: Annotated[
        str | None,
        _d("the backend kind every robot runs on (zentrack bridge KIND); None: each robot's"),
    ] = None
    name: Annotated[str | None, _d("this process's name (one robot: its name by default)")] = None
    scenario: Annotated[
        str | None, _d("scenario file (.toml, or the launcher's .json); None: standalone")
    ] = None
    overrides: Annotated[tuple[str, ...], _d("scenario overrides (--set FIELD=VALUE)")] = ()
    timing: Annotated[
        Literal["lockstep", "realtime"] | None, _d("timing mode; None: the scenario's")
    ] = None
    selected: Annotated[str | None, _d("the controller selected at start; None: scenario's")] = (
        None
    )
    wait_for: Annotated[tuple[str, ...], _d("liveliness tokens to wait for before tick 0")] = ()
    expect_selects: Annotated[
        dict[str, int], _d("per robot: pre-stamped selects to wait for before tick 0")
    ] = {}
    wait_timeout: Annotated[float, _d("bound on those waits (s)"), msgspec.Meta(gt=0)] = (
        WAIT_TIMEOUT
    )
    backend_options: Annotated[
        dict[str, Any], _d("backend options over each robot's [robots.backend_options]")
    ] = {}


def config_json(cfg: RobotProcessConfig) -> str:
    """The config as the one JSON argument a launched robot process gets (``--config-json``)."""
    return encode_config(cfg)


def decode_config(text: str) -> RobotProcessConfig:
    """``--config-json``'s config; ``ValueError`` naming the field when it is not one."""
    return parse_config(text, RobotProcessConfig)


# ---------------------------------------------------------------------------------------------
# flags → config
# ---------------------------------------------------------------------------------------------


def add_robot_args(ap: argparse.ArgumentParser, several: bool = False) -> None:
    """The flags of the robot process (sim and bridge alike), and ``--config-json``."""
    add_common_args(ap, several=several)
    ap.set_defaults(timing=None)  # default: the scenario's
    add_scenario_args(ap)
    ap.add_argument("--selected", default=None, help="controller selected at start")
    ap.add_argument(
        "--wait-for",
        action="append",
        default=[],
        metavar="KEY",
        help="liveliness token to wait for before tick 0 (repeatable)",
    )
    ap.add_argument(
        "--expect-selects",
        action="append",
        default=[],
        metavar="[ROBOT=]N",
        help="before tick 0, also wait for N pre-stamped selects (ROBOT=N: one robot's)",
    )
    ap.add_argument(
        "--wait-timeout",
        type=float,
        default=WAIT_TIMEOUT,
        metavar="S",
        help="bound on the wait for --wait-for tokens (s)",
    )
    add_config_json(ap)


def expected_selects(values: list[str], robot: str) -> int:
    """``--expect-selects N`` (every robot) / ``ROBOT=N``: the count for ``robot``."""
    n = 0
    for v in values:
        who, _, count = v.rpartition("=")
        try:
            k = int(count)
        except ValueError:
            raise ValueError(f"--expect-selects {v!r}: expected N or ROBOT=N") from None
        if who in ("", robot):
            n = k
    return n


def config_from_args(
    ap: argparse.ArgumentParser,
    args: argparse.Namespace,
    component: Literal["sim", "bridge"],
    backend: str | None = None,
    backend_options: Mapping[str, Any] | None = None,
) -> RobotProcessConfig:
    """The process's config from its flags (``ap``: the parser that read them), or, with
    ``--config-json``, that config — given alone: another flag with it is an error.
    ``ValueError`` naming the flag."""
    if args.config_json is not None:
        given = sorted(
            f"--{k.replace('_', '-')}"
            for k, v in vars(args).items()
            if k not in ("config_json", "kind", "parser_of_kind") and v != ap.get_default(k)
        )
        if given:
            raise ValueError(f"--config-json: give it alone (also given: {' '.join(given)})")
        cfg = decode_config(args.config_json)
        if cfg.component != component or (backend is not None and cfg.backend != backend):
            raise ValueError(
                f"--config-json: a {cfg.component} {cfg.backend or ''} config given to "
                f"zentrack {component} {backend or ''}".replace("  ", " ")
            )
        return cfg
    robots = tuple(robot_names(args.robot))
    expect = {n: expected_selects(args.expect_selects, n) for n in robots}
    return RobotProcessConfig(
        session=session_config(args),
        robots=robots,
        component=component,
        backend=backend,
        name=args.name,
        scenario=args.scenario,
        overrides=tuple(args.overrides),
        timing=args.timing,
        selected=args.selected,
        wait_for=tuple(args.wait_for),
        expect_selects={n: k for n, k in expect.items() if k},
        wait_timeout=args.wait_timeout,
        backend_options={k: v for k, v in (backend_options or {}).items() if v is not None},
    )


# ---------------------------------------------------------------------------------------------
# config → robots and backends
# ---------------------------------------------------------------------------------------------


def standalone_scenario(robots: tuple[str, ...], selected: str | None) -> Scenario:
    """The scenario of robots run without a scenario file: defaults, one controller each
    (``selected``, else ``fixed``) of the fixed law.  Built typed and checked by the
    scenario's own :func:`~zentrack.config.scenario.validate` (no document)."""
    sel = selected or STANDALONE_LAW
    ctrl = ControllerScenario(name=sel, law=STANDALONE_LAW)
    rs = tuple(RobotScenario(name=n, selected=sel, controllers=(ctrl,)) for n in robots)
    return validate(Scenario(name="standalone", robots=rs))


def scenario_of(cfg: RobotProcessConfig) -> Scenario:
    """The process's scenario, once: its file with the overrides, or the standalone one —
    with ``--set`` overrides applied by the scenario's own override rules (the one place a
    typed scenario goes back through them: an override is a path into its table)."""
    if cfg.scenario:
        sc: Scenario = load_scenario_arg(cfg.scenario, cfg.overrides)
        return sc
    sc = standalone_scenario(cfg.robots, cfg.selected)
    return load_scenario(scenario_to_dict(sc), cfg.overrides) if cfg.overrides else sc


def robots_of(cfg: RobotProcessConfig, log: Any, sc: Scenario | None = None) -> list[Robot]:
    """The :class:`Robot` of each robot served (``sc``: default :func:`scenario_of`); with
    several, their realtime clocks are spread over the period (``Robot.phase``)."""
    sc = scenario_of(cfg) if sc is None else sc
    several = len(cfg.robots) > 1
    robots = [
        Robot(
            sc,
            n,
            log,
            prefix=cfg.session.prefix,
            component=cfg.component,
            name=n if several else cfg.name,
            timing=cfg.timing,
            selected=cfg.selected,
            backend=cfg.backend,
        )
        for n in cfg.robots
    ]
    if several:
        everyone = [x.name for x in sc.robots]
        for r in robots:
            r.phase = everyone.index(r.keys.robot) * r.T / len(everyone)
    return robots


def robot_backend(r: Robot, cfg: RobotProcessConfig, log: Any) -> MakeBackend:
    """The backend of robot ``r`` as its kind in the registry builds it (components/backend.py:
    ``sim``, ``mujoco``, ``ros2``, a plugin's), with its options (the scenario's, then the
    config's) checked and the kind's ``preflight`` run — before any session opens.
    ``ValueError``: ``zentrack sim`` given a kind that drives a real robot (it says which
    process runs it), lockstep on a kind that cannot step, bad options."""
    name = r.spec.backend
    kind = backends()[name]
    if not kind.steppable and cfg.component == "sim":
        i = [x.name for x in r.sc.robots].index(r.keys.robot)
        raise ValueError(
            f"robots[{i}].backend: {name!r} drives a real robot (zentrack bridge {name} runs "
            f"it); to simulate it: --set robots.{i}.backend=sim"
        )
    if not kind.steppable and r.timing != "realtime":
        raise ValueError(
            f'backend {name!r} drives a real robot, in realtime only: timing is {r.timing!r} '
            '(use timing = "realtime" or zentrack launch --realtime)'
        )
    table = {**r.spec.backend_options, **cfg.backend_options}
    try:
        opts = kind.options(table)
    except (TypeError, ValueError) as e:  # the flags' options name themselves
        raise ValueError(str(e) if cfg.backend_options else f"backend_options.{e}") from None
    if kind.preflight is not None:
        kind.preflight(opts)

    def make(session: zenoh.Session, out: Outputs) -> Backend:
        return kind.build(session, out, r, opts, log)

    return make



class SimNode(RobotNode):
    """One robot of a sim (or bridge) process: its callbacks (commands, selects, the
    controllers' liveliness) and its core, :class:`Robot`, run by the tick loop on a backend
    (default: :func:`robot_backend`).  Before the token: the backend is prepared (alive =
    ready); after it: the waits (``--wait-for`` tokens, ``--expect-selects``), the start
    Event, the loop.  At the end: backend closed, ``stopped`` (unless every tick ran), then
    the node's ``done``."""

    has_loop = True

    def __init__(
        self,
        session: zenoh.Session,
        r: Robot,
        cfg: RobotProcessConfig,
        stop: StopSignal,
        log: Any,
        make_backend: MakeBackend | None = None,
        waits: LivenessWatch | None = None,
    ) -> None:
        self.component = r.component  # "sim" or "bridge": liveliness token, Event.source
        super().__init__(session, r.keys, r.name, stop, log)
        self.r = r
        self.rejections = r.rejections  # one count of malformed input: callbacks and backend
        self.out = Outputs(session, r, self.ev_pub)
        self.publishers = [self.out.pose, self.out.applied]
        self.cfg = cfg
        self.expect = cfg.expect_selects.get(r.keys.robot, 0)
        self.make_backend = robot_backend(r, cfg, log) if make_backend is None else make_backend
        self.backend: Backend | None = None
        #: the --wait-for tokens: the node's own watch, or (several robots) one for all,
        #: held by the first node (not one per robot: N robots × the group's tokens would be
        #: N² liveliness subscribers, each with its callback thread)
        self.waits = waits
        self.own_waits = False
        self.alive_watch: LivenessWatch | None = None
        self.completed = False
        self.ticker: Ticker | None = None
        self.not_ready = "liveliness wait timed out"

    # ---- callbacks (Zenoh threads) ------------------------------------------------------

    def topics(self) -> list[tuple[str, Callable[[Any], None]]]:
        topics: list[tuple[str, Callable[[Any], None]]] = [
            (TOPIC_CMD, self.on_cmd),
            (TOPIC_SELECT, self.on_select),
        ]
        if self.r.needs_state:  # the fallback rules read the controllers' ControllerState
            topics.append((TOPIC_STATE, self.on_state))
        return topics

    def on_cmd(self, sample: zenoh.Sample) -> None:
        tw = self.take(sample, Twist)
        if tw is not None:  # the key names the source, not the payload
            self.r.on_twist(str(sample.key_expr).rsplit("/", 1)[1], tw)

    def on_state(self, sample: zenoh.Sample) -> None:
        st = self.take(sample, ControllerState)
        if st is not None:
            self.r.on_state(str(sample.key_expr).rsplit("/", 1)[1], st)

    def on_select(self, sample: zenoh.Sample) -> None:
        sel = self.take(sample, Select)
        if sel is not None:
            self.r.on_select(sel)

    # ---- lifetime -----------------------------------------------------------------------

    def announce(self, session: zenoh.Session) -> None:
        r, cfg = self.r, self.cfg
        self.alive_watch = LivenessWatch(session, r.keys.alive_controllers, r.on_alive)
        if self.waits is None and cfg.wait_for:
            self.waits, self.own_waits = LivenessWatch(session, cfg.wait_for), True
        self.backend = self.make_backend(session, self.out)
        why = self.backend.prepare(self.stop.event, cfg.wait_timeout)
        if why is not None and not self.stop.is_set():
            self.log.error("%s", why)
            self.rc, self.not_ready = 1, "not ready"
        super().announce(session)

    def _wake_on_stop(self) -> None:
        self.stop.wait()
        with self.r.cond:
            self.r.cond.notify_all()

    def run(self) -> None:
        r, cfg, stop = self.r, self.cfg, self.stop
        threading.Thread(target=self._wake_on_stop, daemon=True).start()
        if self.waits is not None and self.rc == 0:
            self.log.info("waiting for %d liveliness tokens", len(cfg.wait_for))
            missing = self.waits.wait_present(cfg.wait_for, cfg.wait_timeout, stop.event)
            if missing and not stop.is_set():
                self.log.error("not alive after %.0f s: %s", cfg.wait_timeout, sorted(missing))
                self.rc = 1
        if self.expect and self.rc == 0:
            with r.cond:
                got = r.wait_until(
                    lambda: r.arrivals >= self.expect or stop.is_set(), cfg.wait_timeout
                )
            if not got:
                self.log.warning(
                    "only %d of %d scheduled selects arrived before tick 0",
                    r.arrivals,
                    self.expect,
                )
        if stop.is_set() or self.rc != 0:
            return
        self.log.info(
            "%s: %d ticks of %g s, %s, selected %s", r.spec.name, r.n, r.T, r.timing, r.sv.selected
        )
        start = f"{r.timing}, {r.n} ticks of {r.T:g} s, selected {r.sv.selected}"
        self.out.events(0.0, [("start", start)])
        if r.timing == "lockstep":
            self.completed = run_lockstep(r, self.out, stop.event)
        else:
            assert self.backend is not None  # announce built it
            self.completed, self.ticker = run_realtime(r, self.out, stop.event, self.backend)

    def close(self) -> None:
        r = self.r
        try:
            if self.backend is not None:
                self.backend.close()
        finally:
            self.last_stamp = (r.n - 1) * r.T if self.completed else max(r.k, 0) * r.T
            if not self.completed:
                why = f"signal {self.stop.signum}" if self.stop.is_set() else self.not_ready
                self.out.events(self.last_stamp, [("stopped", f"{why} at tick {r.k}")])
            self.log.info("t=%.2f %s: %s", self.last_stamp, EVENT_DONE, self.done_detail())
            super().close()  # subscribers, then 'done' (the very last message), then the token
            if self.alive_watch is not None:
                self.alive_watch.undeclare()
            if self.waits is not None and self.own_waits:
                self.waits.undeclare()

    # ---- summary ------------------------------------------------------------------------

    def done_detail(self) -> str:
        r = self.r
        return f"completed {r.n} ticks" if self.completed else f"stopped at tick {r.k}"

    def head(self) -> dict[str, Any]:
        return {"timing": self.r.timing, "completed": self.completed}

    def counters(self) -> dict[str, Any]:
        r, sv, ticker = self.r, self.r.sv, self.ticker
        extra: dict[str, Any] = {}
        if ticker is not None and ticker.lateness:
            lat = sorted(ticker.lateness)
            p99 = lat[min(len(lat) - 1, math.ceil(0.99 * len(lat)) - 1)]
            extra = {"missed_ticks": ticker.missed, "late_p99_ms": round(1e3 * p99, 3)}
        if r.answer_rtt:
            extra["answer_rtt_ms"] = {c: rtt_stats(v) for c, v in sorted(r.answer_rtt.items())}
        if self.backend is not None:
            extra.update(self.backend.summary())
        if r.safety.accel is not None:  # ticks the acceleration limits changed v, ω
            extra.update(sat_dv=sv.sat_dv, sat_dw=sv.sat_dw)
        if r.shadow is not None:  # the candidates' shadow totals (control/shadow.py)
            extra["shadow"] = shd.totals(r.shadow, r.T)
        if r.fallback is not None:  # fallbacks, returns, which rule fired how often
            extra.update(fb.summary(r.fallback, sv.fallback))
            if r.stateless:  # lockstep: answered without a ControllerState (not waited for)
                extra["stateless"] = sorted(r.stateless)
        return {
            "switches": sv.switches,
            "deadman_events": sv.deadman_events,
            "timeouts": sv.timeouts,
            "refused_selects": sv.refused_selects,
            "old_cmds": sv.old_cmds,
            "stale_cmds": sv.stale_cmds,
            **r.stats,
            **extra,
        }




# ---------------------------------------------------------------------------------------------
# the process
# ---------------------------------------------------------------------------------------------


def run(cfg: RobotProcessConfig, log: Any = None) -> int:
    """The robot process: its robots and their backends (a bad one: its one-line error, exit
    2, before any session opens), then its nodes on one session (:func:`serve_nodes`)."""
    label = f"{robots_label(cfg.robots)}/{cfg.component}"
    log = setup_logging(cfg.session.log_level, label) if log is None else log
    try:
        robots = robots_of(cfg, log)
        makers = [robot_backend(r, cfg, log) for r in robots]
    except (ValueError, KeyError) as e:
        fail(f"zentrack {cfg.component}" + (f" {cfg.backend}" if cfg.backend else ""), str(e))

    def make(session: zenoh.Session, stop: StopSignal) -> list[SimNode]:
        # one watch of the wait_for tokens for all the robots (see SimNode.waits)
        several = len(robots) > 1
        waits = LivenessWatch(session, cfg.wait_for) if cfg.wait_for and several else None
        nodes = [
            SimNode(session, r, cfg, stop, log, m, waits)
            for r, m in zip(robots, makers, strict=True)
        ]
        nodes[0].own_waits = waits is not None
        return nodes

    return serve_nodes(cfg.session, log, make)


def main_of(
    ap: argparse.ArgumentParser,
    argv: list[str] | None,
    component: Literal["sim", "bridge"],
    options: Callable[[argparse.Namespace], Mapping[str, Any]] | None = None,
) -> int:
    """A robot process's ``main``: flags (``ap``'s; the parser of the backend kind when one is
    named, ``bridge KIND``) → :class:`RobotProcessConfig` → :func:`run`.  ``options``: the
    backend options the flags give (the ROS 2 transport flags)."""
    args = ap.parse_args(argv)
    sub = getattr(args, "parser_of_kind", ap)
    backend = getattr(args, "kind", None)
    try:
        opts = options(args) if options is not None and args.config_json is None else None
        cfg = config_from_args(sub, args, component, backend, opts)
    except ValueError as e:
        fail(ap.prog, str(e))
    return run(cfg)


__all__ = [
    "RobotProcessConfig",
    "SimNode",
    "add_robot_args",
    "config_from_args",
    "config_json",
    "decode_config",
    "expected_selects",
    "main_of",
    "robot_backend",
    "robots_of",
    "run",
    "scenario_of",
    "standalone_scenario",
]
