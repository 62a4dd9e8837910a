"""One robot's run and its tick loops (lockstep, realtime) over a :class:`Backend`.

:class:`Robot` is the state shared between the tick loop and Zenoh's callback threads (the
scenario's robot, its plant, the safety layer's state, pending selects); :class:`Outputs` is
what it publishes (Pose, Applied, Events); :func:`run_lockstep` and :func:`run_realtime` are
the loops (timing: docs/runtime.md), :class:`PlantBackend` the simulated
plant under the realtime loop.  Both loops decide a tick with control/robot.py's
``decide_tick`` (fallback → decide → shadow).  The process around them — subscribers, token,
waits, ``done``, summary — is :class:`~zentrack.components.robot_process.SimNode` on the Node
context (components/node.py), for every backend.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections import deque
from collections.abc import Iterable
from typing import Any

import zenoh

from zentrack.components.backend import Backend, stepping
from zentrack.components.common import Rejections, SeqPublisher, Ticker
from zentrack.control import shadow as shd
from zentrack.control import supervisor as sup
from zentrack.control.fallback import Gains
from zentrack.control.laws import PoseIn
from zentrack.control.robot import (
    RobotState,
    advance,
    decide_tick,
    dropout_tick,
    fallback_rules,
    start_tick,
)
from zentrack.control.spec import initial_pose, n_ticks
from zentrack.messages.build import applied_message, pose_message
from zentrack.messages.wire import (
    ControllerState,
    Event,
    Keys,
    Select,
    Twist,
    event_source,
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
#: the deadman wakes this long after a command's deadline (decide() needs now > it, on a clock
#: offset from the monotonic one by t0)
STALE_EPS = 1e-4


class Robot:
    """One robot's run: its scenario, plant, safety layer and selection — the state shared
    between its tick loop and Zenoh's callback threads (``cond`` guards it)."""

    def __init__(
        self,
        sc: Any,
        robot: str,
        log: Any,
        *,
        prefix: str,
        component: str = "sim",
        name: str | None = None,
        timing: str | None = None,
        selected: str | None = None,
        backend: str | None = None,
    ) -> None:
        """Robot ``robot`` of scenario ``sc`` on keys under ``prefix``; ``timing``,
        ``selected``: None for the scenario's; ``backend``: a kind that replaces the
        scenario's (``zentrack bridge KIND``)."""
        self.log = log
        self.component = component  # "sim" or "bridge": liveliness token, Event.source
        self.sc = sc
        spec = sc.robot(robot)
        if backend is not None and backend != spec.backend:
            spec = dataclasses.replace(spec, backend=backend)
        #: the robot, with the plant its backend steps (control/plant.py's, or a physics one)
        self.spec = stepping(spec)
        self.T = sc.T
        self.n = n_ticks(sc.duration, sc.T)
        self.timing = timing or sc.timing
        self.lockstep_timeout = sc.lockstep_timeout
        self.name = name or robot
        self.source = event_source(component, self.name)
        selected = selected or self.spec.selected or self.spec.controllers[0].name
        self.keys = Keys(robot, prefix)
        self.safety = self.spec.safety
        self.plant = self.spec.plant.init(initial_pose(self.spec), sc.seed)

        self.cond = threading.Condition()
        self.sv = sup.init(selected)
        #: the candidates' shadow scores (None: no ``[robots.shadow]``; control/shadow.py)
        self.shadow = shd.init(self.spec.shadow, selected)
        #: lockstep (shadow trials, fallback targets): controllers that missed a tick's wait — not
        #: waited for again until they answer (a hung candidate costs one timeout, not one a tick)
        self.lagging: set[str] = set()
        self.k = -1  # tick in progress (pose published, waiting for the answer)
        self.t0 = time.monotonic()  # realtime clock origin (reset at tick 0)
        self.selects: list[tuple[float, int, str, bool]] = []  # stamp, arrival, name, force
        self.arrivals = 0
        self.alive: set[str] = set()
        #: malformed input of the robot's callbacks and of its backend, per key
        self.rejections = Rejections(log)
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
        #: fallback rules (control/fallback.py; None: none) and the controllers' latest
        #: ControllerState, which the rules read — subscribed to (and in lockstep waited for,
        #: the selected controller's of each tick) only when a rule uses one of its quantities
        self.fallback = fallback_rules(self.spec, self.T)
        self.needs_state = self.fallback is not None and self.fallback.needs_state
        self.gains: dict[str, Gains] = {}
        #: lockstep: controllers whose Twist answered a tick while their ControllerState of it
        #: did not arrive within the wait — their state is never waited for again (warned once)
        self.stateless: set[str] = set()

    # ---- the callbacks' core (Zenoh threads) ----------------------------------------------

    def now(self) -> float:
        return time.monotonic() - self.t0

    def on_twist(self, controller: str, tw: Twist) -> None:
        """A decoded command of ``controller`` (the key names the source, not the payload)."""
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
            self.lagging.discard(controller)
            if tw.pose_seq == self.k and (
                controller == self.sv.selected or self.shadow or controller in self.targets()
            ):
                self.cond.notify_all()
            elif controller == self.sv.selected and tw.pose_seq < self.k:
                self.stats["late_answers"] += 1

    def on_state(self, controller: str, st: ControllerState) -> None:
        """A decoded ControllerState (the fallback rules' kx, ky, ex, ey).  One without
        ``pose_seq``, or answering an older tick than the latest kept, is ignored."""
        if st.pose_seq is None:
            return
        with self.cond:
            prev = self.gains.get(controller)
            if prev is not None and st.pose_seq < prev.pose_seq:
                return
            self.gains[controller] = Gains(st.pose_seq, st.ex, st.ey, st.kx, st.ky)
            if controller == self.sv.selected and st.pose_seq == self.k:
                self.cond.notify_all()

    def on_select(self, sel: Select) -> None:
        """A decoded Select: it takes effect at its tick (:meth:`due_selects`)."""
        with self.cond:
            self.arrivals += 1
            self.selects.append((sel.stamp, self.arrivals, sel.controller, bool(sel.force)))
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
        for _, _, name, force in due:
            gate = shd.refusal(self.shadow, name, self.T)
            self.sv, ok, reason = sup.on_select(self.sv, name, frozenset(self.alive), gate, force)
            self.shadow = shd.promote(self.shadow, name, ok, gate)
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
        """The selected controller answered tick k (and, in lockstep, when the fallback rules
        read its ControllerState and it is not :attr:`stateless`, that is in too; realtime
        never waits for a state: the rules use what is there)."""
        sel = self.sv.selected
        cmd = self.sv.latest.get(sel)
        if cmd is None or cmd.pose_seq != k:
            return False
        if not self.wants_state(sel):
            return True
        st = self.gains.get(sel)
        return st is not None and st.pose_seq == k

    def wants_state(self, controller: str) -> bool:
        """Lockstep waits for ``controller``'s ControllerState of each tick (see answered)."""
        return self.needs_state and self.timing != "realtime" and controller not in self.stateless

    def targets(self) -> set[str]:
        """Where a fallback rule could switch at this tick: ``to`` (off the fallback) or the
        origin (on it) — lockstep waits for their answers too (a switch needs one)."""
        if self.fallback is None:
            return set()
        f = self.sv.fallback
        target = f.origin if f.active else self.fallback.to
        return set() if not target or target == self.sv.selected else {target}

    def waited(self) -> set[str]:
        """Lockstep: the controllers besides the selected one whose answer to a tick is waited
        for — every live one with shadow trials, the fallback targets with rules — but the
        lagging ones."""
        w = set(self.alive) if self.shadow is not None else self.targets() & self.alive
        return w - self.lagging - {self.sv.selected}

    def state(self) -> RobotState:
        """The robot's state for the pure tick (control/robot.py), with ``cond`` held."""
        return RobotState(self.plant, self.sv, self.shadow)

    def all_answered(self, k: int) -> bool:
        """Lockstep: the selected controller answered tick k — and, with shadow trials, every
        live controller did (so the candidates' scores are deterministic; control/shadow.py),
        and with fallback rules the controller a rule could switch to (so whether the switch
        has an answer to apply is decided as ``zentrack simulate`` decides it)."""
        if not self.answered(k):
            return False
        latest = self.sv.latest
        return all(c in latest and latest[c].pose_seq == k for c in self.waited())

    def note_lagging(self, k: int) -> None:
        """After tick k's wait: the waited-for controllers without an answer to it (see
        lagging); and the selected one, if its Twist answered tick k but its ControllerState
        did not, is stateless from now on (see stateless)."""
        latest = self.sv.latest
        self.lagging |= {c for c in self.waited() if c not in latest or latest[c].pose_seq != k}
        sel = self.sv.selected
        cmd = latest.get(sel)
        if cmd is not None and cmd.pose_seq == k and self.wants_state(sel):
            st = self.gains.get(sel)
            if st is None or st.pose_seq != k:
                self.stateless.add(sel)
                self.log.warning(
                    "controller %s answered tick %d without its ControllerState in %.3g s: "
                    "its state is not waited for again (the rules read it when it is there)",
                    sel,
                    k,
                    self.lockstep_timeout,
                )

    def stale_at(self) -> float:
        """Monotonic time when the selected controller's latest command goes stale (inf: no
        command yet, or the deadman already holds the robot)."""
        cmd = self.sv.latest.get(self.sv.selected)
        if cmd is None or self.sv.deadman:
            return math.inf
        return self.t0 + sup.stale_at(self.safety, cmd.since) + STALE_EPS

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


class Outputs:
    """What a robot publishes: Pose, Applied and (through ``event``, its node's publisher)
    Events, each logged.  A backend gets it to say what happened (``events``)."""

    def __init__(self, session: zenoh.Session, robot: Robot, event: SeqPublisher) -> None:
        k = robot.keys
        self.robot = robot
        self.pose = SeqPublisher(session, k.pose)
        self.applied = SeqPublisher(session, k.applied)
        self.event = event
        #: ground truth, declared only for a plant that has one apart from its measured pose
        self.truth: SeqPublisher | None = None
        if robot.spec.plant.truth(robot.plant) is not None:
            self.truth = SeqPublisher(session, k.truth)

    def events(self, stamp: float, events: tuple[tuple[str, str], ...] | list) -> None:
        for kind, detail in events:
            level = 30 if kind in ("deadman", "select_refused", "timeout", "fallback") else 20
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

    def put_pose(self, k: int, stamp: float, p: PoseIn) -> None:
        self.pose.put(pose_message(p, stamp, k))

    def put_plant(self, k: int, stamp: float) -> None:
        """What the plant says at tick k besides its pose: the ground truth (``truth`` key,
        seq k — a physics plant publishing odometry) and the Events of its last step."""
        r = self.robot
        t = r.spec.plant.truth(r.plant)
        if t is not None and self.truth is not None:
            self.truth.put(pose_message(t, stamp, k))
        self.events(stamp, r.spec.plant.step_events(r.plant))

    def put_applied(self, k: int, stamp: float, d: sup.Decision) -> None:
        accel = self.robot.safety.accel is not None
        self.applied.put(applied_message(d, stamp, self.applied.next_seq(), k, accel))


def run_lockstep(r: Robot, out: Outputs, stop: threading.Event) -> bool:
    """The robot is the clock.  Returns True when all ticks ran.  Each tick is
    ``control/robot.py``'s, as in ``zentrack simulate``: only the answers come over Zenoh.

    Tick k's Applied (and its Events) go out just after pose k+1, not before it: the next
    pose is on the critical path of the run, the record of the last decision is not (readers
    align Applied by ``pose_seq``; each key's order is unchanged)."""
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
                rs, p, ev2 = start_tick(r.spec, RobotState(r.plant, r.sv, r.shadow))
                r.sv, r.plant = rs.sv, rs.plant
            r.stats["ticks"] += 1
            if p is None:  # drop-out: nothing published, the last command is held
                flush()
                out.put_plant(k, tk)
                out.events(tk, [*ev, *ev2])
                r.stats["dropouts"] += 1
                r.plant = dropout_tick(r.spec, rs, r.T).plant
                continue
            with r.cond:
                r.k = k
            out.put_pose(k, tk, p)
            flush()
            out.put_plant(k, tk)
            out.events(tk, [*ev, *ev2])
            with r.cond:
                r.wait_until(lambda k=k: r.all_answered(k) or stop.is_set(), r.lockstep_timeout)
                r.note_lagging(k)
                if stop.is_set():
                    return False
                # a fallback switch at tick k needs (and the wait got) the new controller's
                # answer to k; then the decision, the shadow scores; the plant moves
                rs, dec = decide_tick(r.spec, r.state(), k, r.T, r.gains)
                rs = advance(r.spec, rs, dec, r.T)
                r.sv, r.plant, r.shadow = rs.sv, rs.plant, rs.shadow
            deferred = (k, tk, dec)
        return True
    finally:
        flush()


class PlantBackend(Backend):
    """The simulated plant (any :class:`~zentrack.control.plant.Plant` the spec carries): tick
    k's command is integrated over the tick (at the start of tick k + 1, over the ticks since
    the last one); a drop-out holds the last command.  After a gap longer than
    ``cmd_timeout`` (the process was frozen or starved: ticks skipped) the command is held for
    ``cmd_timeout`` only, then zero — what a robot's own deadman allows.

    A plant with a physics ``timestep`` (MuJoCo) is also advanced when a decision arrives:
    up to the ticker's clock under the command held until then, in whole physics steps (never
    past the next tick), so the answer's latency is in the physics as on a real robot; the
    rest of the tick is stepped at the next measure.  ``out``: where the plant's truth and
    Events go (None: nowhere)."""

    def __init__(self, r: Robot, out: Outputs | None = None) -> None:
        self.r = r
        self.out = out
        self.held = (0.0, 0.0)
        self.k_prev: int | None = None
        #: plant time since tick k_prev's pose (s): stepped already at the decision
        self.ahead = 0.0

    def _advance(self, v: float, w: float, dt: float) -> None:
        r = self.r
        if dt > 0.0:
            r.plant = r.spec.plant.step(r.plant, v, w, dt)

    def measure(self, k: int) -> PoseIn | None:
        r = self.r
        if self.k_prev is not None:
            dt = (k - self.k_prev) * r.T
            # the base holds the command decided at tick k_prev (time 0 here) for its tick, and
            # on until the deadman's deadline of what was measured then; then zero
            hold = min(dt, max(r.T, sup.stale_at(r.safety, 0.0)))
            self._advance(self.held[0], self.held[1], hold - self.ahead)
            if dt > hold:
                self._advance(0.0, 0.0, dt - hold)
        self.k_prev, self.ahead = k, 0.0
        if self.out is not None:
            self.out.put_plant(k, k * r.T)
        return r.spec.plant.measure(r.plant)

    def actuate(self, k: int, v: float, w: float) -> None:
        h = self.r.spec.plant.timestep
        if h is not None and self.k_prev == k:
            # physics: step the held command up to now (whole steps, at most to the next tick)
            since = min(self.r.now() - k * self.r.T, self.r.T)
            steps = math.floor(since / h) if since > 0.0 else 0
            self._advance(self.held[0], self.held[1], steps * h)
            self.ahead = steps * h
        self.held = (v, w)

    def summary(self) -> dict[str, Any]:
        return self.r.spec.plant.summary(self.r.plant)


def make_plant_backend(session: Any, out: Outputs, robot: Robot, options: Any, log: Any) -> Backend:
    """The ``sim`` and ``mujoco`` backends' ``make`` (zentrack.config.backends): the plant the
    robot tick steps."""
    return PlantBackend(robot, out)


def run_realtime(
    r: Robot, out: Outputs, stop: threading.Event, be: Backend
) -> tuple[bool, Ticker]:
    """10 Hz on the monotonic clock, over the backend ``be``.  Returns (all ticks ran, the
    ticker)."""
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
            # the lockstep tick's order (control/robot.py): fallback -> decide -> shadow, at now
            rs, dec = decide_tick(r.spec, r.state(), k, r.T, r.gains, r.now())
            r.sv, r.shadow = rs.sv, rs.shadow
        be.actuate(k, dec.v, dec.w)
        out.put_applied(k, tk, dec)
        out.events(tk, dec.events)


__all__ = [
    "Outputs",
    "PlantBackend",
    "Robot",
    "rtt_stats",
    "run_lockstep",
    "run_realtime",
]
