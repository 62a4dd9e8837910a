"""The small shell every zentrack process shares: flags, the Zenoh session, liveliness, logging,
signals, a drift-free ticker, counted publishers and rate-limited rejection counting.

Every component is a ``main(argv)`` that parses :func:`add_common_args` flags, opens one
session with :func:`open_session` (a context manager that always closes it: zenoh-python can
hang at exit with a session left open), declares its liveliness token *after* its subscribers
(so "alive" means "ready"), and runs until its work is done or :class:`StopSignal` fires.

At exit every component prints one line ``ZENTRACK_SUMMARY {json}`` on stdout with what it
published, received and rejected; the launcher and the tests read it.
"""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import functools
import json
import logging
import math
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
import zenoh

from zentrack.messages.wire import DEFAULT_PREFIX, NAME_RE, Message, WireError, decode, encode
from zentrack.options import add_connect

SUMMARY_TAG = "ZENTRACK_SUMMARY"
TIMING_MODES = ("lockstep", "realtime")
LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")
LOG_LEVEL = "INFO"
#: how every session retries a link it lost (a client its router, a router another host's):
#: at once, then after 0.05 s, 0.1 s, then every 0.2 s (Zenoh's default: 1 s doubling to 4 s,
#: so a client found a restarted router 0.85–0.95 s after it listened again).  A router back
#: L s after the link was lost is found ≤ min(L + 0.05, 0.2) s after it listens
#: (docs/reliability.md "Router restart").  A component's first connection is not retried.
CONNECT_RETRY = {"period_init_ms": 50, "period_max_ms": 200, "period_increase_factor": 2}
#: bound on a process's wait for its peer links (:func:`await_peers`, s)
PEER_LINK_BOUND = 5.0
#: the batch size (bytes) of a peer-link mesh member's links, where Zenoh's default is 65,535:
#: every link holds its batches, and a logger linked to the ten processes of paper_circle
#: reached 52–57 MB peak RSS with the default, 43–45 MB with this (lockstep speed the same:
#: one robot 162/173/162× default vs 191/164/200×, alternated); a message larger than a
#: batch is fragmented by Zenoh, as any is past 65,535
MESH_BATCH_SIZE = 16384
#: Zenoh's runtime threads in the processes of a run on peer links (``ZENOH_RUNTIME``, RON;
#: zenoh-runtime's ``handover``): the receive and transmit tasks run on the one ``net``
#: worker instead of two ``rx`` and one ``tx`` threads of their own, so a message in or out
#: wakes one Zenoh thread, not two or three.  One robot in lockstep, alternated: 252.5× median
#: of 6 against 225.5× with Zenoh's threads, and 255 against 200 in 5 more (docs/performance.md
#: "Zenoh's threads").  Given to a run's children on peer links only (the planner): not to the
#: router, whose receive task forwards to other links and, blocked on a full one, would hold
#: up the transmit task that empties it.
MESH_RUNTIME = "(rx: (handover: net), tx: (handover: net))"
log = logging.getLogger("zentrack")


# ---------------------------------------------------------------------------------------------
# flags
# ---------------------------------------------------------------------------------------------


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago on ``host`` (the OS's pick: parallel runs do not
    collide)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        port: int = s.getsockname()[1]
        return port


def add_common_args(
    ap: argparse.ArgumentParser,
    robot: bool = True,
    several: bool = False,
    *,
    prefix: bool = True,
    name: bool = True,
    timing: bool = True,
) -> None:
    """The flags every component takes (robot name, prefix, Zenoh transport, timing, logging).
    ``several``: ``--robot`` may name several robots (``r1,r2``), one process serving them all.
    ``prefix``/``name``/``timing`` False: the command has no use for that flag, so it does not
    take it (the live tools: components/liverun.add_live_args; the router)."""
    if robot:
        ap.add_argument(
            "--robot",
            default="robot",
            help="robot name ([A-Za-z0-9_-]+)"
            + (", or several: r1,r2 (each served)" if several else ""),
        )
    if prefix:
        ap.add_argument("--prefix", default=DEFAULT_PREFIX, help="key-expression prefix")
    if name:
        ap.add_argument("--name", default=None, help="this component's name (liveliness, logs)")
    z = ap.add_argument_group("zenoh transport")
    z.add_argument(
        "--mode",
        choices=("client", "peer", "router"),
        default=None,
        help="Zenoh session mode (default: client if --connect is given, else the "
        "--zenoh-config file's mode, else peer)",
    )
    add_connect(z)
    z.add_argument(
        "--listen",
        "-l",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on (repeatable)",
    )
    z.add_argument(
        "--zenoh-config",
        "-c",
        default=None,
        metavar="FILE",
        help="a Zenoh JSON5 config file (the flags above override it)",
    )
    z.add_argument(
        "--scouting",
        action="store_true",
        help="multicast scouting (off by default: explicit endpoints)",
    )
    if timing:
        ap.add_argument(
            "--timing",
            choices=TIMING_MODES,
            default="realtime",
            metavar="MODE",
            help="lockstep (the robot is the clock) or realtime (10 Hz)",
        )
    ap.add_argument(
        "--log-level",
        default=LOG_LEVEL,
        choices=LOG_LEVELS,
        metavar="LEVEL",
        help=f"{', '.join(LOG_LEVELS)} (default %(default)s)",
    )


class SessionConfig(
    msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True, omit_defaults=True
):
    """A process's Zenoh session and key prefix, resolved once in ``main`` from the flags of
    :func:`add_common_args` (:func:`session_config`); what :func:`zenoh_config` and
    :func:`~zentrack.components.node.serve_nodes` take (no Namespace below ``main``).  A
    launched child gets it inside its process config (one JSON argument)."""

    prefix: Annotated[str, msgspec.Meta(description="key-expression prefix (--prefix)")] = (
        DEFAULT_PREFIX
    )
    mode: Annotated[
        Literal["client", "peer", "router"] | None,
        msgspec.Meta(
            description="Zenoh mode: client, peer or router (None: client with connect, else "
            "the zenoh_config file's mode, else peer)"
        ),
    ] = None
    connect: Annotated[
        tuple[str, ...], msgspec.Meta(description="Zenoh endpoints to connect to (--connect)")
    ] = ()
    listen: Annotated[
        tuple[str, ...], msgspec.Meta(description="Zenoh endpoints to listen on (--listen)")
    ] = ()
    peers: Annotated[
        tuple[str, ...] | None,
        msgspec.Meta(
            description="peer links (zentrack launch --links peer): the endpoints of the run's "
            "processes this peer links to directly besides connect (it is ready once linked "
            "to each; none: the first of the mesh); None: not in a mesh"
        ),
    ] = None
    zenoh_config: Annotated[
        str | None,
        msgspec.Meta(description="a Zenoh JSON5 configuration file; the fields above override it"),
    ] = None
    runtime: Annotated[
        str | None,
        msgspec.Meta(
            description="Zenoh's runtime threads (ZENOH_RUNTIME, RON) unless the environment "
            "sets them; None: Zenoh's default"
        ),
    ] = None
    scouting: Annotated[
        bool, msgspec.Meta(description="multicast scouting (off: explicit endpoints)")
    ] = False
    log_level: Annotated[
        str, msgspec.Meta(description="logging level: DEBUG, INFO, WARNING or ERROR")
    ] = LOG_LEVEL


def session_config(args: argparse.Namespace) -> SessionConfig:
    """The :class:`SessionConfig` of a command's :func:`add_common_args` flags (a command
    without ``--prefix`` gets the default prefix)."""
    return SessionConfig(
        prefix=getattr(args, "prefix", DEFAULT_PREFIX),
        mode=args.mode,
        connect=tuple(args.connect),
        listen=tuple(args.listen),
        zenoh_config=args.zenoh_config,
        scouting=bool(args.scouting),
        log_level=getattr(args, "log_level", LOG_LEVEL),
    )


def zenoh_config(src: SessionConfig | argparse.Namespace) -> zenoh.Config:
    """A Zenoh config from ``--zenoh-config`` plus the transport flags (a
    :class:`SessionConfig`, or the flags themselves), with :data:`CONNECT_RETRY` unless the
    file sets ``connect/retry``."""
    args = src if isinstance(src, SessionConfig) else session_config(src)
    if args.zenoh_config:
        path = Path(args.zenoh_config)
        if not path.is_file():
            print(f"--zenoh-config: no such file {path}", file=sys.stderr)
            raise SystemExit(2)
        try:
            conf = zenoh.Config.from_file(str(path))
        except Exception as e:  # zenoh's parse error names the position, not the flag
            print(f"--zenoh-config {path}: not a valid Zenoh config: {e}", file=sys.stderr)
            raise SystemExit(2) from None
    else:
        conf = zenoh.Config()
    # a mode set in the file wins over the peer default (a secure client config must stay a
    # client: a peer would accept direct, unauthenticated links past the router's ACL)
    file_mode = json.loads(conf.get_json("mode")) if args.zenoh_config else None
    mode = args.mode or ("client" if args.connect else file_mode or "peer")
    conf.insert_json5("mode", json.dumps(mode))
    for flag, endpoints in (
        ("connect", (*args.connect, *(args.peers or ()))),
        ("listen", args.listen),
    ):
        if endpoints:
            _insert_endpoints(conf, flag, list(endpoints))
    if not args.scouting:
        conf.insert_json5("scouting/multicast/enabled", "false")
    if args.peers is not None:
        # the mesh is explicit: no peer learnt by gossip (a fleet would link every process to
        # every other), and no wait at open for scouting (Zenoh's 0.5 s): the links are
        # waited for by await_peers
        conf.insert_json5("scouting/gossip/enabled", "false")
        conf.insert_json5("scouting/delay", "0")
        conf.insert_json5("transport/link/tx/batch_size", str(MESH_BATCH_SIZE))
    if json.loads(conf.get_json("connect/retry")) is None:
        conf.insert_json5("connect/retry", json.dumps(CONNECT_RETRY))
    if args.runtime and not os.environ.get("ZENOH_RUNTIME"):
        # read by Zenoh once, when the process's first session opens (after this)
        os.environ["ZENOH_RUNTIME"] = args.runtime
    return conf


def _insert_endpoints(conf: zenoh.Config, flag: str, endpoints: list[str]) -> None:
    """``--connect``/``--listen`` into the config; one that is no Zenoh endpoint (no protocol:
    ``127.0.0.1:7447``) is the flag's one-line error, exit 2."""
    for ep in endpoints:
        proto, _, addr = ep.partition("/")
        if not proto or not addr:
            print(
                f"--{flag} {ep}: not a Zenoh endpoint: <protocol>/<address>, e.g. "
                f"tcp/{ep if ep and '/' not in ep else '127.0.0.1:7447'}",
                file=sys.stderr,
            )
            raise SystemExit(2)
    try:
        conf.insert_json5(f"{flag}/endpoints", json.dumps(endpoints))
    except zenoh.ZError as e:  # zenoh's own check (and the Rust source position after " at /")
        why = str(e).split(" at /")[0]
        print(f"--{flag} {' '.join(endpoints)}: not a Zenoh endpoint: {why}", file=sys.stderr)
        raise SystemExit(2) from None


def robots_label(robots: Iterable[str]) -> str:
    """The name of what serves ``robots`` in labels and log lines: the robot, or ``first+N``
    for a process serving N+1 robots (``r0+99``: not a 100-name list on every line)."""
    names = list(robots)
    return names[0] if len(names) == 1 else f"{names[0]}+{len(names) - 1}"


def setup_logging(level: str, name: str) -> logging.Logger:
    logging.basicConfig(
        level=getattr(logging, level),
        format=f"%(asctime)s %(levelname)s {name}: %(message)s",
        stream=sys.stderr,
    )
    return logging.getLogger(f"zentrack.{name}")


@contextlib.contextmanager
def open_session(conf: zenoh.Config) -> Iterator[zenoh.Session]:
    """Open a Zenoh session and always close it.  A session that cannot connect (no router
    there, or refused: wrong credentials in a secure run) exits 1 with a message."""
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as e:
        print(f"cannot open the Zenoh session: {e}".split(" at /")[0], file=sys.stderr)
        raise SystemExit(1) from None
    try:
        yield session
    finally:
        with contextlib.suppress(Exception):
            session.close()


def await_peers(session: zenoh.Session, n: int, bound: float = PEER_LINK_BOUND) -> bool:
    """Wait (bounded) until ``session`` has a direct link to ``n`` peers: a process with peer
    links (:attr:`SessionConfig.peers`) is ready once its samples take them, not the router
    (which brokers between peers that are not linked, so a link still missing at ``bound``
    costs a hop, not a sample).  Zenoh has no link event: the peer list is polled, every
    millisecond (links to listening peers come up in ~2 ms).  Returns whether all came up."""
    deadline = time.monotonic() + bound
    while len(list(session.info.peers_zid())) < n:
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.001)
    return True


# ---------------------------------------------------------------------------------------------
# signals and time
# ---------------------------------------------------------------------------------------------


class StopSignal:
    """SIGINT/SIGTERM → a threading.Event that loops wait on (no busy loops, no sleeps).

    Shutdown cannot hang silently: the first signal sets the event and arms faulthandler's
    watchdog; if the process is still alive ``grace`` seconds later (a close that never
    returns, a callback thread that never ends, a GIL held by a blocked thread), every
    thread's Python stack is written to stderr (so the launcher's log shows where it hung) and
    the process exits with status 1; a second signal while stopping does the same at once,
    with status 70 + the first signal — the launcher reports a failed stop instead of having
    to SIGKILL a process that ignores SIGTERM.  ``grace=None``: neither (the logger,
    whose shutdown is bounded by its own drain and must finish its file).

    The watchdog does not depend on the main thread: a signal the kernel delivers to another
    thread (Zenoh's, a callback thread) runs the Python handler only once the main thread is
    back in the interpreter — never, if it is blocked waiting for that thread at exit.  So the
    watchdog thread reads the signal numbers CPython's C-level handler writes to a wakeup fd
    (``signal.set_wakeup_fd``), which happens at once, whichever thread took the signal.

    Only that thread sets the event.  The Python-level handler runs in the main thread between
    two bytecodes — possibly inside ``Event.wait``, holding the event's (non-reentrant) lock
    while it re-acquires it after a slice — so an ``Event.set`` there can deadlock the process
    on its own lock (seen in CI: a router that never stopped, SIGKILLed by the launcher).  The
    handler only records the signal number.
    """

    #: exit status of a stuck shutdown: EXIT_STUCK + the signal number
    EXIT_STUCK = 70
    _STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
    #: dump every thread's stack to stderr and go on (see __init__)
    DUMP_SIGNAL = signal.SIGUSR1

    def __init__(self, grace: float | None = 4.0) -> None:
        self.event = threading.Event()
        self.signum: int | None = None
        self.grace = grace
        for sig in self._STOP_SIGNALS:
            signal.signal(sig, self._handler)
        # SIGUSR1 dumps every thread's stack from C (faulthandler), without the GIL: the one
        # way to see where a process is stuck when a native call holds the GIL, so neither
        # the handler above nor the watchdog below can run.  The launcher sends it before
        # SIGKILL; a user can send it any time (``kill -USR1 PID``); the process goes on.
        # (the process's own fd 2, which the launcher reads, even when sys.stderr is replaced)
        with contextlib.suppress(AttributeError, ValueError, OSError):
            faulthandler.register(
                self.DUMP_SIGNAL, file=sys.__stderr__ or sys.stderr, all_threads=True
            )
        r, w = os.pipe()
        os.set_blocking(w, False)
        signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        threading.Thread(
            target=self._watch, args=(r,), name="zentrack-stop-watchdog", daemon=True
        ).start()

    def _handler(self, signum: int, frame: Any) -> None:
        # no lock here (see the class's docstring): the watchdog thread sets the event
        if self.signum is None:
            self.signum = signum

    def _watch(self, fd: int) -> None:
        first: int | None = None
        while True:
            for signum in os.read(fd, 64):
                if signum not in self._STOP_SIGNALS:
                    continue
                if first is not None and self.grace is not None:
                    self._abort(f"signal {signum} while stopping", first)
                if self.signum is None:  # the main thread may not run the handler soon
                    self.signum = signum
                if first is None and self.grace is not None:
                    # faulthandler's own C thread: it dumps every stack and exits (status 1)
                    # even when no Python thread can run any more (a GIL held by a blocked
                    # thread); armed first, so nothing below can keep it from firing
                    os.write(2, f"zentrack: stopping on signal {signum}\n".encode())
                    faulthandler.dump_traceback_later(self.grace, exit=True)
                first = signum if first is None else first
                self.event.set()

    def _abort(self, why: str, signum: int | None) -> None:
        os.write(2, f"zentrack: shutdown stuck ({why}); thread stacks:\n".encode())
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        os._exit(self.EXIT_STUCK + (signum or 0))

    def is_set(self) -> bool:
        return self.event.is_set()

    def set(self) -> None:
        self.event.set()

    #: CPython runs signal handlers in the main thread only; when the kernel delivers the
    #: signal to another thread (Zenoh's), an untimed wait in the main thread is never woken.
    #: So wait in bounded slices: the interpreter runs a pending handler between two slices.
    SLICE = 0.2

    def wait(self, timeout: float | None = None) -> bool:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = self.SLICE if deadline is None else min(self.SLICE, deadline - time.monotonic())
            if left <= 0:
                return self.event.is_set()
            if self.event.wait(left):
                return True


class Ticker:
    """Drift-free periodic schedule on the monotonic clock: tick k is due at start + k·period.

    ``wait_next()`` blocks until the next tick is due (or the stop event fires) and returns its
    index; a tick that is already late by more than a whole period counts as a missed deadline
    and is skipped, so the schedule never drifts.
    """

    def __init__(self, period: float, stop: threading.Event, start: float | None = None) -> None:
        self.period = period
        self.stop = stop
        self.start = time.monotonic() if start is None else start
        self.k = -1
        self.missed = 0
        self.lateness: list[float] = []

    def due(self, k: int) -> float:
        return self.start + k * self.period

    def wait_next(self) -> int | None:
        k = self.k + 1
        now = time.monotonic()
        behind = math.floor((now - self.due(k)) / self.period)
        if behind >= 1:
            self.missed += behind
            k += behind
        delay = self.due(k) - time.monotonic()
        if delay > 0 and self.stop.wait(delay):
            return None
        if self.stop.is_set():
            return None
        self.lateness.append(time.monotonic() - self.due(k))
        self.k = k
        return k


# ---------------------------------------------------------------------------------------------
# publishing and counting
# ---------------------------------------------------------------------------------------------


class SeqPublisher:
    """A declared Zenoh publisher with its own ``seq`` counter (the wire's per-publisher seq)."""

    def __init__(self, session: zenoh.Session, key: str, block: bool = True) -> None:
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self.key = key
        self._pub = session.declare_publisher(key, congestion_control=cc)
        self.seq = 0  # seq of the next message
        self.count = 0

    def next_seq(self) -> int:
        return self.seq

    def put(self, msg: Message) -> None:
        self._pub.put(encode(msg))
        self.seq = msg.seq + 1
        self.count += 1

    def undeclare(self) -> None:
        with contextlib.suppress(Exception):
            self._pub.undeclare()


@dataclass
class Rejections:
    """Counts dropped (malformed) samples per key and logs them, rate-limited."""

    logger: logging.Logger
    min_interval: float = 1.0
    counts: dict[str, int] = field(default_factory=dict)
    _last_log: float = -math.inf
    _suppressed: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def reject(self, key: str, err: Exception | str) -> None:
        with self._lock:
            self.counts[key] = self.counts.get(key, 0) + 1
            now = time.monotonic()
            if now - self._last_log >= self.min_interval:
                extra = f" (+{self._suppressed} more since last report)" if self._suppressed else ""
                self.logger.warning("dropped sample on %s: %s%s", key, err, extra)
                self._last_log = now
                self._suppressed = 0
            else:
                self._suppressed += 1

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def payload_bytes(sample: zenoh.Sample) -> bytes:
    return sample.payload.to_bytes()


@functools.lru_cache(maxsize=1024)
def is_data_key(key: str) -> bool:
    """Every chunk of a v1 data key (prefix, robot, topic, controller) is [A-Za-z0-9_-]+: a put
    on a wildcard (which reaches every matching subscriber) or on a bad name is no data key.
    (Cached: a process sees a handful of keys, each on every sample.)"""
    return all(NAME_RE.match(c) for c in key.split("/"))


def decode_or_reject(cls: type, sample: zenoh.Sample, rejections: Rejections) -> Any | None:
    """Decode a sample strictly; on failure count it and return None (never raise)."""
    key = str(sample.key_expr)
    if not is_data_key(key):
        rejections.reject(key, "not a data key (wildcard or invalid name)")
        return None
    try:
        return decode(cls, payload_bytes(sample))
    except WireError as e:
        rejections.reject(key, e)
    except Exception as e:  # anything else is still a bad sample, never a crash
        rejections.reject(key, f"{type(e).__name__}: {e}")
    return None


_SUMMARY_LOCK = threading.Lock()


def print_summary(component: str, name: str, **data: Any) -> None:
    """The one machine-readable line a component prints at exit (one per robot it served;
    whole lines even when several robots' threads finish at once)."""
    line = f"{SUMMARY_TAG} " + json.dumps({"component": component, "name": name, **data})
    with _SUMMARY_LOCK:
        sys.stdout.write(line + "\n")
        sys.stdout.flush()


def parse_summaries(text: str) -> list[dict[str, Any]]:
    out = []
    for line in text.splitlines():
        if SUMMARY_TAG in line:
            with contextlib.suppress(ValueError):
                out.append(json.loads(line.split(SUMMARY_TAG, 1)[1]))
    return out
