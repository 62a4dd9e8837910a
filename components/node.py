"""The Node context every component process runs on, and the code robot-side processes
share beyond :mod:`zentrack.components.common`.

- :class:`Node` / :class:`RobotNode` and :func:`serve_nodes` / :func:`serve`: a component is
  its callbacks and its core; the lifetime rules (subscribers before the token, the ``done``
  Event last, undeclare, session close, one summary line) are written once, here.

- :func:`load_scenario_arg`: ``--scenario FILE`` (TOML as written by a user, or the resolved
  JSON the launcher writes into the run folder) plus ``--set`` overrides.
- :class:`LivenessWatch`: a liveliness subscriber (``history=True``) that keeps the set of
  tokens present and lets a thread wait, bounded, until given tokens are there.
- :class:`Counts`: thread-safe per-key counters for the summary line.
- :func:`robot_names`: the robots of ``--robot r1[,r2…]``; :class:`ByRobot`: one subscriber
  per topic for all of them (beyond :data:`OWN_KEYS_UP_TO` robots).
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any, TypeVar

import zenoh

from zentrack.components.common import (
    PEER_LINK_BOUND,
    Rejections,
    SeqPublisher,
    SessionConfig,
    StopSignal,
    await_peers,
    decode_or_reject,
    open_session,
    print_summary,
    zenoh_config,
)
from zentrack.messages.wire import (
    EVENT_DONE,
    TOPIC_CMD,
    TOPIC_STATE,
    Event,
    check_name,
    event_source,
    every_robot,
    logger_sync_all,
    robot_of,
)

__all__ = [
    "ByRobot",
    "Counts",
    "LivenessWatch",
    "Node",
    "RobotNode",
    "add_scenario_args",
    "load_scenario_arg",
    "robot_names",
    "serve",
    "serve_nodes",
    "sync_loggers",
]


def robot_names(text: str) -> list[str]:
    """``--robot r1`` or ``--robot r1,r2,r3`` (a process serving several robots, each with its
    own keys, token and summary): the names, checked, in order, without repeats."""
    names = [check_name(n.strip(), "robot name") for n in text.split(",")]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"--robot: {dup} named more than once")
    return names


def add_scenario_args(ap: Any) -> None:
    ap.add_argument(
        "--scenario", default=None, metavar="FILE", help="scenario file (.toml, or .json)"
    )
    # imported here, not at the top: numpy only when this runs
    from zentrack.config.scenario import add_set_flag

    add_set_flag(ap, "a scenario field", "duration=10")


def load_scenario_arg(path: str | Path, overrides: Iterable[str] = ()) -> Any:
    """Load a scenario from TOML or from the resolved JSON a launcher wrote.

    The typed loader is ``zentrack.config.scenario`` (deploy re-exports it).  Loaded once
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
    # imported here, not at the top: numpy only when this runs
    from zentrack.config.scenario import ScenarioError, load_scenario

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
    """One subscriber for a topic of the robots a process serves (``--robot r1,r2,…``, more
    than :data:`OWN_KEYS_UP_TO` of them):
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


Callback = Callable[[Any], None]


class Node:
    """What every component process is on its session, whatever it serves: its callbacks and
    its core.  The lifetime rules live here and in :func:`serve`, not in each component:
    subscribers first, then the liveliness token (*alive means answering*); at the end the
    subscribers go, then the node's last words (a robot node's ``done`` Event: the logger's
    drain waits for it), then the token; the session closes; one summary line.

    A subclass sets ``component``, lists its subscriptions (key expression, callback) in
    :meth:`subscriptions`, names its token in :attr:`token_key` and prints its
    :meth:`summary`.  :meth:`run` is what the node does while the process lives: by default
    it waits for SIGINT/SIGTERM; a node with a loop of its own (the sim's ticks) sets
    ``has_loop`` and runs it there — in a thread of its own when a process serves several.
    ``rc``: the node's exit status (the process exits with the largest)."""

    component = "node"
    has_loop = False
    #: the node publishes what the logger records: before its token goes, the process waits
    #: until every logger has taken it (:func:`sync_loggers`)
    syncs_loggers = False

    def __init__(self, name: str, stop: Any, log: Any) -> None:
        self.name = name
        self.stop = stop
        self.log = log
        self.subs: list[Any] = []
        self.token: Any = None
        self.rc = 0

    @property
    def token_key(self) -> str:
        raise NotImplementedError

    def subscriptions(self) -> list[tuple[str, Callback]]:
        """(key expression, callback) for each subscriber this node declares."""
        return []

    def subscribe(self, session: zenoh.Session) -> None:
        self.subs = [session.declare_subscriber(k, cb) for k, cb in self.subscriptions()]

    def announce(self, session: zenoh.Session) -> None:
        """After every subscriber of the process: the liveliness token."""
        self.token = session.liveliness().declare_token(self.token_key)

    def run(self) -> None:
        self.stop.wait()
        self.log.info("stopping (signal %s)", self.stop.signum)

    def last_words(self) -> None:
        """The node's final messages: after its subscribers went, before its token goes."""

    def close(self) -> None:
        """The subscribers go, then the last words; the token stays until :meth:`release`
        (the process first syncs with the loggers: :func:`sync_loggers`)."""
        for s in self.subs:
            with contextlib.suppress(Exception):  # the session may already be closed
                s.undeclare()
        self.last_words()

    def release(self) -> None:
        """The token goes: the last thing the node does on the session."""
        if self.token is not None:
            with contextlib.suppress(Exception):
                self.token.undeclare()
            self.token = None

    def summary(self) -> None:
        """The node's ``ZENTRACK_SUMMARY`` line (after the session closed)."""


class RobotNode(Node):
    """A :class:`Node` for one robot (trajectory, controller, sim): its subscriptions are
    per-robot topics (:meth:`topics`), on its own keys — or, with several robots in a
    process (more than :data:`OWN_KEYS_UP_TO`), one :class:`ByRobot` subscriber per topic for
    all of them — and its last word is
    the ``done`` Event on the robot's ``event`` key.

    A subclass sets ``component`` and ``name``, lists its topics in :meth:`topics` and says
    what it did in :meth:`done_detail` / :meth:`counters`; its callbacks take ``self.lock``
    while they publish (so ``done`` is really last) and record the stamp they answered in
    ``self.last_stamp``."""

    syncs_loggers = True

    def __init__(self, session: zenoh.Session, keys: Any, name: str, stop: Any, log: Any) -> None:
        super().__init__(name, stop, log)
        self.keys = keys
        self.robot: str = keys.robot
        self.rejections = Rejections(log)
        self.received = Counts()
        self.lock = threading.Lock()
        self.ev_pub = SeqPublisher(session, keys.event)
        self.publishers: list[Any] = []  # the data publishers, for the summary
        self.last_stamp = 0.0

    @property
    def token_key(self) -> str:
        return str(self.keys.alive(self.component, self.name))

    def topics(self) -> list[tuple[str, Callback]]:
        """(topic, callback) for each per-robot topic this node listens to (``cmd``: every
        controller's commands)."""
        raise NotImplementedError

    def subscriptions(self) -> list[tuple[str, Callback]]:
        return [(topic_key(self.keys, topic), cb) for topic, cb in self.topics()]

    def done_detail(self) -> str:
        return ""

    def head(self) -> dict[str, Any]:
        """Summary fields between ``robot`` and ``published``."""
        return {}

    def counters(self) -> dict[str, Any]:
        return {}

    def take(self, sample: Any, kind: Any) -> Any:
        """What a callback does first: count the sample, skip it while stopping (a backlog is
        not answered: the session is closing), decode it strictly (malformed: dropped and
        counted).  The message, or None."""
        self.received.add(str(sample.key_expr))
        if self.stop.is_set():
            return None
        return decode_or_reject(kind, sample, self.rejections)

    def put_event(self, stamp: float, kind: str, detail: str) -> None:
        """An Event of this node on its robot's ``event`` key."""
        self.ev_pub.put(
            Event(
                stamp=stamp,
                seq=self.ev_pub.next_seq(),
                kind=kind,
                detail=detail,
                source=event_source(self.component, self.name),
            )
        )

    def last_words(self) -> None:
        with self.lock:  # the very last message: the logger's drain waits for it
            self.put_event(self.last_stamp, EVENT_DONE, self.done_detail())

    def summary(self) -> None:
        print_summary(
            self.component,
            self.name,
            robot=self.robot,
            **self.head(),
            published={p.key: p.count for p in (*self.publishers, self.ev_pub)},
            received=self.received.snapshot(),
            rejected=dict(self.rejections.counts),
            **self.counters(),
        )


def topic_key(keys: Any, topic: str) -> str:
    """The key of one robot's topic (``cmd``/``state``: every controller's, ``…/cmd/*``)."""
    if topic == TOPIC_STATE:
        return str(keys.state_any)
    return str(keys.cmd_any if topic == TOPIC_CMD else keys.of(topic))


def every_robot_key(prefix: str, topic: str) -> str:
    """The key of a topic of every robot (``cmd``/``state``: every controller's, ``…/*/cmd/*``)."""
    return every_robot(prefix, topic, "*" if topic in (TOPIC_CMD, TOPIC_STATE) else None)


N = TypeVar("N", bound=Node)


def serve_nodes(
    session: SessionConfig,
    log: Any,
    make: Callable[[zenoh.Session, Any], Sequence[N]],
    stop: Any = None,
) -> int:
    """The body of a component process: its session (:func:`open_session` of ``session``, a
    :class:`~zentrack.components.common.SessionConfig`: ``common.session_config(args)`` in
    ``main``), a stop signal (default: :class:`StopSignal` with its watchdog), then
    :func:`serve`."""
    stop = StopSignal() if stop is None else stop
    return serve(linked_session(session, log), session.prefix, log, make, stop)


@contextlib.contextmanager
def linked_session(session: SessionConfig, log: Any) -> Iterator[zenoh.Session]:
    """:func:`open_session` of ``session``; with peer links, once they are up
    (:func:`await_peers`: the process is ready, and declares its token, after that)."""
    with open_session(zenoh_config(session)) as s:
        if session.peers and not await_peers(s, len(session.peers)):
            log.warning("not every peer link is up after %.0f s (%s): the router relays",
                        PEER_LINK_BOUND, ", ".join(session.peers))  # fmt: skip
        yield s


def serve(
    opened: AbstractContextManager[Any],
    prefix: str,
    log: Any,
    make: Callable[[Any, Any], Sequence[N]],
    stop: Any,
) -> int:
    """The lifetime of a process' nodes on one session (``opened``: a context manager that
    gives the session and closes it): build the nodes (one per robot served, or the one
    node of the process), subscribe them — each on its own keys, or with several robots one
    :class:`ByRobot` subscriber per topic — declare their tokens, run them (wait for the stop
    signal; a node with a loop runs it, several in a thread each), then undeclare, last words
    (``done``), tokens, session, summaries (:class:`Node`).  An error is logged and the exit
    status is 1; the nodes still close and print their summaries.  Returns the largest
    ``rc``."""
    nodes: list[N] = []
    try:
        with opened as session:
            nodes = list(make(session, stop))
            shared: list[ByRobot] = []
            try:
                shared = _subscribe(session, prefix, nodes)
                for n in nodes:
                    n.announce(session)
                _run(nodes, stop, log)
            except Exception as e:
                log.error("%s failed: %s: %s", nodes[0].component, type(e).__name__, e)
                for n in nodes:
                    n.rc = max(n.rc, 1)
            finally:
                for b in shared:
                    b.undeclare()
                try:
                    for n in nodes:
                        n.close()
                    if any(n.syncs_loggers for n in nodes):
                        sync_loggers(session, prefix, log)
                finally:
                    for n in nodes:
                        n.release()
    finally:
        for n in nodes:
            n.summary()
    return max((n.rc for n in nodes), default=0)


#: the longest (s) a process' last words wait for the loggers' sync replies: a logger that
#: is stopped or gone must not hold a component's shutdown
SYNC_TIMEOUT = 2.0


def sync_loggers(session: Any, prefix: str, log: Any = None, timeout: float = SYNC_TIMEOUT) -> int:
    """Wait until every logger has taken what this session published: a query to every
    logger's sync queryable (:func:`~zentrack.messages.wire.logger_sync_all`), at the data's
    priority and congestion control, so it travels behind the session's samples on every hop
    and a logger answers it only after its subscriber has taken them.  Called after the last
    words (``done``) and before the token goes: the token's deletion travels at Zenoh's
    control priority and would otherwise overtake data still queued on the way to a logger,
    which then ends its drain and loses that data uncounted.  Bounded by ``timeout``.  The
    number of loggers that answered."""
    n = 0
    try:
        replies = session.get(
            logger_sync_all(prefix),
            timeout=timeout,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.DATA,
        )
        for reply in replies:
            if getattr(reply, "ok", None) is not None:
                n += 1
    except Exception as e:  # a closed session: nothing more can be delivered anyway
        if log is not None:
            log.warning("sync with the loggers failed: %s: %s", type(e).__name__, e)
    return n


#: a process serving at most this many robots subscribes to each one's own keys; one serving
#: more shares one :class:`ByRobot` per topic.  Each subscriber is a Python thread, so many
#: robots want the shared one; but a wildcard brings every robot's samples, and a process
#: serving a few of many robots (a controller of a sweep's launch: 1-3 of 7-12) then took
#: each one of them to drop it (docs/performance.md, "Own keys").
OWN_KEYS_UP_TO = 4


def _subscribe(session: Any, prefix: str, nodes: Sequence[Node]) -> list[ByRobot]:
    """Every node's subscribers; the robot nodes of a process serving more than
    :data:`OWN_KEYS_UP_TO` robots share one :class:`ByRobot` per topic.  The shared
    subscribers (to undeclare first)."""
    robots = [n for n in nodes if isinstance(n, RobotNode)]
    if len(robots) <= OWN_KEYS_UP_TO:
        robots = []
    for n in nodes:
        if n not in robots:
            n.subscribe(session)
    by_topic: dict[str, dict[str, Callback]] = {}
    for r in robots:
        for topic, cb in r.topics():
            by_topic.setdefault(topic, {})[r.robot] = cb
    return [
        ByRobot(session, prefix, every_robot_key(prefix, topic), handlers)
        for topic, handlers in by_topic.items()
    ]


#: longest the main thread blocks at once joining the nodes' threads: CPython runs a signal
#: handler only once the main thread is back in the interpreter
JOIN_SLICE = 0.2


def _run(nodes: Sequence[Node], stop: Any, log: Any) -> None:
    if len(nodes) == 1:
        nodes[0].run()
        return
    if not any(n.has_loop for n in nodes):
        stop.wait()
        log.info("stopping (signal %s)", stop.signum)
        return

    def one(n: Node) -> None:
        try:
            n.run()
        except Exception as e:  # one robot's failure must not hide the others' summaries
            log.error("%s: %s: %s", n.name, type(e).__name__, e)
            n.rc = max(n.rc, 1)

    threads = [threading.Thread(target=one, args=(n,), name=f"node-{n.name}") for n in nodes]
    for t in threads:
        t.start()
    for t in threads:
        while t.is_alive():
            t.join(JOIN_SLICE)
