"""Shared helpers of the runtime tests: free ports, child processes that are always killed,
launching scenarios, reading MCAP logs back, and a Zenoh client session for observers.

Every wait is bounded; nothing sleeps to synchronise (tests wait on process output lines,
liveliness tokens or samples).
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from zentrack.deploy.bytecode import compile_own

REPO = Path(__file__).resolve().parent.parent
DEPLOY = REPO / "deploy"


def pytest_configure(config: pytest.Config) -> None:
    """zentrack's modules byte-compiled before any test starts a process that imports them, as
    the launcher does before its children (deploy/bytecode.py); a no-op once they are."""
    compile_own()


def free_port(host: str = "127.0.0.1") -> int:
    """A loopback TCP port the OS just handed out (unique across parallel test runs)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def zentrack_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "zentrack", *args]


@dataclass
class Child:
    """A child process whose merged output is read by a thread into ``lines``."""

    proc: subprocess.Popen
    lines: list[str] = field(default_factory=list)
    _q: queue.Queue = field(default_factory=queue.Queue)
    _done: threading.Event = field(default_factory=threading.Event)

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)
            self._q.put(line)
        self._done.set()
        self._q.put(None)

    def wait_line(self, pred: Callable[[str], bool], timeout: float) -> str:
        """The first (new) output line matching ``pred``; fails after ``timeout``."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no matching line within {timeout} s:\n{self.text[-4000:]}")
            try:
                line = self._q.get(timeout=left)
            except queue.Empty:
                continue
            if line is None:
                raise AssertionError(f"process exited without the line:\n{self.text[-4000:]}")
            if pred(line):
                return line

    def wait(self, timeout: float) -> int:
        rc = self.proc.wait(timeout=timeout)
        self._done.wait(timeout=5)
        return rc

    @property
    def text(self) -> str:
        return "".join(self.lines)


class Procs:
    """Starts processes in their own process groups; ``close()`` kills every group."""

    def __init__(self) -> None:
        self.children: list[Child] = []

    def start(
        self,
        argv: list[str],
        cwd: Path | None = None,
        env: dict[str, str] | None = None,
        log: Path | None = None,
    ) -> Child:
        """``log``: the process is a launcher writing that launch.log (:class:`LaunchChild`)."""
        env = {**(os.environ if env is None else env), "PYTHONUNBUFFERED": "1"}
        proc = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            env=env,
            cwd=cwd,
            start_new_session=True,
        )
        c = Child(proc) if log is None else LaunchChild(proc, log=log)
        threading.Thread(target=c._pump, daemon=True).start()
        if isinstance(c, LaunchChild):
            threading.Thread(target=c._tail, daemon=True).start()
        self.children.append(c)
        return c

    def close(self) -> None:
        for c in self.children:
            if c.proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(c.proc.pid, signal.SIGINT)
        for c in self.children:
            try:
                c.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(c.proc.pid, signal.SIGKILL)
                c.proc.wait(timeout=5)


@pytest.fixture
def procs() -> Iterator[Procs]:
    p = Procs()
    try:
        yield p
    finally:
        p.close()


def pids_with(text: str, same_netns: bool | None = None) -> list[int]:
    """PIDs of live (non-zombie) processes whose command line contains ``text``; with
    ``same_netns`` only those in this process's network namespace (True) or in another (False).
    A port number is unique per namespace only: a run inside a test's namespace and one on
    this host's loopback can both hold ``127.0.0.1:<port>`` (a port free here was free there),
    so a teardown that kills by port must look in its own run's namespace only."""
    mine = os.stat("/proc/self/ns/net").st_ino
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            stat = (d / "stat").read_text()
            here = os.stat(d / "ns" / "net").st_ino == mine
        except OSError:
            continue
        if text in cmd and ") Z" not in stat and same_netns in (None, here):
            out.append(int(d.name))
    return out


@dataclass
class LaunchChild(Child):
    """``zentrack launch``'s output as a test reads it: launch.log (every child's lines and
    the launcher's, the progress lines), tailed as it grows, and what the launcher wrote on
    stdout/stderr that is not in the log (errors before the run folder, tracebacks) — the
    ``[label] …`` lines on stdout are the log's own, read from the log."""

    log: Path | None = None
    _open: int = 2
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def _put(self, line: str) -> None:
        with self._lock:
            self.lines.append(line)
        self._q.put(line)

    def _end(self) -> None:
        with self._lock:
            self._open -= 1
            last = self._open == 0
        if last:
            self._done.set()
            self._q.put(None)

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if not line.startswith("["):
                self._put(line)
        self.proc.wait()
        self._end()

    def _tail(self) -> None:
        """launch.log's lines as they are written, until the launcher has exited."""
        assert self.log is not None
        pos, rest = 0, ""
        while True:
            exited = self.proc.poll() is not None
            with contextlib.suppress(OSError):
                with open(self.log, encoding="utf-8", errors="replace") as f:
                    f.seek(pos)
                    chunk = f.read()
                    pos = f.tell()
                rest += chunk
                *whole, rest = rest.split("\n")
                for line in whole:
                    self._put(line + "\n")
            if exited:
                if rest:
                    self._put(rest)
                self._end()
                return
            time.sleep(0.02)  # polling a file's growth, not a synchronisation


@dataclass
class Launch:
    child: Child
    port: int
    out: Path

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    @property
    def mcap(self) -> Path:
        return self.out / "run.mcap"

    def leftovers(self) -> list[int]:
        return pids_with(f"127.0.0.1:{self.port}", same_netns=True)


@pytest.fixture
def launch(procs: Procs, tmp_path: Path) -> Iterator[Callable[..., Launch]]:
    """``launch(scenario, *flags, name=...)`` starts ``zentrack launch`` on a free port; after
    the test, anything still holding that port in its command line is killed (and the test
    fails if something had to be)."""
    started: list[Launch] = []

    def start(
        scenario: str | Path, *flags: str, name: str | None = None, wait_router: bool = True
    ) -> Launch:
        port = free_port()
        out = tmp_path / (name or f"run{len(started)}")
        argv = zentrack_argv(
            "launch", str(scenario), "--out", str(out), "--port", str(port), *flags
        )
        lc = Launch(procs.start(argv, cwd=tmp_path, log=out / "launch.log"), port, out)
        started.append(lc)
        if wait_router:  # observers may connect once this line is out
            lc.child.wait_line(lambda s: "router ready on" in s, 60)
        return lc

    try:
        yield start
    finally:
        orphans = []
        for lc in started:
            if lc.child.proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(lc.child.proc.pid, signal.SIGTERM)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    lc.child.proc.wait(timeout=40)
            mine = {c.proc.pid for c in procs.children}  # the test's own, killed by procs
            left = [p for p in lc.leftovers() if p not in mine]
            orphans += left
            for pid in left:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        assert not orphans, f"processes left behind: {orphans}"


def write_scenario(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# ---------------------------------------------------------------------------------------------
# logs
# ---------------------------------------------------------------------------------------------


@dataclass
class Log:
    """Decoded messages of one MCAP log: topic -> [(log_time_ns, message)] in log order."""

    topics: dict[str, list[tuple[int, Any]]]
    metadata: dict[str, dict[str, str]]

    def msgs(self, topic: str) -> list[Any]:
        return [m for _, m in self.topics.get(topic, [])]

    def times(self, topic: str) -> list[int]:
        return [t for t, _ in self.topics.get(topic, [])]


def read_log(path: Path, prefix: str = "zentrack") -> Log:
    from mcap.reader import make_reader

    from zentrack.messages.wire import WireError, decode_key

    topics: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.topic.startswith("@"):
                continue
            try:
                _, msg = decode_key(channel.topic, message.data, prefix)
            except WireError:
                continue
            topics[channel.topic].append((message.log_time, msg))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return Log(dict(topics), metadata)


# ---------------------------------------------------------------------------------------------
# an observer session
# ---------------------------------------------------------------------------------------------


@contextlib.contextmanager
def client_session(endpoint: str) -> Iterator[Any]:
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    s = zenoh.open(conf)
    try:
        yield s
    finally:
        with contextlib.suppress(Exception):
            s.close()


class Recorder:
    """Subscribes to keys and records ``(monotonic receive time, decoded message)``; lets a
    test wait, bounded, for a sample matching a predicate."""

    def __init__(self, session: Any, key: str, cls: type) -> None:
        from zentrack.messages.wire import decode

        self.items: list[tuple[float, Any]] = []
        self._cond = threading.Condition()
        self._decode = lambda b: decode(cls, b)
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: Any) -> None:
        try:
            m = self._decode(sample.payload.to_bytes())
        except ValueError:
            return
        with self._cond:
            self.items.append((time.monotonic(), m))
            self._cond.notify_all()

    def wait_for(
        self, pred: Callable[[Any], bool], timeout: float, after: float = -1.0
    ) -> tuple[float, Any]:
        deadline = time.monotonic() + timeout
        with self._cond:
            i = 0
            while True:
                for t, m in self.items[i:]:
                    if t > after and pred(m):
                        return t, m
                i = len(self.items)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"no matching sample within {timeout} s")
                self._cond.wait(left)

    def snapshot(self) -> list[tuple[float, Any]]:
        with self._cond:
            return list(self.items)


class Canary:
    """A 100 Hz ticker in the test process: how late the machine itself wakes a sleeper.

    A shared 2-core VM can stall every process for tens of milliseconds; a timing assertion
    of the product is only meaningful when the canary saw no such stall in the same window.
    """

    def __init__(self, period: float = 0.01) -> None:
        self.period = period
        self.lateness: list[float] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        t0 = time.monotonic()
        k = 0
        while not self._stop.is_set():
            k += 1
            due = t0 + k * self.period
            if self._stop.wait(max(0.0, due - time.monotonic())):
                return
            late = time.monotonic() - due
            self.lateness.append(late)
            if late > self.period:  # resynchronise after a stall
                t0, k = time.monotonic(), 0

    def stop(self) -> float:
        """Stop; the worst lateness seen (s)."""
        self._stop.set()
        self._t.join(timeout=2)
        return max(self.lateness, default=0.0)


# ---------------------------------------------------------------------------------------------
# lockstep runs against the in-process simulation
# ---------------------------------------------------------------------------------------------

POSE_FIELDS = ("x", "y", "theta", "v", "w")


def check_robot(log: Any, sc: Any, robot: str, tol: float = 1e-9) -> dict[str, Any]:
    """The robot's logged poses and applied commands equal the in-process run's (a pose
    drop-out tick publishes nothing, in both)."""
    import numpy as np

    from zentrack.deploy.experiments.simulate_cmd import simulate_one
    from zentrack.messages.wire import Applied, Pose

    res = simulate_one(sc, sc.robot(robot))
    base = f"{sc.prefix}/{robot}"
    poses = log.msgs(f"{base}/pose")
    ticks = [k for k in range(len(res.t)) if res.source[k] != "dropout"]
    assert all(isinstance(p, Pose) for p in poses)
    assert [p.seq for p in poses] == ticks, "one pose per tick (but drop-outs), seq = k"
    assert [p.stamp for p in poses] == [k * sc.T for k in ticks], "stamp = k·T"
    got = {f: np.array([getattr(p, f) for p in poses]) for f in POSE_FIELDS}
    for f in POSE_FIELDS:
        err = np.max(np.abs(got[f] - res.pose[f][ticks]))
        assert err <= tol, f"{robot}: pose.{f} differs from simulate by {err:g}"
    applied = log.msgs(f"{base}/applied")
    assert all(isinstance(a, Applied) for a in applied)
    assert [a.pose_seq for a in applied] == ticks, "exactly one Applied per tick with a pose"
    assert [a.controller for a in applied] == [res.source[k] for k in ticks]
    assert [a.selected for a in applied] == [res.selected[k] for k in ticks]
    assert np.max(np.abs(np.array([a.v for a in applied]) - res.applied["v"][ticks])) <= tol
    assert np.max(np.abs(np.array([a.w for a in applied]) - res.applied["w"][ticks])) <= tol
    for flag in ("sat_v", "sat_w", "sat_dv", "sat_dw"):
        assert [bool(getattr(a, flag)) for a in applied] == res.applied[flag][ticks].tolist()
    # the acceleration flags are on the wire only when the robot has acceleration limits
    assert all((a.sat_dv is None) == (res.accel is None) for a in applied)
    return got


# ---------------------------------------------------------------------------------------------
# two "hosts" on one machine (tests/netlab.py, shared with the benchmarks)
# ---------------------------------------------------------------------------------------------


def _helper(name: str, file: str) -> Any:
    """A helper module of tests/ (they are scripts too, run in a namespace), loaded by path."""
    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name(file))
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # its dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


netlab = _helper("zentrack_netlab", "netlab.py")
#: the Foxglove WebSocket client of the live-view tests (imports websockets only when used)
foxglove = _helper("zentrack_foxglove_client", "foxglove_client.py")


@contextlib.contextmanager
def two_hosts(tag: str = "") -> Iterator[Any]:
    """:func:`netlab.two_hosts`, skipping the test with the reason where it cannot run."""
    why = netlab.why_not()
    if why is not None:
        pytest.skip(why)
    with netlab.two_hosts(tag) as hosts:
        yield hosts


@pytest.fixture
def rt() -> Any:
    """The helpers above as one namespace (test modules cannot import conftest in
    ``--import-mode=importlib``)."""
    from types import SimpleNamespace

    return SimpleNamespace(
        free_port=free_port,
        zentrack_argv=zentrack_argv,
        pids_with=pids_with,
        write_scenario=write_scenario,
        read_log=read_log,
        client_session=client_session,
        Recorder=Recorder,
        Canary=Canary,
        DEPLOY=DEPLOY,
        REPO=REPO,
        check_robot=check_robot,
        two_hosts=two_hosts,
        netlab=netlab,
        foxglove=foxglove,
    )


@pytest.fixture(scope="session")
def package_tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The package as one ``zentrack/`` tree: every folder of pyproject's
    ``[tool.setuptools.package-dir]`` copied where its package name says.  mypy and
    import-linter (grimp) walk one folder per top-level package, so they cannot follow the
    mapping the editable install uses (tests/test_types.py, tests/test_layers.py)."""
    import shutil
    import tomllib

    root = Path(__file__).resolve().parents[1]
    dest = tmp_path_factory.mktemp("package")
    with open(root / "pyproject.toml", "rb") as f:
        dirs = tomllib.load(f)["tool"]["setuptools"]["package-dir"]
    skip = shutil.ignore_patterns("__pycache__", ".mypy_cache", "*.toml", "*.json", "*.xml")
    for name, folder in sorted(dirs.items(), key=lambda kv: kv[0].count(".")):
        shutil.copytree(root / folder, dest.joinpath(*name.split(".")), dirs_exist_ok=True, ignore=skip)
    return dest
