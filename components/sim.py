"""``zentrack sim --scenario FILE --robot r1 [--timing lockstep|realtime]``: the simulated robot.

The robot integrates the plant (control/plant.py), and its safety layer (control/supervisor.py)
decides each tick which command reaches the actuator: only the selected controller's, limited,
with a deadman.  It publishes Pose (seq k, stamp k·T at tick k), Applied (exactly one per tick
with a pose) and Events (start, select, select_refused, switch, deadman, deadman_clear, timeout,
done, stopped; with ``[robots.shadow]`` also ``shadow``: a candidate's pass/fail changed,
control/shadow.py) on ``event``.

Timing (see docs/runtime.md):

- lockstep: publish pose k, wait (condition variable) for the selected controller's Twist with
  ``pose_seq == k`` up to ``lockstep_timeout``, decide (``decide_lockstep``), step the plant;
  tick k's Applied goes out just after pose k+1.  Same core calls in the same order as control/simulate.py.
- realtime: a drift-free 10 Hz Ticker; at tick k: begin_tick, step the plant over T with the
  command decided for tick k−1, publish pose k; when the selected controller's answer to pose k
  arrives → on_cmd + decide → Applied; without an answer by tick k+1 → decide(now) there (a
  command older than cmd_timeout gives the deadman's zero twist).

A Select takes effect at the first tick whose stamp is ≥ the Select's stamp, and never before
the next tick: an operator's select applies at the next tick; the launcher pre-stamps the
scenario's scheduled switches, so a lockstep run with switches is deterministic too.
Before tick 0 the robot waits (bounded) for every liveliness token given with ``--wait-for``.

The realtime loop, the safety layer and selection are shared with ``zentrack bridge ros2``
(components/bridge.py): the plant is one :class:`Backend` (:class:`PlantBackend`: measure =
step the model to tick k and read it, actuate = hold the command for the tick), a real robot
is another; :func:`run_robot` is the process body both use.  The state and the loops are in
components/tick_loop.py; here is the process: :class:`SimNode`, one robot on the Node context
(components/node.py: subscribers before the token, ``done`` last, one summary line).

``--robot r1,r2,…``: one process simulates each robot (a thread per robot's tick loop, one
session, one subscriber per topic routed by key: :class:`~zentrack.components.node.ByRobot`),
each with its own keys, token, Events and summary line, as if alone.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
from collections.abc import Callable
from typing import Any

import zenoh

from zentrack.components.backend import Backend, backends
from zentrack.components.common import (
    StopSignal,
    Ticker,
    add_common_args,
    session_config,
    setup_logging,
)
from zentrack.components.node import (
    LivenessWatch,
    RobotNode,
    add_scenario_args,
    robot_names,
    serve_nodes,
)
from zentrack.components.tick_loop import (
    Outputs,
    PlantBackend,
    Robot,
    rtt_stats,
    run_lockstep,
    run_realtime,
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
from zentrack.options import Parser

MakeBackend = Callable[[zenoh.Session, Outputs], Backend]


def plant_backend(r: Robot, log: Any) -> MakeBackend:
    """The backend of a robot this process simulates, as its kind in the registry builds it
    (components/backend.py: ``sim``, ``mujoco``, a plugin's that can step).  Raises
    ``ValueError`` for a kind that drives a real robot: ``zentrack bridge <kind>`` runs it."""
    name = r.spec.backend
    kind = backends()[name]
    if not kind.steppable:
        i = [x.name for x in r.sc.robots].index(r.keys.robot)
        raise ValueError(
            f"robots[{i}].backend: {name!r} drives a real robot (zentrack bridge {name} runs "
            f"it); to simulate it: --set robots.{i}.backend=sim"
        )
    opts = kind.options(r.spec.backend_options)

    def make(session: zenoh.Session, out: Outputs) -> Backend:
        return kind.make(session, out, r, opts, log)

    return make


class SimNode(RobotNode):
    """One robot of a sim (or bridge) process: its callbacks (commands, selects, the
    controllers' liveliness) and its core, :class:`Robot`, run by the tick loop on a backend
    (default: :func:`plant_backend`).  Before the token: the backend is prepared (alive =
    ready); after it: the waits (``--wait-for`` tokens, ``--expect-selects``), the start
    Event, the loop.  At the end: backend closed, ``stopped`` (unless every tick ran), then
    the node's ``done``."""

    has_loop = True

    def __init__(
        self,
        session: zenoh.Session,
        r: Robot,
        args: argparse.Namespace,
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
        self.args = args
        self.expect = expected_selects(args.expect_selects, r.keys.robot)
        self.make_backend = plant_backend(r, log) if make_backend is None else make_backend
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
        r, args = self.r, self.args
        self.alive_watch = LivenessWatch(session, r.keys.alive_controllers, r.on_alive)
        if self.waits is None and args.wait_for:
            self.waits, self.own_waits = LivenessWatch(session, args.wait_for), True
        self.backend = self.make_backend(session, self.out)
        why = self.backend.prepare(self.stop.event, args.wait_timeout)
        if why is not None and not self.stop.is_set():
            self.log.error("%s", why)
            self.rc, self.not_ready = 1, "not ready"
        super().announce(session)

    def _wake_on_stop(self) -> None:
        self.stop.wait()
        with self.r.cond:
            self.r.cond.notify_all()

    def run(self) -> None:
        r, args, stop = self.r, self.args, self.stop
        threading.Thread(target=self._wake_on_stop, daemon=True).start()
        if self.waits is not None and self.rc == 0:
            self.log.info("waiting for %d liveliness tokens", len(args.wait_for))
            missing = self.waits.wait_present(args.wait_for, args.wait_timeout, stop.event)
            if missing and not stop.is_set():
                self.log.error("not alive after %.0f s: %s", args.wait_timeout, sorted(missing))
                self.rc = 1
        if self.expect and self.rc == 0:
            with r.cond:
                got = r.wait_until(
                    lambda: r.arrivals >= self.expect or stop.is_set(), args.wait_timeout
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


def add_robot_args(ap: argparse.ArgumentParser, several: bool = False) -> None:
    """The flags of a robot component (sim and bridge alike)."""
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
        help="before tick 0, also wait until N (pre-stamped) selects have arrived (for one "
        "robot of several: ROBOT=N, repeatable)",
    )
    ap.add_argument(
        "--wait-timeout",
        type=float,
        default=60.0,
        help="bound on the wait for --wait-for tokens (s)",
    )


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


def main(argv: list[str] | None = None) -> int:
    ap = Parser(
        prog="zentrack sim",
        description="The simulated robot: integrates the plant; its safety layer decides each "
        "tick\nwhich command reaches the actuator (the selected controller's, limited, with "
        "a\ndeadman).  Publishes Pose, Applied and Events.  Started by zentrack launch.\n"
        "Details: docs/runtime.md, docs/control.md.",
        epilog="examples:\n  zentrack sim --scenario deploy/hotswap.toml --robot r1 "
        "--timing lockstep -e tcp/127.0.0.1:7447",
    )
    add_robot_args(ap, several=True)
    args = ap.parse_args(argv)
    log = setup_logging(args.log_level, f"{args.robot}/sim")
    try:
        names = robot_names(args.robot)
        several = len(names) > 1
        robots = [Robot(args, log, robot=n, name=n if several else None) for n in names]
        if several:
            everyone = [x.name for x in robots[0].sc.robots]
            for r in robots:
                r.phase = everyone.index(r.keys.robot) * r.T / len(everyone)
        for n in names:
            expected_selects(args.expect_selects, n)
        makers = [plant_backend(r, log) for r in robots]
    except (ValueError, KeyError) as e:
        log.error("%s", e)
        return 2
    if not several:
        return run_robot(args, robots[0], log, makers[0])

    def make(session: zenoh.Session, stop: StopSignal) -> list[SimNode]:
        # one watch of the --wait-for tokens for all the robots (see SimNode.waits)
        waits = LivenessWatch(session, args.wait_for) if args.wait_for else None
        nodes = [
            SimNode(session, r, args, stop, log, m, waits)
            for r, m in zip(robots, makers, strict=True)
        ]
        nodes[0].own_waits = waits is not None
        return nodes

    return serve_nodes(session_config(args), log, make)


def run_robot(
    args: argparse.Namespace, r: Robot, log: Any, make_backend: MakeBackend | None = None
) -> int:
    """The body of a one-robot process (sim, bridge): its session and :class:`SimNode` on a
    backend (default: :func:`plant_backend`)."""
    return serve_nodes(
        session_config(args), log, lambda session, stop: [SimNode(session, r, args, stop, log, make_backend)]
    )


__all__ = [
    "Outputs",
    "PlantBackend",
    "Robot",
    "SimNode",
    "add_robot_args",
    "expected_selects",
    "main",
    "run_lockstep",
    "run_realtime",
    "run_robot",
]


if __name__ == "__main__":
    sys.exit(main())
