"""``zentrack logger --out RUN.mcap``: record every sample under ``<prefix>/**`` into MCAP.

Receive path and disk are decoupled: a drain thread takes the samples from the subscriber's
Zenoh FIFO channel in batches, stamps each with the wall clock and appends ``(receive_ns, key,
payload)`` to a bounded buffer; a writer thread takes what has accumulated in batches and
writes it into :class:`McapLog`.  A full buffer never
blocks the receive path: the sample is dropped, counted per key and logged (rate-limited) —
never silent.

Liveliness: the token ``run_alive(prefix, "logger", name)`` is declared only after the data
subscriber, so "alive" means "recording".  On SIGINT/SIGTERM the logger *drains*: it waits until
every other component's liveliness token (``<prefix>/*/alive/**`` and run-level
``<prefix>/@run/alive/**``, except the kinds in ``--drain-ignore``) is gone, bounded by
``--drain-timeout``.  Zenoh delivers a session's samples before its token's deletion on the
same link, so by then everything they published has arrived.  A second signal cuts the drain
short.  The MCAP file is finished in ``finally``; then one ``ZENTRACK_SUMMARY`` line.

The file layout is described in ``docs/logging.md``; :class:`McapLog` (messages/logfile.py) is
the one writer of it (tests and benchmarks build logs of in-process runs through it).
``--split-size MB`` / ``--split-duration S``: a long session goes on in the next file
(``run.p001.mcap``, …) at a chunk boundary, each file complete (``Split``, docs/logging.md
"Long sessions"); ``zentrack analyze`` reads them as one run.

The flags (and ``--scenario``) are resolved once, in ``main``, into a :class:`LoggerConfig`;
``run(config)`` is the process.  A launched one gets that config as its one argument,
``--config-json JSON`` (components/kinds.py).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import math
import threading
import time
from typing import Annotated, Any

import msgspec

from zentrack.components.common import (
    Rejections,
    SessionConfig,
    StopSignal,
    add_common_args,
    print_summary,
    session_config,
    setup_logging,
)
from zentrack.components.kinds import (
    ComponentKind,
    add_config_json,
    config_or_args,
    default_of,
)
from zentrack.components.node import Node, serve_nodes
from zentrack.messages.logfile import McapLog, Split, run_metadata
from zentrack.messages.wire import (
    EVENT_DONE,
    RUN_CHUNK,
    TOPIC_ALIVE,
    TOPIC_EVENT,
    Event,
    Keys,
    WireError,
    alive_all,
    all_keys,
    check_prefix,
    decode,
    logger_sync,
    run_alive,
    run_record,
)
from zentrack.options import Parser, fail

# ---------------------------------------------------------------------------------------------
# the process
# ---------------------------------------------------------------------------------------------


#: once woken by a sample after the buffer ran empty, the writer lets this long (s) pass before
#: it takes the buffer: without it, under a steady load it would wake for nearly every sample,
#: and each wake-up hands the GIL back and forth between the receive and the writer thread
#: (a futex round, several µs of both threads' time, per sample)
BATCH_WAIT = 0.001
#: the writer writes at most this many samples before it lets go of the GIL: Zenoh holds the
#: samples the receive thread has not taken yet in its receive buffers (each pins a buffer
#: far larger than itself), so a writer that kept the GIL for a long batch would grow the
#: process' memory by several MB under a burst
BATCH_MAX = 256
#: with more samples than this waiting, the drain thread lets go of the GIL once per batch
#: it hands over: the writer, waiting for it, gets the next slice (up to BATCH_MAX samples).
#: Two busy Python threads otherwise share the GIL unevenly — the cheap receive path outruns
#: the writer until the buffer is full and samples are dropped, where the writer could have
#: kept up.  A writer stuck on the disk holds no GIL, so the yield returns at once: it never
#: blocks the receive path, and a full buffer still drops and counts.
YIELD_AT = 1024
#: the Zenoh FIFO channel between Zenoh's receive thread and the drain thread (samples).  The
#: drain thread waits for nothing but the GIL (never for the writer or the disk), so the FIFO
#: only has to cover a GIL slice of the writer (BATCH_MAX writes, well under 1 ms) and the
#: batch wait (~100 samples at 100 k msg/s).  Not more: a sample waiting in it pins Zenoh's
#: receive buffer (~10 kB each, measured: 16,384 let the logger reach 163 MB at 60 k msg/s on
#: a loaded machine, 1,024 stays at the callback path's ~47 MB).  When it is full Zenoh waits
#: for the drain thread (BLOCK back-pressure, no loss); a full *queue* still drops and counts.
FIFO_CAPACITY = 1024
#: a drain that found this many samples waiting means samples queue up: the drain thread then
#: lets BATCH_WAIT pass before the next one, so each takes a batch (one GIL round, one lock,
#: one hand-over for ~100 samples at 100 k msg/s, where a callback per sample costs a GIL
#: round each: ~35 % of a bare subscriber's CPU).  Below it (every run at 10 Hz, lockstep
#: bursts) every sample is stamped as it arrives.
DRAIN_BATCH_MIN = 32
#: at stop, longest wait (s) for the drain thread to hand over the FIFO's last samples
DRAIN_JOIN_S = 5.0


class _Hurry(Exception):
    """A second signal during the drain."""


class Recorder:
    """Receive path + writer thread around one :class:`McapLog`.

    The receive path does the least it can per sample: read the clock, the key and the
    payload bytes, and append ``(receive_ns, key, payload)`` to a deque under one uncontended
    lock (or, when ``queue_size`` samples are waiting, drop and count it).  In the process it
    is a *drain thread* (:meth:`drain_from`): it takes the samples from a Zenoh FIFO channel
    in batches and hands each batch over under one lock acquisition (:meth:`take`);
    :meth:`on_sample` is the same for one sample.  The writer thread takes what has
    accumulated in one go and writes it — no per-sample hand-off between the threads (a
    ``queue.Queue`` costs a Condition round per put and per get); it is woken through an
    Event only when the buffer goes from empty to non-empty."""

    def __init__(self, log: McapLog, queue_size: int, write_delay: float, logger: Any) -> None:
        self.log = log
        self.buf: collections.deque[tuple[int, str, bytes]] = collections.deque()
        self.queue_size = queue_size
        self.write_delay = write_delay
        self.logger = logger
        self.drops = Rejections(logger)
        self.received = 0
        self.high_water = 0
        self.accepting = True
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self.error: BaseException | None = None
        #: called with (robot, payload) for samples on <prefix>/<robot>/event
        self.on_event: Any = None
        self._event_suffix = "/" + TOPIC_EVENT
        self._full_reason = f"logger queue full (--queue-size {queue_size})"
        self._drain: threading.Thread | None = None
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    def on_sample(self, sample: Any) -> None:
        """One sample, as the drain thread takes each (tests, and any callback subscriber)."""
        self.take([(time.time_ns(), str(sample.key_expr), sample.payload.to_bytes())])

    def drain_from(self, handler: Any) -> None:
        """Start the drain thread on a Zenoh FIFO channel (``Subscriber.handler``); it ends
        when the subscriber is undeclared and the channel is empty."""
        self._drain = threading.Thread(
            target=self._drain_loop, args=(handler,), name="zenoh-drain", daemon=True
        )
        self._drain.start()

    def _drain_loop(self, handler: Any) -> None:
        recv, try_recv, clock, take = handler.recv, handler.try_recv, time.time_ns, self.take
        while True:
            try:
                s = recv()  # the GIL is free while it waits
            except Exception:  # ZError: undeclared and empty
                return
            items = [(clock(), str(s.key_expr), s.payload.to_bytes())]
            closed = False
            while len(items) < BATCH_MAX:
                try:
                    s = try_recv()
                except Exception:
                    closed = True
                    break
                if s is None:
                    break
                items.append((clock(), str(s.key_expr), s.payload.to_bytes()))
            take(items)
            if closed:
                return
            if len(items) >= DRAIN_BATCH_MIN:
                time.sleep(BATCH_WAIT)  # samples queue up: let the next batch build (see there)

    # the drain thread: never blocks on the disk (only, at shutdown, on stop()'s lock)
    def take(self, items: list[tuple[int, str, bytes]]) -> None:
        """Queue ``(receive_ns, key, payload)`` samples in order; past ``queue_size`` waiting
        (or after :meth:`stop`, or once the writer failed) each is dropped and counted under
        its key."""
        buf = self.buf
        k = len(items)
        with self._lock:  # accepting + append are atomic w.r.t. stop(): nothing slips past it
            self.received += k
            if not self.accepting:  # after the drain: not in the file, so counted
                for it in items:
                    self.drops.reject(it[1], "arrived after the logger stopped recording")
                return
            if self.error is not None:
                for it in items:
                    self.drops.reject(it[1], f"writer failed: {self.error}")
            else:
                room = max(self.queue_size - len(buf), 0)
                taken = items if room >= k else items[:room]
                for it in items[room:]:
                    self.drops.reject(it[1], self._full_reason)
                if taken:
                    buf.extend(taken)
                    if len(buf) <= len(taken):  # it was empty (or the writer is emptying it)
                        self._wake.set()
        if len(buf) > YIELD_AT:
            time.sleep(0)  # behind: hand the GIL to the writer (see YIELD_AT)
        # a done marker counts only once the sample itself is queued (or counted as dropped)
        on_event, suffix = self.on_event, self._event_suffix
        if on_event is not None:
            for _, key, payload in items:
                if key.endswith(suffix):
                    on_event(key[len(self.log.prefix) + 1 : -len(suffix)], payload)

    def _run(self) -> None:
        log, buf, wake = self.log, self.buf, self._wake
        write, popleft, delay = log.write, buf.popleft, self.write_delay
        idle_wait = log.flush_interval or 1.0
        item: tuple[int, str, bytes] | None = None
        try:
            while True:
                n = len(buf)
                if n == 0:
                    log.maybe_flush()
                    wake.clear()
                    stopping = not self.accepting  # read first: after stop() nothing comes
                    if not buf:  # re-checked after clear(): an append after it sets again
                        if stopping:
                            return
                        if wake.wait(idle_wait) and BATCH_WAIT > 0:
                            time.sleep(BATCH_WAIT)  # let a batch build up (see BATCH_WAIT)
                    continue
                if n > self.high_water:
                    self.high_water = n
                for _ in range(min(n, BATCH_MAX)):
                    item = popleft()
                    write(*item)
                    if delay > 0:
                        time.sleep(delay)
                item = None
                log.maybe_flush()
                if n > BATCH_MAX:
                    time.sleep(0)  # let the receive thread take what Zenoh holds (see BATCH_MAX)
        except BaseException as e:  # disk full, ...: keep counting what is lost
            self.logger.error("MCAP writer failed: %s: %s", type(e).__name__, e)
            with self._lock:  # from now on take() counts drops; count what is queued too
                self.error = e
                if item is not None:  # the message being written when it failed
                    self.drops.reject(item[1], f"writer failed: {e}")
                while buf:
                    self.drops.reject(buf.popleft()[1], f"writer failed: {e}")

    def stop_drain(self) -> None:
        """Wait until the drain thread (if any) has handed over what its FIFO still held: it
        ends once the subscriber is undeclared or the session closed."""
        if self._drain is not None:
            self._drain.join(DRAIN_JOIN_S)
            if self._drain.is_alive():  # pragma: no cover - the subscriber was never undeclared
                self.logger.warning("the drain thread did not end in %.0f s", DRAIN_JOIN_S)

    def stop(self) -> None:
        """Stop accepting samples, write what is buffered, end the thread; first the drain
        thread hands over what its FIFO still holds (:meth:`stop_drain`: :meth:`Node.close`
        undeclares the subscriber before the last words)."""
        self.stop_drain()
        with self._lock:  # after this no sample is appended
            self.accepting = False
        self._wake.set()
        self._thread.join()


class AliveWatch:
    """Liveliness tokens under some key expressions, and the components' ``done`` markers.

    The drain is over for a token once it is gone *and* its component's ``done`` Event (the
    last data message it publishes) has arrived — or, for a component that never says done
    (a crash, an old build), ``grace`` seconds after it went.  Liveliness declarations travel
    at Zenoh's control priority and can overtake data still queued in a router, so the token's
    deletion alone does not prove that its data arrived; the data-priority marker does."""

    def __init__(self, own: str, prefix: str) -> None:
        self.own = own
        self.prefix = prefix
        self.present: set[str] = set()
        self.seen: set[str] = set()
        self.gone_at: dict[str, float] = {}
        self.done: set[str] = set()
        self.cond = threading.Condition()

    def on_sample(self, sample: Any) -> None:
        import zenoh

        key = str(sample.key_expr)
        with self.cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self.present.add(key)
                self.seen.add(key)
                self.gone_at.pop(key, None)
                self.done.discard(key)
            else:
                self.present.discard(key)
                self.gone_at[key] = time.monotonic()
            self.cond.notify_all()

    def query(self, liveliness: Any, key_exprs: list[str], timeout: float) -> None:
        """Ask the network (the router) which tokens exist now: a token whose declaration is
        still on its way to us is known there already, so the drain waits for it too."""
        asked = time.monotonic()
        found: list[str] = []
        for kx in key_exprs:
            try:
                for reply in liveliness.get(kx, timeout=timeout):
                    ok = getattr(reply, "ok", None)
                    if ok is not None:
                        found.append(str(ok.key_expr))
            except Exception:  # pragma: no cover - a failed query only weakens the drain
                continue
        with self.cond:
            for key in found:
                if key in self.present or self.gone_at.get(key, -math.inf) >= asked:
                    continue  # known, or its deletion overtook the reply
                if key not in self.seen or key in self.gone_at:
                    self.present.add(key)
                    self.seen.add(key)
                    self.gone_at.pop(key, None)
            self.cond.notify_all()

    def on_event(self, robot: str, payload: bytes) -> None:
        """An Event sample on ``<prefix>/<robot>/event``: note ``done`` markers."""
        try:
            ev = decode(Event, payload)
            if ev.kind != EVENT_DONE:
                return
            component, name = ev.source.split("/", 1)
            token = Keys(robot, self.prefix).alive(component, name)
        except (WireError, ValueError):
            return
        with self.cond:
            self.done.add(token)
            self.cond.notify_all()

    def pending(self, ignore: tuple[str, ...], since: float, grace: float) -> dict[str, float]:
        """Tokens the drain still waits for -> when the wait for them ends (inf: until gone)."""
        out: dict[str, float] = {}
        for k in self.seen:
            if k == self.own or _component_of(k) in ignore:
                continue
            if k in self.present:
                out[k] = math.inf
            elif k not in self.done:
                until = max(self.gone_at.get(k, since), since) + grace
                if until > time.monotonic():
                    out[k] = until
        return out

    def wait_drained(self, timeout: float, grace: float, ignore: tuple[str, ...]) -> None:
        """Wait until :meth:`pending` is empty, or ``timeout``."""
        t0 = time.monotonic()
        deadline = t0 + timeout
        with self.cond:
            while True:
                pend = self.pending(ignore, t0, grace)
                now = time.monotonic()
                if not pend or now >= deadline:
                    return
                self.cond.wait(min(deadline, *pend.values()) - now)

    def report(self, ignore: tuple[str, ...]) -> dict[str, list[str]]:
        """Tokens still present, and tokens that went without a ``done`` marker."""
        with self.cond:
            mine = [k for k in self.seen if k != self.own and _component_of(k) not in ignore]
            return {
                "remaining": sorted(k for k in mine if k in self.present),
                "no_done": sorted(k for k in mine if k not in self.present and k not in self.done),
            }


def pack_record(host: str, samples: list[tuple[str, bytes]]) -> bytes:
    """A host's record for :meth:`LoggerNode.take_record`: ``{"host", "samples": [[key,
    payload], …]}`` in msgpack, the samples in the order the host received them."""
    import msgpack

    return bytes(msgpack.packb({"host": host, "samples": [[k, p] for k, p in samples]}))


def unpack_record(data: bytes) -> tuple[str, list[tuple[str, bytes]]]:
    """The inverse of :func:`pack_record`; ValueError for anything else."""
    import msgpack

    try:
        doc = msgpack.unpackb(data)
        host, samples = doc["host"], doc["samples"]
        out = [(k, p) for k, p in samples]
    except Exception as e:
        raise ValueError(f"not a record: {type(e).__name__}: {e}") from None
    if not isinstance(host, str) or not all(
        isinstance(k, str) and isinstance(p, bytes) for k, p in out
    ):
        raise ValueError("not a record: bad host or sample types")
    return host, out


def _newer(mlog: McapLog, key: str, payload: bytes) -> bool:
    """Whether a handed-over sample is newer than the last one recorded on its key."""
    import msgpack

    ch = mlog.channels.get(key)
    if ch is None:
        return True
    try:
        data = msgpack.unpackb(payload)
        seq, source = data["seq"], data.get("source")
    except Exception:
        return True  # McapLog.write sorts it out (malformed: counted)
    if not isinstance(seq, int):
        return True
    last = ch.last_seq.get(source if isinstance(source, str) else "") if ch.event else ch.last
    return last is None or seq > last


def _component_of(token_key: str) -> str:
    """The ``<component>`` chunk of ``…/alive/<component>/<name>``."""
    parts = token_key.split("/")
    for i in range(len(parts) - 2, -1, -1):
        if parts[i] == TOPIC_ALIVE and i + 1 < len(parts):
            return parts[i + 1]
    return ""


def _fix_mmap_threshold() -> None:
    """glibc: serve every allocation of 128 KiB or more by mmap, returned to the system when
    freed.  By default glibc raises that threshold each time such a block is freed, after which
    the writer's per-chunk buffers (the open chunk, its zstd output) come from the heap and
    leave it fragmented: the logger's RSS then grows with the run instead of staying flat.
    No-op where there is no glibc."""
    try:
        import ctypes

        ctypes.CDLL(None).mallopt(-3, 128 * 1024)  # M_MMAP_THRESHOLD
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        pass


def _desc(text: str, **meta: Any) -> Any:
    return msgspec.Meta(description=text, **meta)


_Positive = Annotated[float, msgspec.Meta(gt=0)]


class LoggerConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The logger process: where it writes, its queue, its drain and its roll-over rule."""

    session: SessionConfig
    out: Annotated[str, _desc("the MCAP file to write")]
    name: Annotated[str, _desc("the logger's name (its token, its logs)")] = "logger"
    metadata_json: Annotated[
        str | None, _desc("JSON file with the run's scenario, stored in the zentrack.run metadata")
    ] = None
    queue_size: Annotated[int, _desc("receive queue capacity (samples)", ge=1)] = 100_000
    drain_timeout: Annotated[
        float, _desc("at stop, wait at most this long (s) for the other components' tokens", ge=0)
    ] = 5.0
    drain_grace: Annotated[
        float, _desc("at stop, how long (s) to wait for a gone component's done marker", ge=0)
    ] = 0.5
    drain_ignore: Annotated[
        tuple[str, ...], _desc("component kinds whose tokens the drain does not wait for")
    ] = ("launcher", "logger")
    flush_interval: Annotated[
        float, _desc("close the chunk and flush the file this often (s; 0: never)")
    ] = 1.0
    chunk_size: Annotated[int, _desc("uncompressed chunk size (bytes)", ge=1)] = 256 * 1024
    split_size: Annotated[
        _Positive | None, _desc("go on in the next file once a file holds this many MB")
    ] = None
    split_duration: Annotated[
        _Positive | None, _desc("go on in the next file once a file spans this long (s)")
    ] = None
    write_delay: Annotated[
        float, _desc("sleep this long (s) after each message (exercises the overflow)", ge=0)
    ] = 0.0


def _d(name: str) -> Any:
    return default_of(LoggerConfig, name)


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(
        prog="zentrack logger",
        description="Record every sample under <prefix>/** into an MCAP file (a full buffer "
        "drops and\ncounts, never blocks); on SIGINT/SIGTERM it drains until the other "
        "components'\ntokens are gone.  Started by zentrack launch.  Details: docs/logging.md.",
        epilog="examples:\n  zentrack logger --out run.mcap -e tcp/127.0.0.1:7447",
    )
    add_config_json(ap)
    ap.add_argument("--out", required=True, metavar="FILE.mcap", help="MCAP file to write")
    ap.add_argument("--metadata-json", metavar="FILE",
                    help="the run's scenario (JSON) for the zentrack.run record")
    g = ap.add_argument_group("tuning (docs/logging.md)")
    g.add_argument("--queue-size", type=int, default=_d("queue_size"), metavar="N",
                   help="receive queue (samples; full: drops and counts)")
    g.add_argument("--drain-timeout", type=float, default=_d("drain_timeout"), metavar="S",
                   help="at stop, wait up to S for the others' tokens to go")
    g.add_argument("--drain-grace", type=float, default=_d("drain_grace"), metavar="S",
                   help="a token gone without 'done': wait S for its data")
    g.add_argument("--drain-ignore", action="append", default=None, metavar="KIND",
                   help="kinds not waited for (default: launcher, logger)")
    g.add_argument("--flush-interval", type=float, default=_d("flush_interval"), metavar="S",
                   help="flush the file every S (bounds what a kill loses)")
    g.add_argument("--chunk-size", type=int, default=_d("chunk_size"), metavar="BYTES",
                   help="uncompressed chunk size (held in memory till full)")
    g.add_argument("--split-size", type=_positive, metavar="MB",
                   help="next file (FILE.p001.mcap, …) after MB (10^6 B)")
    g.add_argument("--split-duration", type=_positive, metavar="S",
                   help="next file once a file spans S of log time")
    g.add_argument("--write-delay", type=float, default=_d("write_delay"), metavar="S",
                   help="sleep S after each write (tests overflow counts)")
    add_common_args(ap, robot=False, timing=False)  # the logger records either mode
    return ap


def _positive(text: str) -> float:
    """An argparse type: a finite number > 0 (argparse names the flag when it fails)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return v


def config_of_args(args: argparse.Namespace) -> LoggerConfig:
    """The flags' config."""
    ignore = args.drain_ignore if args.drain_ignore is not None else _d("drain_ignore")
    return LoggerConfig(
        session=session_config(args), out=args.out, name=args.name or _d("name"),
        metadata_json=args.metadata_json, queue_size=args.queue_size,
        drain_timeout=args.drain_timeout, drain_grace=args.drain_grace,
        drain_ignore=tuple(ignore), flush_interval=args.flush_interval,
        chunk_size=args.chunk_size, split_size=args.split_size,
        split_duration=args.split_duration, write_delay=args.write_delay,
    )  # fmt: skip


def split_of(cfg: LoggerConfig) -> Split:
    """The roll-over rule of the config (``split_size`` in MB = 10^6 bytes)."""
    size = None if cfg.split_size is None else max(1, round(cfg.split_size * 1e6))
    return Split(max_bytes=size, max_seconds=cfg.split_duration)


class LoggerNode(Node):
    """The logger on the Node context: its data subscriber (a FIFO channel, drained by
    :meth:`Recorder.drain_from`: every data sample), its liveliness watch (declared before the
    token, like any subscriber) and its core, the recorder and the drain.  It runs until SIGINT/SIGTERM, then drains (see the
    module's docstring); its last words: the recorder writes what is buffered, before the
    token goes.  Its summary finishes the MCAP file."""

    component = "logger"

    def __init__(
        self,
        cfg: LoggerConfig,
        own_key: str,
        mlog: McapLog,
        stop: Any,
        log: Any,
    ) -> None:
        super().__init__(cfg.name, stop, log)
        self.cfg = cfg
        self.prefix = prefix = cfg.session.prefix
        self.own_key = own_key
        self.mlog = mlog
        self.ignore = cfg.drain_ignore
        self.rec = Recorder(mlog, cfg.queue_size, cfg.write_delay, log)
        self.watch = AliveWatch(own_key, prefix)
        self.rec.on_event = self.watch.on_event
        self.watch_keys = [alive_all(prefix), f"{prefix}/{RUN_CHUNK}/{TOPIC_ALIVE}/**"]
        self.watchers: list[Any] = []
        self.sync: Any = None
        self.liveliness: Any = None
        self.drain: dict[str, Any] = {}
        self.t0 = time.monotonic()
        self.finished = False
        #: records handed over by other hosts (take_record), merged at the close
        self.records: list[tuple[str, list[tuple[str, bytes]]]] = []
        self._records_lock = threading.Lock()
        self._records_closed = False
        self._record_q: Any = None

    @property
    def token_key(self) -> str:
        return self.own_key

    def subscribe(self, session: Any) -> None:
        # a FIFO channel drained in batches by the recorder's drain thread, not a callback
        # per sample (see DRAIN_BATCH_MIN)
        import zenoh

        sub = session.declare_subscriber(
            all_keys(self.prefix), zenoh.handlers.FifoChannel(FIFO_CAPACITY)
        )
        self.subs = [sub]
        self.rec.drain_from(sub.handler)

    def announce(self, session: Any) -> None:
        # the sync queryable (see node.sync_loggers): declared after the data subscriber, so
        # its reply follows every sample that reached this session before the query
        self.sync = session.declare_queryable(
            logger_sync(self.prefix, self.name), self._on_sync
        )
        self.liveliness = session.liveliness()
        self.watchers = [
            self.liveliness.declare_subscriber(k, self.watch.on_sample, history=True)
            for k in self.watch_keys
        ]
        self._record_q = session.declare_queryable(run_record(self.prefix), self.take_record)
        super().announce(session)
        self.log.info("recording %s/** to %s", self.prefix, self.cfg.out)

    def run(self) -> None:
        super().run()
        a = self.cfg
        self.watch.query(self.liveliness, self.watch_keys, min(1.0, a.drain_timeout))
        self.drain = _drain(self.watch, a.drain_timeout, a.drain_grace, self.ignore, self.log)

    def _on_sync(self, query: Any) -> None:
        """A component's last words ask whether we have taken its samples: we have (the
        query came behind them); the reply says how many samples we received in all."""
        with contextlib.suppress(Exception):  # the querier may be gone
            query.reply(query.key_expr, json.dumps({"received": self.rec.received}))

    def last_words(self) -> None:
        self.rec.stop()

    def close(self) -> None:
        super().close()
        for w in [self.sync, *self.watchers, self._record_q]:
            if w is not None:
                with contextlib.suppress(Exception):
                    w.undeclare()

    # -- the record hand-over of the hosts without the logger (docs/deployment.md) -------------

    def take_record(self, query: Any) -> None:
        """Zenoh's thread: a host's launcher hands over what its components published
        (:func:`pack_record`).  Kept until the close, then merged (:meth:`merge_records`); the
        reply is the acknowledgement the host waits for before it ends.  No reply once the
        file is being finished (the host keeps its record) or for a malformed record."""
        try:
            payload = query.payload
            host, samples = unpack_record(b"" if payload is None else payload.to_bytes())
        except ValueError as e:
            self.log.warning("record hand-over refused: %s", e)
            return
        with self._records_lock:
            if self._records_closed:
                return
            if samples:  # an empty one is a host's probe of the route: acknowledged only
                self.records.append((host, samples))
        if samples:
            self.log.info("host %s handed over its record (%d samples)", host, len(samples))
        with contextlib.suppress(Exception):
            query.reply(query.key_expr, f"taken {len(samples)}".encode())

    def merge_records(self) -> dict[str, int]:
        """After the writer stopped: write every handed-over sample newer than the last one
        recorded on its key (per Event.source on ``event``), in the host's order; the seq
        accounting counts any jump before it.  What the record missed in the middle of the
        run stays counted in ``seq_gaps``.  Returns the samples recovered per key."""
        with self._records_lock:
            self._records_closed = True
            records, self.records = self.records, []
        out: dict[str, int] = {}
        if self.rec.error is not None:
            return out
        mlog = self.mlog
        try:
            for _host, samples in records:
                for key, payload in samples:
                    if _newer(mlog, key, payload) and mlog.write(time.time_ns(), key, payload):
                        out[key] = out.get(key, 0) + 1
        except Exception as e:  # the disk: what was merged so far stays
            self.log.error("merging a handed-over record failed: %s: %s", type(e).__name__, e)
        if out:
            self.log.info("recovered from the hosts' records: %s", out)
        return out

    def summary(self) -> None:
        """Finish the MCAP file (once: also when the session never opened) and print the
        summary line."""
        if self.finished:
            return
        self.finished = True

        rec, log = self.rec, self.log
        rec.stop()
        recovered = self.merge_records()
        if rec.error is not None:
            self.rc = 1
        extra = {
            "received": rec.received,
            "dropped": rec.drops.total,
            "dropped_per_key": dict(rec.drops.counts),
            "queue_size": rec.queue_size,
            "queue_high_water": rec.high_water,
            "drain": self.drain,
            "duration_s": round(time.monotonic() - self.t0, 3),
        }
        extra["recovered"] = recovered
        try:
            summary = self.mlog.close(extra)
        except Exception as e:
            log.error("could not finish %s: %s: %s", self.cfg.out, type(e).__name__, e)
            summary = {**self.mlog.stats(), **extra}
            self.rc = 1
        if rec.drops.total:
            log.warning(
                "dropped %d samples (queue full or writer failure): %s",
                rec.drops.total,
                dict(rec.drops.counts),
            )
        print_summary("logger", self.name, out=self.cfg.out, files=self.mlog.paths, **summary)


PROG = "zentrack logger"


def main(argv: list[str] | None = None) -> int:
    cfg, args = config_or_args(build_parser(), argv, LoggerConfig)
    if cfg is None:
        assert args is not None
        if args.queue_size < 1:
            fail(PROG, "--queue-size must be >= 1")
        cfg = config_of_args(args)
    return run(cfg, argv)


def run(cfg: LoggerConfig, argv: list[str] | None = None) -> int:
    """The logger of ``cfg`` (``argv``: the command line recorded in the metadata; None: the
    process')."""
    _fix_mmap_threshold()
    prefix = cfg.session.prefix
    log = setup_logging(cfg.session.log_level, f"logger/{cfg.name}")
    try:
        check_prefix(prefix)
        own_key = run_alive(prefix, "logger", cfg.name)
    except WireError as e:
        fail(PROG, str(e))
    scenario_json = None
    if cfg.metadata_json:
        try:
            with open(cfg.metadata_json, encoding="utf-8") as f:
                scenario_json = json.dumps(json.load(f), sort_keys=True)
        except (OSError, ValueError) as e:
            fail(PROG, f"--metadata-json {cfg.metadata_json}: {e}")
    # no stop watchdog: the drain is bounded by drain_timeout, a second signal hurries it,
    # and the MCAP file must be finished, never cut off by a hard exit
    stop = StopSignal(grace=None)
    meta = run_metadata(prefix, cfg.name, scenario_json, argv)
    try:
        mlog = McapLog(
            cfg.out,
            prefix=prefix,
            metadata=meta,
            chunk_size=cfg.chunk_size,
            flush_interval=cfg.flush_interval if cfg.flush_interval > 0 else None,
            split=split_of(cfg),
        )
    except OSError as e:
        fail(PROG, f"--out {cfg.out}: {e}")
    node = LoggerNode(cfg, own_key, mlog, stop, log)
    try:
        return serve_nodes(cfg.session, log, lambda session, stop: [node], stop)
    finally:
        node.summary()  # a no-op once serve printed it; else the session never opened


KIND = ComponentKind("logger", LoggerConfig, run)


def _drain(
    watch: AliveWatch, timeout: float, grace: float, ignore: tuple[str, ...], log: Any
) -> dict[str, Any]:
    import signal

    def hurry(signum: int, frame: Any) -> None:
        raise _Hurry

    t = time.monotonic()
    old = {s: signal.signal(s, hurry) for s in (signal.SIGINT, signal.SIGTERM)}
    hurried = False
    try:
        watch.wait_drained(timeout, grace, ignore)
    except _Hurry:
        hurried = True
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    res: dict[str, Any] = {**watch.report(ignore), "hurried": hurried}
    res["waited_s"] = round(time.monotonic() - t, 3)
    if res["remaining"]:
        log.warning(
            "drain %s after %.2f s; still alive: %s",
            "cut short" if res["hurried"] else "timed out",
            res["waited_s"],
            res["remaining"],
        )
    if res["no_done"]:
        log.info("components gone without a done marker: %s", res["no_done"])
    return res


if __name__ == "__main__":
    raise SystemExit(main())
