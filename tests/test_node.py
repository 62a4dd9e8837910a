"""The Node context (components/node.py) on a fake session: the lifetime order every component
process follows — subscribers before the liveliness token, the ``done`` Event as the last
message, then the token goes, the session closes, one summary line per node — for one robot,
for several robots in one process (one subscriber per topic), for nodes with a loop of their
own (the sim), for the logger, and when something fails.

The fake session records what is declared, put and undeclared, in order; it is pure logic
(no Zenoh): the real sessions are the runtime tests'.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from zentrack.components.common import parse_summaries
from zentrack.components.node import OWN_KEYS_UP_TO, Node, RobotNode, serve
from zentrack.messages.wire import (
    EVENT_DONE,
    TOPIC_CMD,
    TOPIC_POSE,
    TOPIC_REFERENCE,
    Event,
    Keys,
    decode,
    logger_sync_all,
)

LOG = logging.getLogger("test_node")
PREFIX = "zt"


class _Channel:
    """A subscriber's FIFO channel (``Subscriber.handler``) that never receives: recv waits
    until the subscriber is undeclared, then raises as Zenoh's closed channel does."""

    def __init__(self) -> None:
        self.closed = threading.Event()

    def recv(self) -> Any:
        self.closed.wait()
        raise RuntimeError("channel is empty and closed")

    def try_recv(self) -> Any:
        if self.closed.is_set():
            raise RuntimeError("channel is empty and closed")
        return None


class _Handle:
    def __init__(self, record: list[tuple[str, ...]], what: str, key: str) -> None:
        self.record, self.what, self.key = record, what, key
        self.handler = _Channel()

    def undeclare(self) -> None:
        self.record.append((self.what, self.key))
        self.handler.closed.set()


class _Publisher:
    def __init__(self, record: list[tuple[str, ...]], key: str) -> None:
        self.record, self.key = record, key

    def put(self, payload: bytes) -> None:
        kind = decode(Event, payload).kind if self.key.endswith("/event") else ""
        self.record.append(("put", self.key, kind))

    def undeclare(self) -> None:
        pass


class _Liveliness:
    def __init__(self, record: list[tuple[str, ...]]) -> None:
        self.record = record

    def declare_token(self, key: str) -> _Handle:
        self.record.append(("token", key))
        return _Handle(self.record, "untoken", key)

    def declare_subscriber(self, key: str, cb: Any, history: bool = False) -> _Handle:
        self.record.append(("watch", key))
        return _Handle(self.record, "unwatch", key)

    def get(self, key: str, timeout: float = 0.0) -> list[Any]:
        return []


class FakeSession:
    """What the nodes call on a ``zenoh.Session``, recorded in order."""

    def __init__(self) -> None:
        self.record: list[tuple[str, ...]] = []

    def declare_subscriber(self, key: str, cb: Any) -> _Handle:
        self.record.append(("sub", key))
        return _Handle(self.record, "unsub", key)

    def declare_publisher(self, key: str, **kw: Any) -> _Publisher:
        return _Publisher(self.record, key)

    def liveliness(self) -> _Liveliness:
        return _Liveliness(self.record)

    def declare_queryable(self, key: str, cb: Any) -> _Handle:
        self.record.append(("queryable", key))
        return _Handle(self.record, "unqueryable", key)

    def get(self, key: str, **kw: Any) -> list[Any]:
        self.record.append(("get", key))
        return []


class FakeStop:
    """A StopSignal without signal handlers: already set, or set by the test."""

    def __init__(self, is_set: bool = True) -> None:
        self.event = threading.Event()
        self.signum: int | None = 15 if is_set else None
        if is_set:
            self.event.set()

    def wait(self, timeout: float | None = None) -> bool:
        return self.event.wait(timeout)

    def is_set(self) -> bool:
        return self.event.is_set()


def opened(session: FakeSession) -> contextlib.AbstractContextManager[FakeSession]:
    @contextlib.contextmanager
    def cm() -> Iterator[FakeSession]:
        try:
            yield session
        finally:
            session.record.append(("close",))

    return cm()


class Answerer(RobotNode):
    """A robot node that listens to pose (and reference) and records its summary."""

    component = "trajectory"

    def __init__(self, session: FakeSession, robot: str, stop: FakeStop, **kw: Any) -> None:
        super().__init__(session, Keys(robot, PREFIX), robot, stop, LOG)  # type: ignore[arg-type]
        self.session = session
        self.extra_topics: list[str] = kw.get("topics", [])

    def topics(self) -> list[tuple[str, Any]]:
        return [(t, lambda s: None) for t in (TOPIC_POSE, *self.extra_topics)]

    def done_detail(self) -> str:
        return "answered"

    def summary(self) -> None:
        self.session.record.append(("summary", self.name))
        super().summary()


def test_one_robot_node_subscribes_then_announces_and_says_done_last(capsys) -> None:
    session = FakeSession()
    k = Keys("r1", PREFIX)
    rc = serve(opened(session), PREFIX, LOG, lambda s, stop: [Answerer(s, "r1", stop)], FakeStop())
    assert rc == 0
    assert session.record == [
        ("sub", k.pose),
        ("token", k.alive("trajectory", "r1")),
        ("unsub", k.pose),
        ("put", k.event, EVENT_DONE),
        ("get", logger_sync_all(PREFIX)),  # every logger has taken what we published
        ("untoken", k.alive("trajectory", "r1")),
        ("close",),
        ("summary", "r1"),
    ]
    (summ,) = parse_summaries(capsys.readouterr().out)
    assert list(summ)[:6] == ["component", "name", "robot", "published", "received", "rejected"]
    assert summ["component"] == "trajectory" and summ["published"] == {k.event: 1}


def test_a_few_robots_subscribe_each_to_its_own_keys() -> None:
    """Up to OWN_KEYS_UP_TO robots in a process: no wildcard (it would bring every other
    robot's samples too, to be dropped)."""
    session = FakeSession()
    names = [f"r{i}" for i in range(1, OWN_KEYS_UP_TO + 1)]
    rc = serve(
        opened(session),
        PREFIX,
        LOG,
        lambda s, stop: [Answerer(s, r, stop, topics=[TOPIC_CMD]) for r in names],
        FakeStop(),
    )
    assert rc == 0
    subs = [x[1] for x in session.record if x[0] == "sub"]
    assert subs == [k for r in names for k in (f"zt/{r}/pose", f"zt/{r}/cmd/*")]


def test_many_robots_share_one_subscriber_per_topic_before_any_token() -> None:
    session = FakeSession()
    topics = [TOPIC_REFERENCE, TOPIC_CMD]
    names = [f"r{i}" for i in range(1, OWN_KEYS_UP_TO + 2)]
    rc = serve(
        opened(session),
        PREFIX,
        LOG,
        lambda s, stop: [Answerer(s, r, stop, topics=topics) for r in names],
        FakeStop(),
    )
    assert rc == 0
    rec = session.record
    subs = [x for x in rec if x[0] == "sub"]
    assert subs == [("sub", "zt/*/pose"), ("sub", "zt/*/reference"), ("sub", "zt/*/cmd/*")]
    first_token = next(i for i, x in enumerate(rec) if x[0] == "token")
    assert all(rec.index(s) < first_token for s in subs)
    for r in names:
        k = Keys(r, PREFIX)
        done = rec.index(("put", k.event, EVENT_DONE))
        assert (
            rec.index(("unsub", "zt/*/pose"))
            < done
            < rec.index(("get", logger_sync_all(PREFIX)))  # one sync for the process
            < rec.index(("untoken", k.alive("trajectory", r)))
        )
    assert [x for x in rec if x[0] == "get"] == [("get", logger_sync_all(PREFIX))]
    assert rec.index(("close",)) < rec.index(("summary", "r1")) < rec.index(("summary", "r2"))


class Looping(Node):
    """A node with a loop of its own; its run ends by itself (or fails)."""

    component = "sim"
    has_loop = True

    def __init__(self, name: str, stop: FakeStop, rc: int = 0, fail: bool = False) -> None:
        super().__init__(name, stop, LOG)
        self.want_rc, self.fail = rc, fail
        self.thread = ""
        self.closed = False
        self.summarised = False

    @property
    def token_key(self) -> str:
        return f"{PREFIX}/{self.name}/alive/sim/{self.name}"

    def run(self) -> None:
        self.thread = threading.current_thread().name
        if self.fail:
            raise RuntimeError("boom")
        self.rc = self.want_rc

    def close(self) -> None:
        super().close()
        self.closed = True

    def summary(self) -> None:
        self.summarised = True


def test_nodes_with_a_loop_run_in_a_thread_each_and_the_largest_rc_is_the_exit_status() -> None:
    stop = FakeStop(is_set=False)  # the loops end by themselves: nobody signals
    nodes = [Looping("a", stop), Looping("b", stop, rc=1), Looping("c", stop, fail=True)]
    rc = serve(opened(FakeSession()), PREFIX, LOG, lambda s, st: nodes, stop)
    assert rc == 1
    assert [n.thread for n in nodes] == ["node-a", "node-b", "node-c"]
    assert [n.rc for n in nodes] == [0, 1, 1]  # c failed: logged, its rc is 1
    assert all(n.closed and n.summarised for n in nodes)


def test_one_loop_node_runs_in_the_main_thread() -> None:
    node = Looping("a", FakeStop(is_set=False))
    assert serve(opened(FakeSession()), PREFIX, LOG, lambda s, st: [node], node.stop) == 0
    assert node.thread == threading.main_thread().name


def test_a_failure_before_the_run_still_closes_and_summarises(caplog) -> None:
    class Broken(Looping):
        def announce(self, session: Any) -> None:
            raise OSError("no backend")

    session = FakeSession()
    node = Broken("a", FakeStop())
    with caplog.at_level(logging.ERROR):
        rc = serve(opened(session), PREFIX, LOG, lambda s, st: [node], node.stop)
    assert rc == 1 and node.closed and node.summarised and node.thread == ""
    assert "sim failed: OSError: no backend" in caplog.text
    assert ("token", node.token_key) not in session.record and session.record[-1] == ("close",)


# ---------------------------------------------------------------------------------------------
# the sim and the logger on the context
# ---------------------------------------------------------------------------------------------


def _sim_robot(component: str = "sim") -> tuple[Any, Any]:
    """A standalone robot's config and Robot (the typed standalone scenario, 2 ticks shorter
    than a second and a 10 ms lockstep wait: every tick times out)."""
    import dataclasses

    from zentrack.components.common import SessionConfig
    from zentrack.components.robot_process import (
        RobotProcessConfig,
        robots_of,
        standalone_scenario,
    )

    cfg = RobotProcessConfig(
        session=SessionConfig(prefix=PREFIX),
        robots=("r1",),
        component=component,  # type: ignore[arg-type]
        timing="lockstep",
        wait_timeout=1.0,
    )
    sc = dataclasses.replace(
        standalone_scenario(cfg.robots, None), duration=0.2, lockstep_timeout=0.01
    )
    (r,) = robots_of(cfg, LOG, sc)
    return cfg, r


def test_the_sim_node_publishes_its_run_between_its_token_and_done(capsys) -> None:
    """Lockstep without a controller: every tick times out; start, poses, Applied, done."""
    from zentrack.components.robot_process import SimNode

    cfg, r = _sim_robot()
    session = FakeSession()
    stop = FakeStop(is_set=False)
    try:
        rc = serve(opened(session), PREFIX, LOG, lambda s, st: [SimNode(s, r, cfg, st, LOG)], stop)
    finally:
        stop.event.set()  # ends the node's wake-up thread
    assert rc == 0
    k = Keys("r1", PREFIX)
    rec = [x for x in session.record if x[0] != "put" or x[1] != k.applied]
    token = ("token", k.alive("sim", "r1"))
    assert rec[:4] == [("sub", k.cmd_any), ("sub", k.select), ("watch", k.alive_controllers), token]
    puts = [x for x in rec if x[0] == "put"]
    assert puts[0] == ("put", k.event, "start") and puts[-1] == ("put", k.event, EVENT_DONE)
    assert [x[1] for x in puts].count(k.pose) == 3
    assert rec[-7:] == [
        ("unsub", k.cmd_any),
        ("unsub", k.select),
        ("put", k.event, EVENT_DONE),
        ("unwatch", k.alive_controllers),
        ("get", logger_sync_all(PREFIX)),
        ("untoken", k.alive("sim", "r1")),
        ("close",),
    ]
    (summ,) = parse_summaries(capsys.readouterr().out)
    assert list(summ)[:5] == ["component", "name", "robot", "timing", "completed"]
    assert summ["completed"] is True and summ["ticks"] == 3 and summ["timeouts"] == 3
    assert summ["published"] == {k.pose: 3, k.applied: 3, k.event: 5}  # start, 3 timeouts, done


def test_the_sim_node_that_is_not_ready_says_stopped_then_done(capsys) -> None:
    from zentrack.components.backend import Backend
    from zentrack.components.robot_process import SimNode

    class NotReady(Backend):
        def prepare(self, stop: Any, timeout: float) -> str | None:
            return "no odometry"

    cfg, r = _sim_robot("bridge")
    session = FakeSession()
    stop = FakeStop(is_set=False)
    try:
        rc = serve(
            opened(session),
            PREFIX,
            LOG,
            lambda s, st: [SimNode(s, r, cfg, st, LOG, lambda s_, out: NotReady())],
            stop,
        )
    finally:
        stop.event.set()
    assert rc == 1
    k = Keys("r1", PREFIX)
    puts = [x for x in session.record if x[0] == "put"]
    assert puts == [("put", k.event, "stopped"), ("put", k.event, EVENT_DONE)]
    (summ,) = parse_summaries(capsys.readouterr().out)
    assert summ["component"] == "bridge" and summ["completed"] is False


def test_the_logger_node_watches_before_its_token_and_stops_recording_before_it_goes(
    tmp_path: Path, capsys
) -> None:
    from zentrack.components.common import SessionConfig
    from zentrack.components.logger import LoggerConfig, LoggerNode
    from zentrack.messages.logfile import McapLog
    from zentrack.messages.wire import alive_all, all_keys, logger_sync, run_alive, run_record

    cfg = LoggerConfig(
        session=SessionConfig(prefix=PREFIX),
        out=str(tmp_path / "x.mcap"),
        name="lg",
        queue_size=10,
        drain_timeout=0.1,
        drain_grace=0.0,
        drain_ignore=(),
    )
    own = run_alive(PREFIX, "logger", "lg")
    node = LoggerNode(cfg, own, McapLog(cfg.out, prefix=PREFIX), FakeStop(), LOG)
    session = FakeSession()
    assert serve(opened(session), PREFIX, LOG, lambda s, st: [node], node.stop) == 0
    run_watch = f"{PREFIX}/@run/alive/**"
    sync, record = logger_sync(PREFIX, "lg"), run_record(PREFIX)
    assert session.record == [
        ("sub", all_keys(PREFIX)),
        ("queryable", sync),
        ("watch", alive_all(PREFIX)),
        ("watch", run_watch),
        ("queryable", record),
        ("token", own),
        ("unsub", all_keys(PREFIX)),
        ("unqueryable", sync),
        ("unwatch", alive_all(PREFIX)),
        ("unwatch", run_watch),
        ("unqueryable", record),
        ("untoken", own),  # the logger syncs with nobody: it is the one synced with
        ("close",),
    ]
    assert not node.rec.accepting  # its last words: the buffer was written before the token went
    node.summary()  # once only: what the logger's main calls again when the session never opened
    (summ,) = parse_summaries(capsys.readouterr().out)
    assert summ["component"] == "logger" and summ["out"] == cfg.out
    assert summ["drain"]["hurried"] is False


@pytest.fixture(autouse=True)
def _no_stray_threads() -> Iterator[None]:
    before = set(threading.enumerate())
    yield
    for t in set(threading.enumerate()) - before:
        t.join(5)
