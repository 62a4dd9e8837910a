"""``zentrack sim --scenario FILE --robot r1 [--timing lockstep|realtime]``: the simulated robot.

The robot integrates the plant (control/plant.py), and its safety layer (control/supervisor.py)
decides each tick which command reaches the actuator: only the selected controller's, limited,
with a deadman.  It publishes Pose (seq k, stamp k·T at tick k), Applied (exactly one per tick
with a pose) and Events (start, select, select_refused, switch, deadman, deadman_clear, timeout,
done, stopped) on ``event``.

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
is another; :func:`run_robot` is the process body both use.

``--robot r1,r2,…``: one process simulates each robot (a thread per robot's tick loop, one
session, one subscriber per topic routed by key: :class:`~zentrack.components.node.ByRobot`),
each with its own keys, token, Events and summary line, as if alone.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

import zenoh

from zentrack.components.backend import Backend
from zentrack.components.common import (
    Rejections,
    SeqPublisher,
    StopSignal,
    Ticker,
    add_common_args,
    decode_or_reject,
    open_session,
    print_summary,
    setup_logging,
    zenoh_config,
)
from zentrack.components.node import (
    ByRobot,
    Counts,
    LivenessWatch,
    add_scenario_args,
    load_scenario_arg,
    robot_names,
)
from zentrack.control import supervisor as sup
from zentrack.control.laws import PoseIn
from zentrack.control.plant import plant_init, plant_measure, plant_step
from zentrack.control.robot import RobotState, dropout_tick, end_tick, start_tick
from zentrack.control.spec import initial_pose, n_ticks
from zentrack.messages.wire import (
    EVENT_DONE,
    TOPIC_CMD,
    TOPIC_SELECT,
    Applied,
    Event,
    Keys,
    Pose,
    Select,
    Twist,
    event_source,
    every_robot,
)

#: a select stamped within this of a tick's stamp belongs to that tick (as in simulate.py)
STAMP_EPS = 1e-9
#: longest the main thread blocks at once (see Robot.wait_until)
WAIT_SLICE = 0.2
#: realtime: how many recent poses' publish times a robot keeps (a command answering an
#: older one is stale by far: 64 ticks is 6.4 s at 10 Hz, cmd_timeout is 0.3 s)
POSE_TIMES_KEPT = 64
#: realtime: how many answer round trips per controller the summary's percentiles cover
RTT_KEPT = 10_000
#: the deadman wakes this long after a command's cmd_timeout (decide() needs age > timeout)
STALE_EPS = 1e-4


class Robot:
    """State shared between the tick loop (main thread) and Zenoh's callback threads."""

    def __init__(
        self,
        args: argparse.Namespace,
        log: Any,
        component: str = "sim",
        robot: str | None = None,
        name: str | None = None,
    ) -> None:
        robot = args.robot if robot is None else robot
        self.log = log
        self.component = component  # "sim" or "bridge": liveliness token, Event.source
        if args.scenario:
            sc = load_scenario_arg(args.scenario, args.overrides)
        else:
            sel = args.selected or "fixed"
            doc = {
                "name": "standalone",
                "robots": [
                    {
                        "name": robot,
                        "selected": sel,
                        "controllers": [{"name": sel, "law": "fixed"}],
                    }
                ],
            }
            sc = load_scenario_arg_dict(doc, args.overrides)
        self.sc = sc
        self.spec = sc.robot(robot)
        self.T = sc.T
        self.n = n_ticks(sc.duration, sc.T)
        self.timing = args.timing or sc.timing
        self.lockstep_timeout = sc.lockstep_timeout
        self.name = name or args.name or robot
        self.source = event_source(component, self.name)
        selected = args.selected or self.spec.selected or self.spec.controllers[0].name
        self.keys = Keys(robot, args.prefix)
        self.safety = self.spec.safety
        self.plant = plant_init(self.spec.plant, initial_pose(self.spec), sc.seed)

        self.cond = threading.Condition()
        self.sv = sup.init(selected)
        self.k = -1  # tick in progress (pose published, waiting for the answer)
        self.t0 = time.monotonic()  # realtime clock origin (reset at tick 0)
        self.selects: list[tuple[float, int, str]] = []
        self.arrivals = 0
        self.alive: set[str] = set()
        self.rejections = Rejections(log)
        self.received = Counts()
        self.stats = {"ticks": 0, "dropouts": 0, "late_answers": 0}
        #: realtime: when (robot clock) each recent pose went out, by seq — a command's age
        #: counts from its pose's (one clock, this robot's; see control/supervisor.py)
        self.pose_times: dict[int, float] = {}
        #: realtime: pose out → its answer in, per controller (s, this robot's clock only: the
        #: round trip through every host on the way, whatever their clocks say); the last
        #: RTT_KEPT of each, so an hours-long session does not grow without bound
        self.answer_rtt: dict[str, deque[float]] = {}
        #: realtime: the tick clock starts this long after "go" (s).  A process serving
        #: several robots spreads them over the period (robot i of n at i·T/n): their ticks,
        #: and the answers they wait for, do not all queue for one GIL at the same instant
        self.phase = 0.0

    # ---- callbacks (Zenoh threads) ------------------------------------------------------

    def now(self) -> float:
        return time.monotonic() - self.t0

    def on_cmd(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        self.received.add(key)
        tw = decode_or_reject(Twist, sample, self.rejections)
        if tw is None:
            return
        controller = key.rsplit("/", 1)[1]  # the key names the source, not the payload
        with self.cond:
            if self.timing == "realtime":
                now, since = self.now(), self.pose_times.get(tw.pose_seq)
                if since is not None:
                    rtts = self.answer_rtt.get(controller)
                    if rtts is None:
                        rtts = self.answer_rtt[controller] = deque(maxlen=RTT_KEPT)
                    rtts.append(now - since)
                self.sv, recorded = sup.on_cmd_at(
                    self.sv, self.safety, controller, tw.v, tw.w, tw.pose_seq, since, now
                )
                if not recorded:
                    return
            else:
                self.sv = sup.on_cmd(self.sv, controller, tw.v, tw.w, tw.pose_seq, self.k * self.T)
            if controller == self.sv.selected and tw.pose_seq == self.k:
                self.cond.notify_all()
            elif controller == self.sv.selected and tw.pose_seq < self.k:
                self.stats["late_answers"] += 1

    def on_select(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        self.received.add(key)
        sel = decode_or_reject(Select, sample, self.rejections)
        if sel is None:
            return
        with self.cond:
            self.arrivals += 1
            self.selects.append((sel.stamp, self.arrivals, sel.controller))
            self.cond.notify_all()

    def on_alive(self, key: str, alive: bool) -> None:
        name = key.rsplit("/", 1)[1]
        with self.cond:
            (self.alive.add if alive else self.alive.discard)(name)
        self.log.info("controller %s %s", name, "alive" if alive else "gone")

    # ---- tick-loop helpers (main thread, called with self.cond held) --------------------

    def due_selects(self, k: int) -> list[tuple[str, str]]:
        """on_select for every select due at tick k, in (stamp, arrival) order; the events."""
        tk = k * self.T
        due = sorted(s for s in self.selects if s[0] <= tk + STAMP_EPS)
        self.selects = [s for s in self.selects if s[0] > tk + STAMP_EPS]
        events = []
        for _, _, name in due:
            self.sv, ok, reason = sup.on_select(self.sv, name, frozenset(self.alive))
            events.append(("select" if ok else "select_refused", reason))
        return events

    def wait_until(self, pred: Any, timeout: float) -> bool:
        """``cond.wait_for`` in bounded slices (called with the condition held): CPython runs
        a signal handler only once the main thread is back in the interpreter."""
        deadline = time.monotonic() + timeout
        while not pred():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self.cond.wait(min(left, WAIT_SLICE))
        return True

    def answered(self, k: int) -> bool:
        cmd = self.sv.latest.get(self.sv.selected)
        return cmd is not None and cmd.pose_seq == k

    def stale_at(self) -> float:
        """Monotonic time when the selected controller's latest command goes stale (inf: no
        command yet, or the deadman already holds the robot)."""
        cmd = self.sv.latest.get(self.sv.selected)
        if cmd is None or self.sv.deadman:
            return math.inf
        return self.t0 + cmd.since + self.safety.cmd_timeout + STALE_EPS

    def wait_answer(self, k: int, deadline: float, stop: threading.Event, after_gap: bool) -> None:
        """Realtime: wait until the selected controller answers tick k, the next tick is due,
        or its latest command goes stale — then the deadman acts at once, not at the next
        tick (a robot stops at most ``cmd_timeout`` after the pose of the last command it
        applied, plus the time to its next pose).  A command already stale when the pose went
        out decides at once too — except right after ticks without a pose (``after_gap``:
        drop-outs, or a frozen process), which nobody could answer: then the controller gets
        the tick to answer."""
        t_pose = time.monotonic()
        while True:
            stale = self.stale_at()
            if stale <= t_pose and not after_gap:
                return
            until = deadline if stale <= t_pose else min(deadline, stale)
            if self.wait_until(lambda: self.answered(k) or stop.is_set(), until - time.monotonic()):
                return
            now = time.monotonic()
            if now >= deadline or t_pose < self.stale_at() <= now:
                return


def rtt_stats(values: Iterable[float]) -> dict[str, float]:
    """p50 / p99 / max of round trips, in ms (nearest rank)."""
    v = sorted(values)

    def rank(q: float) -> float:
        return round(1e3 * v[min(len(v) - 1, max(0, math.ceil(q * len(v)) - 1))], 3)

    return {"n": len(v), "p50": rank(0.5), "p99": rank(0.99), "max": round(1e3 * v[-1], 3)}


def load_scenario_arg_dict(doc: dict[str, Any], overrides: list[str]) -> Any:
    from zentrack.components.scenario import load_scenario

    return load_scenario(doc, overrides)


class Outputs:
    def __init__(self, session: zenoh.Session, robot: Robot) -> None:
        k = robot.keys
        self.robot = robot
        self.pose = SeqPublisher(session, k.pose)
        self.applied = SeqPublisher(session, k.applied)
        self.event = SeqPublisher(session, k.event)

    def events(self, stamp: float, events: tuple[tuple[str, str], ...] | list) -> None:
        for kind, detail in events:
            level = 30 if kind in ("deadman", "select_refused", "timeout") else 20
            self.robot.log.log(level, "t=%.2f %s: %s", stamp, kind, detail)
            self.event.put(
                Event(
                    stamp=stamp,
                    seq=self.event.next_seq(),
                    kind=kind,
                    detail=detail,
                    source=self.robot.source,
                )
            )

    def put_pose(self, k: int, stamp: float, p: Any) -> None:
        self.pose.put(Pose(stamp=stamp, seq=k, x=p.x, y=p.y, theta=p.theta, v=p.v, w=p.w))

    def put_applied(self, k: int, stamp: float, d: sup.Decision) -> None:
        self.applied.put(
            Applied(
                stamp=stamp,
                seq=self.applied.next_seq(),
                v=d.v,
                w=d.w,
                controller=d.source,
                saturated=d.saturated,
                pose_seq=k,
                selected=d.selected,
                sat_v=d.sat_v,
                sat_w=d.sat_w,
                cmd_seq=d.cmd_seq,
            )
        )


def run_lockstep(r: Robot, out: Outputs, stop: threading.Event) -> bool:
    """The robot is the clock.  Returns True when all ticks ran.  Each tick is
    ``control/robot.py``'s, as in ``zentrack simulate``: only the answers come over Zenoh.

    Tick k's Applied (and its Events) go out just after pose k+1, not before it: the next
    pose is on the critical path of the run, the record of the last decision is not (readers
    align Applied by ``pose_seq``; each key's order is unchanged)."""
    held = (0.0, 0.0)
    deferred: tuple[int, float, sup.Decision] | None = None

    def flush() -> None:
        nonlocal deferred
        if deferred is not None:
            k_, tk_, dec_ = deferred
            deferred = None
            out.put_applied(k_, tk_, dec_)
            out.events(tk_, dec_.events)

    try:
        for k in range(r.n):
            if stop.is_set():
                return False
            tk = k * r.T
            with r.cond:
                ev = r.due_selects(k)
                rs, p, ev2 = start_tick(r.spec, RobotState(r.plant, r.sv, held))
                r.sv, r.plant = rs.sv, rs.plant
            r.stats["ticks"] += 1
            if p is None:  # drop-out: nothing published, the last command is held
                flush()
                out.events(tk, [*ev, *ev2])
                r.stats["dropouts"] += 1
                r.plant = dropout_tick(r.spec, rs, r.T).plant
                continue
            with r.cond:
                r.k = k
            out.put_pose(k, tk, p)
            flush()
            out.events(tk, [*ev, *ev2])
            with r.cond:
                r.wait_until(lambda k=k: r.answered(k) or stop.is_set(), r.lockstep_timeout)
                if stop.is_set():
                    return False
                rs, dec = end_tick(r.spec, RobotState(r.plant, r.sv, held), k, r.T)
                r.sv, r.plant, held = rs.sv, rs.plant, rs.held
            deferred = (k, tk, dec)
        return True
    finally:
        flush()


class PlantBackend(Backend):
    """The simulated plant: tick k's command is integrated over the tick (at the start of tick
    k + 1, over the ticks since the last one); a drop-out holds the last command.  After a gap
    longer than ``cmd_timeout`` (the process was frozen or starved: ticks skipped) the command
    is held for ``cmd_timeout`` only, then zero — what a robot's own deadman allows."""

    def __init__(self, r: Robot) -> None:
        self.r = r
        self.held = (0.0, 0.0)
        self.k_prev: int | None = None

    def measure(self, k: int) -> PoseIn | None:
        r = self.r
        if self.k_prev is not None:
            dt = (k - self.k_prev) * r.T
            hold = min(dt, max(r.T, r.safety.cmd_timeout))
            r.plant = plant_step(r.spec.plant, r.plant, self.held[0], self.held[1], hold)
            if dt > hold:
                r.plant = plant_step(r.spec.plant, r.plant, 0.0, 0.0, dt - hold)
        self.k_prev = k
        return plant_measure(r.spec.plant, r.plant)

    def actuate(self, k: int, v: float, w: float) -> None:
        self.held = (v, w)


def run_realtime(
    r: Robot, out: Outputs, stop: threading.Event, backend: Backend | None = None
) -> tuple[bool, Ticker]:
    """10 Hz on the monotonic clock.  Returns (all ticks ran, the ticker)."""
    be = PlantBackend(r) if backend is None else backend
    if r.phase > 0 and stop.wait(r.phase):  # see Robot.phase
        return False, Ticker(r.T, stop)
    ticker = Ticker(r.T, stop)
    with r.cond:
        r.t0 = ticker.start
    while True:
        k = ticker.wait_next()
        if k is None:
            return False, ticker
        if k >= r.n:
            return True, ticker
        tk = k * r.T
        with r.cond:
            ev = r.due_selects(k)
            r.sv, ev2 = sup.begin_tick(r.sv)
        out.events(tk, [*ev, *ev2])
        p = be.measure(k)
        r.stats["ticks"] += 1
        if p is None:
            r.stats["dropouts"] += 1
            be.dropout(k)
            continue
        with r.cond:
            after_gap = r.k >= 0 and k - r.k > 1
            r.k = k
            r.pose_times[k] = r.now()
            r.pose_times.pop(k - POSE_TIMES_KEPT, None)
        out.put_pose(k, tk, p)
        with r.cond:
            r.wait_answer(k, ticker.due(k + 1), stop, after_gap)
            r.sv, dec = sup.decide(r.sv, r.safety, r.now(), k)
        be.actuate(k, dec.v, dec.w)
        out.put_applied(k, tk, dec)
        out.events(tk, dec.events)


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
    ap = argparse.ArgumentParser(
        prog="zentrack sim",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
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
    except (ValueError, KeyError) as e:
        log.error("%s", e)
        return 2
    if not several:
        return run_robot(args, robots[0], log)
    # several robots in one process: one session, one tick loop thread per robot
    stop = StopSignal()
    rcs: dict[str, int] = {}
    with open_session(zenoh_config(args)) as session:
        # one subscriber per topic for all the robots served, before any token; one watch
        # of the --wait-for tokens for all of them (not one per robot: N robots × the
        # group's tokens would be N² liveliness subscribers, each with its callback thread)
        waits = LivenessWatch(session, args.wait_for) if args.wait_for else None
        shared = [
            ByRobot(session, args.prefix, every_robot(args.prefix, topic, sub), handlers)
            for topic, sub, handlers in (
                (TOPIC_CMD, "*", {r.keys.robot: r.on_cmd for r in robots}),
                (TOPIC_SELECT, None, {r.keys.robot: r.on_select for r in robots}),
            )
        ]

        def one(r: Robot) -> None:
            try:
                rcs[r.name] = serve_robot(args, session, stop, r, log, subscribe=False, waits=waits)
            except Exception as e:  # one robot's failure must not hide the others' summaries
                log.error("%s: %s: %s", r.name, type(e).__name__, e)
                rcs[r.name] = 1

        threads = [threading.Thread(target=one, args=(r,), name=f"robot-{r.name}") for r in robots]
        for t in threads:
            t.start()
        for t in threads:
            while t.is_alive():  # joined in slices: the main thread runs the signal handler
                t.join(WAIT_SLICE)
        for b in shared:
            b.undeclare()
        if waits is not None:
            waits.undeclare()
    return max(rcs.values(), default=1)


def run_robot(
    args: argparse.Namespace,
    r: Robot,
    log: Any,
    make_backend: Callable[[zenoh.Session, Outputs], Backend] | None = None,
) -> int:
    """The body of a robot process (sim, bridge): its session, then :func:`serve_robot`."""
    stop = StopSignal()
    with open_session(zenoh_config(args)) as session:
        return serve_robot(args, session, stop, r, log, make_backend)


def serve_robot(
    args: argparse.Namespace,
    session: zenoh.Session,
    stop: StopSignal,
    r: Robot,
    log: Any,
    make_backend: Callable[[zenoh.Session, Outputs], Backend] | None = None,
    subscribe: bool = True,
    waits: LivenessWatch | None = None,
) -> int:
    """One robot on a session: subscribers (``subscribe=False``: the caller's, shared by the
    robots of a process), token, waits, the tick loop on a backend (default: the simulated
    plant), the final events and the summary."""
    completed = False
    rc = 0
    ticker: Ticker | None = None
    backend: Backend | None = None
    token: Any = None
    not_ready = "liveliness wait timed out"
    expect = expected_selects(args.expect_selects, r.keys.robot)
    out = Outputs(session, r)
    subs = (
        [
            session.declare_subscriber(r.keys.cmd_any, r.on_cmd),
            session.declare_subscriber(r.keys.select, r.on_select),
        ]
        if subscribe
        else []
    )
    alive_watch = LivenessWatch(session, r.keys.alive_controllers, r.on_alive)
    own_waits = waits is None and bool(args.wait_for)  # else: the caller's, shared
    if own_waits:
        waits = LivenessWatch(session, args.wait_for)

    def wake_on_stop() -> None:
        stop.wait()
        with r.cond:
            r.cond.notify_all()

    threading.Thread(target=wake_on_stop, daemon=True).start()
    try:
        backend = PlantBackend(r) if make_backend is None else make_backend(session, out)
        why = backend.prepare(stop.event, args.wait_timeout)
        if why is not None and not stop.is_set():
            log.error("%s", why)
            rc, not_ready = 1, "not ready"
        token = session.liveliness().declare_token(r.keys.alive(r.component, r.name))
        if waits is not None and rc == 0:
            log.info("waiting for %d liveliness tokens", len(args.wait_for))
            missing = waits.wait_present(args.wait_for, args.wait_timeout, stop.event)
            if missing and not stop.is_set():
                log.error("not alive after %.0f s: %s", args.wait_timeout, sorted(missing))
                rc = 1
        if expect and rc == 0:
            with r.cond:
                got = r.wait_until(
                    lambda: r.arrivals >= expect or stop.is_set(),
                    args.wait_timeout,
                )
            if not got:
                log.warning(
                    "only %d of %d scheduled selects arrived before tick 0",
                    r.arrivals,
                    expect,
                )
        if not stop.is_set() and rc == 0:
            log.info(
                "%s: %d ticks of %g s, %s, selected %s",
                r.spec.name,
                r.n,
                r.T,
                r.timing,
                r.sv.selected,
            )
            out.events(
                0.0,
                [("start", f"{r.timing}, {r.n} ticks of {r.T:g} s, selected {r.sv.selected}")],
            )
            if r.timing == "lockstep":
                completed = run_lockstep(r, out, stop.event)
            else:
                completed, ticker = run_realtime(r, out, stop.event, backend)
    finally:
        if backend is not None:
            backend.close()
        t_end = (r.n - 1) * r.T if completed else max(r.k, 0) * r.T
        if not completed:
            why = f"signal {stop.signum}" if stop.is_set() else not_ready
            out.events(t_end, [("stopped", f"{why} at tick {r.k}")])
        for s in subs:
            s.undeclare()
        # the very last message (the logger's drain waits for it): 'done' ends every run
        detail = f"completed {r.n} ticks" if completed else f"stopped at tick {r.k}"
        out.events(t_end, [(EVENT_DONE, detail)])
        if token is not None:
            token.undeclare()
        alive_watch.undeclare()
        if waits is not None and own_waits:
            waits.undeclare()
    sv = r.sv
    extra: dict[str, Any] = {}
    if ticker is not None and ticker.lateness:
        lat = sorted(ticker.lateness)
        extra = {
            "missed_ticks": ticker.missed,
            "late_p99_ms": round(1e3 * lat[min(len(lat) - 1, math.ceil(0.99 * len(lat)) - 1)], 3),
        }
    if r.answer_rtt:
        extra["answer_rtt_ms"] = {c: rtt_stats(v) for c, v in sorted(r.answer_rtt.items())}
    if backend is not None:
        extra.update(backend.summary())
    print_summary(
        r.component,
        r.name,
        robot=r.spec.name,
        timing=r.timing,
        completed=completed,
        published={
            out.pose.key: out.pose.count,
            out.applied.key: out.applied.count,
            out.event.key: out.event.count,
        },
        received=r.received.snapshot(),
        rejected=dict(r.rejections.counts),
        switches=sv.switches,
        deadman_events=sv.deadman_events,
        timeouts=sv.timeouts,
        refused_selects=sv.refused_selects,
        old_cmds=sv.old_cmds,
        stale_cmds=sv.stale_cmds,
        **r.stats,
        **extra,
    )
    return rc


if __name__ == "__main__":
    sys.exit(main())
