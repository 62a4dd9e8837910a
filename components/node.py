"""Code the robot-side processes share beyond :mod:`zentrack.components.common`.

- :func:`load_scenario_arg`: ``--scenario FILE`` (TOML as written by a user, or the resolved
  JSON the launcher writes into the run folder) plus ``--set`` overrides.
- :class:`LivenessWatch`: a liveliness subscriber (``history=True``) that keeps the set of
  tokens present and lets a thread wait, bounded, until given tokens are there.
- :class:`Counts`: thread-safe per-key counters for the summary line.
- :func:`robot_names`: the robots of ``--robot r1[,r2…]``; :class:`ByRobot`: one subscriber
  per topic for all of them.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import zenoh

__all__ = [
    "ByRobot",
    "Counts",
    "LivenessWatch",
    "RobotNode",
    "add_scenario_args",
    "load_scenario_arg",
    "robot_names",
    "serve_nodes",
]


def robot_names(text: str) -> list[str]:
    """``--robot r1`` or ``--robot r1,r2,r3`` (a process serving several robots, each with its
    own keys, token and summary): the names, checked, in order, without repeats."""
    from zentrack.messages.wire import check_name

    names = [check_name(n.strip(), "robot name") for n in text.split(",")]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"--robot: {dup} named more than once")
    return names


def add_scenario_args(ap: Any) -> None:
    ap.add_argument(
        "--scenario", default=None, metavar="FILE", help="scenario file (.toml, or .json)"
    )
    from zentrack.components.scenario import add_set_flag

    add_set_flag(ap, "a scenario field", "duration=10")


def load_scenario_arg(path: str | Path, overrides: Iterable[str] = ()) -> Any:
    """Load a scenario from TOML or from the resolved JSON a launcher wrote.

    The typed loader is ``zentrack.components.scenario`` (deploy re-exports it).  Loaded once
    per process for the same file and overrides (a scenario is immutable): a process serving
    many robots asks for it once per robot.
    """
    try:
        st = os.stat(path)
        stamp = (st.st_mtime_ns, st.st_size)  # a file that changed is read again
    except OSError:
        stamp = (0, 0)
    return _load_scenario(str(path), tuple(overrides), stamp)


@functools.lru_cache(maxsize=8)
def _load_scenario(path: str, overrides: tuple[str, ...], stamp: tuple[int, int]) -> Any:
    from zentrack.components.scenario import ScenarioError, load_scenario

    p = Path(path)
    if p.suffix == ".json":
        try:
            doc = json.loads(p.read_text())
        except FileNotFoundError:
            raise ScenarioError(f"{p}: no such scenario file") from None
        except json.JSONDecodeError as e:
            raise ScenarioError(f"{p}: not valid JSON: {e}") from None
        return load_scenario(doc, list(overrides))
    return load_scenario(p, list(overrides))


class Counts:
    """Per-key counters (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}

    def add(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.counts[key] = self.counts.get(key, 0) + n

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self.counts)

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self.counts.values())


class LivenessWatch:
    """The liveliness tokens present under one or more key expressions.

    Declared with ``history=True``, so tokens that existed before are reported too.  Every
    change notifies waiters; ``on_change(key, alive)`` (optional) is called from Zenoh's
    thread, outside the internal lock.
    """

    def __init__(
        self,
        session: zenoh.Session,
        key_exprs: str | Iterable[str],
        on_change: Callable[[str, bool], None] | None = None,
    ) -> None:
        self._cond = threading.Condition()
        self._present: set[str] = set()
        self._on_change = on_change
        exprs = [key_exprs] if isinstance(key_exprs, str) else list(key_exprs)
        self._subs = [
            session.liveliness().declare_subscriber(ke, self._on_sample, history=True)
            for ke in dict.fromkeys(exprs)
        ]

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._cond:
            if alive:
                self._present.add(key)
            else:
                self._present.discard(key)
            self._cond.notify_all()
        if self._on_change is not None:
            self._on_change(key, alive)

    def present(self) -> set[str]:
        with self._cond:
            return set(self._present)

    def __contains__(self, key: str) -> bool:
        with self._cond:
            return key in self._present

    def wait_present(
        self, keys: Iterable[str], timeout: float, stop: threading.Event | None = None
    ) -> set[str]:
        """Block until every key is present (or timeout / stop); returns the missing ones."""
        want = set(keys)
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                missing = want - self._present
                left = deadline - time.monotonic()
                if not missing or left <= 0 or (stop is not None and stop.is_set()):
                    return missing
                # bounded waits so that a stop event (set from a signal handler) is seen
                self._cond.wait(min(left, 0.25) if stop is not None else left)

    def wait_absent(self, keys: Iterable[str], timeout: float) -> set[str]:
        """Block until none of the keys is present (or timeout); returns those still present."""
        want = set(keys)
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                still = want & self._present
                left = deadline - time.monotonic()
                if not still or left <= 0:
                    return still
                self._cond.wait(left)

    def notify(self) -> None:
        """Wake waiters (e.g. after a stop event was set)."""
        with self._cond:
            self._cond.notify_all()

    def undeclare(self) -> None:
        for s in self._subs:
            with contextlib.suppress(Exception):  # the session may already be closed
                s.undeclare()


class ByRobot:
    """One subscriber for a topic of the robots a process serves (``--robot r1,r2,…``):
    ``<prefix>/*/<topic>``, each sample handed to its robot's callback; samples of robots
    served elsewhere are ignored (counted).  One Python callback thread per topic instead of
    one per robot and topic: with tens of robots in a process, fewer threads take turns on the
    GIL (measured: docs/performance.md "Fleet scale")."""

    def __init__(
        self,
        session: zenoh.Session,
        prefix: str,
        key_expr: str,
        handlers: Mapping[str, Callable[[Any], None]],
    ) -> None:
        from zentrack.messages.wire import robot_of

        self._robot_of = robot_of
        self.prefix = prefix
        self.handlers = dict(handlers)
        self.ignored = 0
        self.sub = session.declare_subscriber(key_expr, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        h = self.handlers.get(self._robot_of(str(sample.key_expr), self.prefix))
        if h is None:
            self.ignored += 1
            return
        h(sample)

    def undeclare(self) -> None:
        with contextlib.suppress(Exception):
            self.sub.undeclare()


class RobotNode:
    """What a robot-side component (trajectory, controller) is for one robot: its callbacks
    and its core.  The lifetime rules every such process follows live here and in
    :func:`serve_nodes`, not in each component: subscribers before the liveliness token
    (*alive means answering*), the ``done`` Event as the very last message (the logger's
    drain waits for it), then the token goes, the session closes, one summary line.

    A subclass sets ``component``, ``name`` and ``token_key``, lists its subscriptions in
    :meth:`subscriptions` and says what it did in :meth:`done_detail` / :meth:`counters`;
    its callbacks take ``self.lock`` while they publish (so ``done`` is really last) and record
    the stamp they answered in ``self.last_stamp``."""

    component = "node"

    def __init__(self, session: zenoh.Session, keys: Any, name: str, stop: Any, log: Any) -> None:
        from zentrack.components.common import Rejections, SeqPublisher

        self.keys = keys
        self.robot: str = keys.robot
        self.name = name
        self.stop = stop
        self.log = log
        self.rejections = Rejections(log)
        self.received = Counts()
        self.lock = threading.Lock()
        self.ev_pub = SeqPublisher(session, keys.event)
        self.publishers: list[Any] = []  # the data publishers, for the summary
        self.last_stamp = 0.0
        self.subs: list[Any] = []
        self.token: Any = None

    @property
    def token_key(self) -> str:
        return str(self.keys.alive(self.component, self.name))

    def subscriptions(self) -> list[tuple[str, Callable[[Any], None]]]:
        """(topic, callback) for each per-robot topic this node listens to."""
        raise NotImplementedError

    def done_detail(self) -> str:
        return ""

    def counters(self) -> dict[str, Any]:
        return {}

    def take(self, sample: Any, kind: Any) -> Any:
        """What a callback does first: count the sample, skip it while stopping (a backlog is
        not answered: the session is closing), decode it strictly (malformed: dropped and
        counted).  The message, or None."""
        from zentrack.components.common import decode_or_reject

        self.received.add(str(sample.key_expr))
        if self.stop.is_set():
            return None
        return decode_or_reject(kind, sample, self.rejections)

    def subscribe(self, session: zenoh.Session) -> None:
        self.subs = [
            session.declare_subscriber(self.keys.of(topic), cb)
            for topic, cb in self.subscriptions()
        ]

    def announce(self, session: zenoh.Session) -> None:
        self.token = session.liveliness().declare_token(self.token_key)

    def close(self) -> None:
        from zentrack.messages.wire import EVENT_DONE, Event, event_source

        for s in self.subs:
            with contextlib.suppress(Exception):
                s.undeclare()
        with self.lock:  # the very last message: the logger's drain waits for it
            self.ev_pub.put(
                Event(
                    stamp=self.last_stamp,
                    seq=self.ev_pub.next_seq(),
                    kind=EVENT_DONE,
                    detail=self.done_detail(),
                    source=event_source(self.component, self.name),
                )
            )
        if self.token is not None:
            self.token.undeclare()

    def summary(self) -> None:
        from zentrack.components.common import print_summary

        print_summary(
            self.component,
            self.name,
            robot=self.robot,
            published={p.key: p.count for p in (*self.publishers, self.ev_pub)},
            received=self.received.snapshot(),
            rejected=dict(self.rejections.counts),
            **self.counters(),
        )


def serve_nodes(args: Any, log: Any, make: Callable[[zenoh.Session, Any], list[RobotNode]]) -> int:
    """The body of a trajectory or controller process: open the session, build the nodes
    (one per robot served), subscribe them — each on its own keys, or with several robots one
    :class:`ByRobot` subscriber per topic — declare their tokens, wait for SIGINT/SIGTERM,
    then undeclare, ``done``, tokens, session, summaries (:class:`RobotNode`)."""
    from zentrack.components.common import StopSignal, open_session, zenoh_config
    from zentrack.messages.wire import every_robot

    stop = StopSignal()
    with open_session(zenoh_config(args)) as session:
        nodes = make(session, stop)
        shared: list[ByRobot] = []
        if len(nodes) == 1:
            nodes[0].subscribe(session)
        else:
            by_topic: dict[str, dict[str, Callable[[Any], None]]] = {}
            for n in nodes:
                for topic, cb in n.subscriptions():
                    by_topic.setdefault(topic, {})[n.robot] = cb
            shared = [
                ByRobot(session, args.prefix, every_robot(args.prefix, topic), handlers)
                for topic, handlers in by_topic.items()
            ]
        for n in nodes:
            n.announce(session)
        stop.wait()
        log.info("stopping (signal %s)", stop.signum)
        for b in shared:
            b.undeclare()
        for n in nodes:
            n.close()
    for n in nodes:
        n.summary()
    return 0
