"""The launcher's own Zenoh session: readiness, the go token, switches, launcher Events.

Every ``zentrack launch`` (one per host on a run across hosts) opens one client session to its
host's router.  Through it the launcher

- watches liveliness (:class:`~zentrack.deploy.launch.supervise.Alive` events): readiness of every
  component the run needs, wherever it runs;
- sees a robot on another host end (its ``done`` Event: :class:`~zentrack.deploy.launch.supervise.RobotDone`);
- as the run's **operator** (one host), puts the scheduled switches (lockstep: all at once,
  pre-stamped; realtime: when the robot's pose stamp passes the tick before ``t``), posts the
  mid-run starts of its own children (:class:`~zentrack.deploy.launch.supervise.StartDue`) and
  declares the go token, the robots' start signal;
- records launcher Events (``failed``, ``restarted``; source ``launcher/<name>``) on the
  robots' ``event`` keys, held until a logger is alive to record them;
- on a host without the logger, keeps what this host's components publish
  (:class:`RecordKeeper`, its token ``<prefix>/@run/alive/record/<host>``) and hands it over to
  the logger at the end (:meth:`OperatorSession.hand_over`: a query the logger acknowledges);
- on a realtime run across hosts, watches the poses of the robots on other hosts: a robot
  silent for ``SILENT_AFTER`` is an Event ``robot_silent`` (stamp: its last pose's), its
  poses coming back one ``robot_heard`` (how long, how many ticks never arrived) — this side's
  record of a partition, a stall or a lost router, next to the robot's own ``deadman``.
"""

from __future__ import annotations

import collections
import contextlib
import functools
import threading
import time
from collections.abc import Callable
from typing import Any

from zentrack.components.common import SeqPublisher, SessionConfig, zenoh_config
from zentrack.components.logger import pack_record
from zentrack.components.node import LivenessWatch
from zentrack.config.scenario import Scenario
from zentrack.deploy.launch.policy import Heartbeats
from zentrack.deploy.launch.progress import COUNT_FIFO, PoseCounter
from zentrack.deploy.launch.supervise import Alive, Child, LinkEvent, RobotDone, RunEvent, StartDue
from zentrack.messages.wire import (
    EVENT_DONE,
    TOPIC_POSE,
    Event,
    Keys,
    Pose,
    Select,
    alive_all,
    decode,
    every_robot,
    run_alive,
    run_alive_all,
    run_record,
)

LAUNCHER_NAME = "launcher"
LOGGER_NAME = "logger"
#: a robot on another host whose poses stop for this long is reported silent (s)
SILENT_AFTER = 0.5
#: a host without the logger keeps at most this many of the latest samples per key (5 min
#: at 10 Hz); older ones it no longer has are counted by the logger's seq accounting
RECORD_KEEP = 3000
#: the Event a host puts on each of its robots' ``event`` keys once the logger took its record
EVENT_RECORD_TAKEN = "record_taken"


class RecordKeeper:
    """What this host's components published (the latest ``keep`` per key, in arrival order)
    and the ``done`` markers among them.  Zenoh's thread adds, the launcher's reads."""

    def __init__(self, keep: int = RECORD_KEEP) -> None:
        self.keep = keep
        self.kept: dict[str, collections.deque[tuple[int, bytes]]] = {}
        self.done: set[str] = set()
        self._n = 0
        self._cond = threading.Condition()

    def add(self, key: str, payload: bytes) -> None:
        done = None
        if key.endswith("/event"):
            with contextlib.suppress(ValueError):
                ev = decode(Event, payload)
                done = ev.source if ev.kind == EVENT_DONE else None
        with self._cond:
            q = self.kept.get(key)
            if q is None:
                q = self.kept[key] = collections.deque(maxlen=self.keep)
            q.append((self._n, payload))
            self._n += 1
            if done is not None:
                self.done.add(done)
                self._cond.notify_all()

    def samples(self) -> list[tuple[str, bytes]]:
        """Every kept sample, in arrival order."""
        with self._cond:
            rows = [(n, k, p) for k, q in self.kept.items() for n, p in q]
        return [(k, p) for _, k, p in sorted(rows, key=lambda r: r[0])]

    def counts(self) -> dict[str, int]:
        with self._cond:
            return {k: len(q) for k, q in self.kept.items()}

    def wait_done(self, sources: set[str], timeout: float) -> set[str]:
        """Wait until a ``done`` marker of each of ``sources`` is kept, at most ``timeout``;
        the ones still missing."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while not sources <= self.done and time.monotonic() < deadline:
                self._cond.wait(deadline - time.monotonic())
            return sources - self.done


class PoseWatch:
    """Last pose arrival per robot (pure but for the clock passed in): which robots went
    silent, which came back.  Used by :meth:`OperatorSession.watch_links`."""

    def __init__(self, silent_after: float) -> None:
        self.silent_after = silent_after
        self.last: dict[str, tuple[float, float, int]] = {}  # robot -> (arrival, stamp, seq)
        self.silent: dict[str, tuple[float, float, int]] = {}
        self.ended: set[str] = set()

    def on_pose(
        self, robot: str, now: float, stamp: float, seq: int
    ) -> tuple[str, str, float] | None:
        """A pose arrived: ``("robot_heard", detail, stamp)`` if the robot was silent."""
        if robot in self.ended:
            return None
        prev = self.silent.pop(robot, None)
        last = self.last.get(robot)
        if last is None or seq > last[2]:
            self.last[robot] = (now, stamp, seq)
        if prev is None:
            return None
        missing = max(0, seq - prev[2] - 1)
        detail = (
            f"poses from {robot} again after {now - prev[0]:.2f} s silent "
            f"(tick {prev[2]} -> {seq}; {missing} ticks between not seen here yet)"
        )
        return ("robot_heard", detail, stamp)

    def done(self, robot: str) -> None:
        self.last.pop(robot, None)
        self.silent.pop(robot, None)
        self.ended.add(robot)

    def check(self, now: float) -> list[tuple[str, str, str, float]]:
        """(robot, "robot_silent", detail, stamp) for each robot that just went silent."""
        out = []
        for robot, (t, stamp, seq) in self.last.items():
            if robot not in self.silent and now - t > self.silent_after:
                self.silent[robot] = (t, stamp, seq)
                detail = f"no pose from {robot} for {now - t:.2f} s (last tick {seq})"
                out.append((robot, "robot_silent", detail, stamp))
        return out


class OperatorSession:
    def __init__(
        self,
        sc: Scenario,
        endpoint: str,
        post: Callable[[RunEvent], None],
        config_file: str | None = None,
        name: str = LAUNCHER_NAME,
        listen: str | None = None,
    ) -> None:
        """A client of the router at ``endpoint``; ``listen`` (peer links,
        planner.launcher_link): a peer listening there too, the children link to it."""
        self.sc = sc
        self.prefix = sc.prefix
        self.name = name
        self._post = post
        import zenoh

        self.session = zenoh.open(zenoh_config(SessionConfig(
            mode="peer" if listen else "client", connect=(endpoint,),
            listen=(listen,) if listen else (), peers=() if listen else None,
            zenoh_config=config_file,
        )))  # fmt: skip
        self.logger_key = run_alive(self.prefix, "logger", LOGGER_NAME)
        self.go_key = run_alive(self.prefix, "launcher", LAUNCHER_NAME)
        self.watch = LivenessWatch(
            self.session,
            [alive_all(self.prefix), run_alive_all(self.prefix)],
            lambda key, alive: post(Alive(key, alive)),
        )
        self._subs: list[Any] = []
        self._event_pubs: dict[str, SeqPublisher] = {}
        self._select_pubs: dict[str, SeqPublisher] = {}
        self._pending_switches: dict[str, list[tuple[float, str]]] = {}
        self._pending_starts: dict[str, list[Child]] = {}
        #: robot -> the scheduled switch held for its controller's token (said once)
        self._held: dict[str, tuple[float, str]] = {}
        self._lock = threading.Lock()
        self._token: Any = None
        self._links: PoseWatch | None = None
        self._links_lock = threading.Lock()
        #: robot -> what each of its poses is handed to (one subscriber per robot)
        self._pose_handlers: dict[str, list[Callable[[Pose], None]]] = {}
        self._record_token: Any = None

    def record_key(self, host: str) -> str:
        """The token of ``host``'s record keeper (a host without the logger)."""
        return run_alive(self.prefix, "record", host)

    def is_record_key(self, key: str) -> bool:
        """Whether ``key`` is a record keeper's token (:meth:`record_key`)."""
        return key.rpartition("/")[0] == self.record_key("any").rpartition("/")[0]

    def alive(self, key: str) -> bool:
        return key in self.watch

    def on_poses(self, robot: str, handler: Callable[[Pose], None]) -> None:
        """Hand every valid pose of ``robot`` to ``handler`` (Zenoh's thread); the robot's
        pose key is subscribed once, whoever needs its poses."""
        handlers = self._pose_handlers.get(robot)
        if handlers is None:
            handlers = self._pose_handlers[robot] = []

            def on_pose(sample: Any) -> None:
                try:
                    pose = decode(Pose, sample.payload.to_bytes())
                except ValueError:
                    return
                for h in handlers:
                    h(pose)

            keys = Keys(robot, self.prefix)
            self._subs.append(self.session.declare_subscriber(keys.pose, on_pose))
        handlers.append(handler)

    def count_poses(self, counter: PoseCounter) -> None:
        """Every robot's pose samples to ``counter`` (the progress line's count): one FIFO
        subscriber on ``<prefix>/*/pose`` that it drains (until :meth:`close`)."""
        import zenoh

        fifo: zenoh.handlers.FifoChannel[Any] = zenoh.handlers.FifoChannel(COUNT_FIFO)
        self._subs.append(sub := self.session.declare_subscriber(every_robot(self.prefix, TOPIC_POSE), fifo))
        counter.start(sub.handler)

    # -- robots on other hosts -------------------------------------------------------------

    def watch_done(self, robots: list[str]) -> None:
        """:class:`RobotDone` when one of ``robots`` publishes its ``done`` Event."""
        for robot in robots:

            def on_event(sample: Any, robot: str = robot) -> None:
                try:
                    ev = decode(Event, sample.payload.to_bytes())
                except ValueError:
                    return
                if ev.kind == EVENT_DONE and ev.source.startswith(("sim/", "bridge/")):
                    self._post(RobotDone(robot))
                elif ev.kind == EVENT_RECORD_TAKEN and ev.source.startswith("launcher/"):
                    self._post(RobotDone(robot))  # its done is in the record the logger took

            keys = Keys(robot, self.prefix)
            self._subs.append(self.session.declare_subscriber(keys.event, on_event))

    # -- the operator's schedule -------------------------------------------------------------

    def arm_schedule(
        self, workers: list[Child], say: Callable[[str], None], switches: bool = True
    ) -> None:
        """Scheduled switches of every robot (``switches``: the operator's host only) and the
        mid-run starts of ``workers`` (this host's)."""
        T = self.sc.T
        for r in self.sc.robots:
            sw = sorted((s.t, s.controller) for s in r.switches) if switches else []
            if sw:
                pub = SeqPublisher(self.session, Keys(r.name, self.prefix).select)
                self._select_pubs[r.name] = pub
            if self.sc.timing == "lockstep":
                for t, name in sw:  # pre-stamped: the robot applies each at its tick
                    pub.put(Select(stamp=t, seq=pub.next_seq(), controller=name))
                if sw:
                    say(f"{r.name}: {len(sw)} switches scheduled (pre-stamped)")
                sw = []
            starts = [c for c in workers if c.robot == r.name and c.start_at is not None]
            self._pending_switches[r.name] = sw
            self._pending_starts[r.name] = sorted(starts, key=lambda c: c.start_at or 0.0)
            if not (sw or starts):
                continue

            def on_pose(pose: Pose, robot: str = r.name) -> None:
                stamp = pose.stamp
                with self._lock:
                    sw = self._pending_switches[robot]
                    while sw and stamp >= sw[0][0] - T - 1e-9:
                        t, name = sw[0]
                        if not self.alive(Keys(robot, self.prefix).alive_controller(name)):
                            # a controller started mid-run may still be booting: the switch
                            # waits for its token (the robot would refuse it), said once
                            if self._held.get(robot) != (t, name):
                                self._held[robot] = (t, name)
                                say(f"{robot}: switch to {name} at {t:g} s waits for {name} "
                                    f"to be up (pose at {stamp:.2f} s)")  # fmt: skip
                            break
                        sw.pop(0)
                        p = self._select_pubs[robot]
                        p.put(Select(stamp=t, seq=p.next_seq(), controller=name))
                    st = self._pending_starts[robot]
                    while st and stamp >= (st[0].start_at or 0.0) - 1e-9:
                        self._post(StartDue(st.pop(0)))

            self.on_poses(r.name, on_pose)

    def watch_links(self, robots: list[str], T: float, stop: threading.Event) -> None:
        """Realtime, robots on other hosts: ``robot_silent`` / ``robot_heard`` Events."""
        if not robots:
            return
        watch = self._links = PoseWatch(SILENT_AFTER)
        lock = self._links_lock

        def on_pose(pose: Pose, robot: str) -> None:
            with lock:
                ev = watch.on_pose(robot, time.monotonic(), pose.stamp, pose.seq)
            if ev is not None:
                self._post(LinkEvent(robot, *ev))

        for robot in robots:
            self.on_poses(robot, functools.partial(on_pose, robot=robot))

        def loop() -> None:
            while not stop.wait(T):
                with lock:
                    events = watch.check(time.monotonic())
                for robot, kind, detail, stamp in events:
                    self._post(LinkEvent(robot, kind, detail, stamp))

        threading.Thread(target=loop, daemon=True, name="link-watch").start()

    def watch_beats(
        self,
        beats: Heartbeats,
        T: float,
        on_hung: Callable[[str, float], None],
        stop: threading.Event,
    ) -> None:
        """Every sample on ``beats``' keys is a beat (no decode: arrival is what counts; under
        ``--secure`` only the component itself may put on its keys); checked every period,
        ``on_hung(label, now)`` for each component that just went silent."""

        def on_sample(sample: Any) -> None:
            beats.beat(str(sample.key_expr), time.monotonic())

        for key in sorted(beats.keys()):
            self._subs.append(self.session.declare_subscriber(key, on_sample))

        def loop() -> None:
            while not stop.wait(T):
                now = time.monotonic()
                for label in beats.check(now):
                    on_hung(label, now)

        threading.Thread(target=loop, daemon=True, name="hung-watch").start()

    def last_tick(self, robot: str) -> int | None:
        """The last pose tick of ``robot`` (on another host) seen here (realtime), or None."""
        if self._links is None:
            return None
        with self._links_lock:
            last = self._links.last.get(robot) or self._links.silent.get(robot)
        return None if last is None else last[2]

    # -- the record hand-over (a host without the logger) ------------------------------------

    def keep_record(self, host: str, keys: list[str], keeper: RecordKeeper) -> None:
        """Keep every sample on ``keys`` (what this host's components publish) in ``keeper``,
        and declare the keeper's token (the logger's drain waits for it; the other hosts see
        this host through it)."""
        for key in keys:
            self._subs.append(
                self.session.declare_subscriber(
                    key, lambda s: keeper.add(str(s.key_expr), s.payload.to_bytes())
                )
            )
        self._record_token = self.session.liveliness().declare_token(self.record_key(host))

    def hand_over(self, host: str, samples: list[tuple[str, bytes]], timeout: float) -> bool:
        """One try: ``samples`` to the logger (a query); True once it acknowledged them."""
        try:
            replies = self.session.get(
                run_record(self.prefix), payload=pack_record(host, samples), timeout=timeout
            )
            return any(getattr(r, "ok", None) is not None for r in replies)
        except Exception:  # no route yet, a closed session: the caller retries
            return False

    def record_taken(self, host: str, robots: list[str], detail: str) -> None:
        """After the hand-over: an Event ``record_taken`` (source ``launcher/<host>``) on each
        of ``robots``' ``event`` keys — the other hosts' launchers take it as those robots'
        end when their ``done`` was lost — then the keeper's token goes."""
        for robot in robots:
            with contextlib.suppress(Exception):
                pub = SeqPublisher(self.session, Keys(robot, self.prefix).event)
                ev = Event(
                    stamp=0.0, seq=pub.next_seq(), kind=EVENT_RECORD_TAKEN, detail=detail,
                    source=f"launcher/{host}",
                )  # fmt: skip
                pub.put(ev)
        if self._record_token is not None:
            with contextlib.suppress(Exception):
                self._record_token.undeclare()
            self._record_token = None

    def link_done(self, robot: str) -> None:
        """The robot ended: its poses stopping is not a lost link."""
        if self._links is not None:
            with self._links_lock:
                self._links.done(robot)

    def declare_go(self) -> None:
        self._token = self.session.liveliness().declare_token(self.go_key)

    def undeclare_go(self) -> None:
        if self._token is not None:
            with contextlib.suppress(Exception):
                self._token.undeclare()
            self._token = None

    # -- launcher Events ---------------------------------------------------------------------

    def put_events(self, pending: list[tuple[str, str, str, float]]) -> bool:
        """Put (robot, kind, detail, stamp) Events; False (nothing put) while no logger is
        alive to record them."""
        if not self.alive(self.logger_key):
            return False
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
                        source=f"launcher/{self.name}",
                    )
                )
        return True

    def close(self) -> None:
        for s in self._subs:
            with contextlib.suppress(Exception):
                s.undeclare()
        self.undeclare_go()
        self.watch.undeclare()
        with contextlib.suppress(Exception):
            self.session.close()


__all__ = [
    "EVENT_RECORD_TAKEN",
    "LAUNCHER_NAME",
    "LOGGER_NAME",
    "RECORD_KEEP",
    "SILENT_AFTER",
    "OperatorSession",
    "PoseWatch",
    "RecordKeeper",
]
