"""``zentrack echo KEY`` / ``zentrack hz KEY`` / ``zentrack top``: look at a live run (like
``ros2 topic echo/hz`` and ``dora top``).

Read-only, like the view: a subscriber and liveliness queries, never a publisher nor a
token, so an observer changes nothing a run does (nor what its logger records).  The
numbers come from the pure ``zentrack.analysis.live``; this module is the shell around it —
the Zenoh session, the queue the callbacks fill (the main thread decodes, counts and prints;
a full queue drops and counts), ``/proc`` and the clock.

Every command stops cleanly on SIGINT/SIGTERM, after ``--count N`` messages or ``--duration
S`` seconds (``top``: ``--once``), closing its session; exit 0 then, 2 for a bad key or flag
and for nothing to connect to or nothing reachable (``--run DIR``, the current run folder or
``--connect``: components/liverun.py).

CPU and memory are read from ``/proc/<pid>/stat`` (utime + stime) and ``/proc/<pid>/status``
(VmRSS) directly: two small text files, Linux-only, and no dependency on psutil for two
numbers.  Pids (and restarts) come from the launcher's ``result.json`` (``--run DIR``); a
child on another host has none here.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import queue
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import zenoh

from zentrack.analysis.live import (
    KeyStats,
    Observer,
    decode_sample,
    format_message,
    format_rate,
    malformed_json,
    message_json,
    resolve_key,
)
from zentrack.analysis.top import (
    Component,
    ProcSample,
    ProcUse,
    alive_cell,
    components,
    components_of_result,
    parse_stat,
    parse_status,
    proc_use,
    top_json,
    top_rows,
    top_table,
)
from zentrack.components.common import StopSignal
from zentrack.components.liverun import add_live_args, open_live
from zentrack.messages.wire import (
    AliveKey,
    WireError,
    alive_all,
    all_keys,
    parse_alive,
    run_alive_all,
)
from zentrack.options import Parser, add_json, examples, fail

#: samples waiting for the main thread at most; beyond, new ones are dropped and counted
QUEUE_MAX = 10_000


class Feed:
    """A subscriber whose callback queues ``(receive time, key, payload)`` for the main thread."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.q: queue.Queue[tuple[float, str, bytes]] = queue.Queue(QUEUE_MAX)
        self.dropped = 0
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        try:
            self.q.put_nowait((time.monotonic(), str(sample.key_expr), sample.payload.to_bytes()))
        except queue.Full:
            self.dropped += 1

    def items(self, stop: StopSignal, until: float | None) -> Iterator[tuple[float, str, bytes]]:
        """Queued samples until ``stop`` fires or the monotonic time ``until`` passes (waits in
        short slices: signal handlers run in the main thread only)."""
        while not stop.is_set():
            left = StopSignal.SLICE if until is None else until - time.monotonic()
            if left <= 0:
                return
            try:
                yield self.q.get(timeout=min(left, StopSignal.SLICE))
            except queue.Empty:
                continue

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._sub.undeclare()


def _parser(prog: str, doc: str, *example: str) -> argparse.ArgumentParser:
    return Parser(prog=prog, description=doc, epilog=examples(*example))


def _stop_args(ap: argparse.ArgumentParser, what: str) -> None:
    ap.add_argument("--count", type=int, default=0, metavar="N", help=f"stop after N {what}")
    ap.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S s")


def _check_stop(prog: str, args: argparse.Namespace) -> None:
    """``--count`` / ``--duration`` below 0 (0: no bound) is the flag's one-line error."""
    for flag, value in (("--count", getattr(args, "count", 0)), ("--duration", args.duration)):
        if not value >= 0:
            fail(prog, f"{flag}: must be >= 0 (0: no bound), got {value:g}")


def _key(prog: str, spec: str, prefix: str) -> str:
    try:
        key = resolve_key(spec, prefix)
        zenoh.KeyExpr(key)
    except (WireError, zenoh.ZError, ValueError) as e:
        fail(prog, str(e))
    return key


def _deadline(duration: float) -> float | None:
    return time.monotonic() + duration if duration > 0 else None


class _Out:
    """stdout that stops the command when its reader goes away (``| head``)."""

    def __init__(self, stop: StopSignal) -> None:
        self.stop = stop

    def line(self, s: str) -> None:
        try:
            sys.stdout.write(s + "\n")
            sys.stdout.flush()
        except BrokenPipeError:
            # no more output: silence the interpreter's final flush too
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            self.stop.set()


# ---------------------------------------------------------------------------------------------
# echo
# ---------------------------------------------------------------------------------------------

ECHO_DOC = """\
Print every message on KEY of a live run, decoded with its topic's wire type.

KEY: a key expression under the prefix (zentrack/r1/pose, zentrack/*/cmd/*) or
a short form <robot>/<topic>[/<controller>] (r1/pose, r1/cmd/a, r1/cmd: every
controller's, */pose).  One line per message (--json: one JSON object
{"key", "type", "msg"}); a malformed sample is printed and counted, never
fatal.  Details: docs/runtime.md."""


def echo_main(argv: list[str] | None = None) -> int:
    ap = _parser(
        "zentrack echo", ECHO_DOC,
        "zentrack echo r1/pose --run runs/hotswap-20260101-120000 --count 5",
        "zentrack echo 'r1/cmd' --connect tcp/127.0.0.1:7447 --json",
    )  # fmt: skip
    ap.add_argument("key", help="key expression or short form (r1/pose)")
    add_json(ap, "each message (one object a line)")
    _stop_args(ap, "messages (malformed samples not counted)")
    add_live_args(ap)
    args = ap.parse_args(argv)
    prog = "zentrack echo"
    _check_stop(prog, args)
    key = _key(prog, args.key, args.prefix)
    stop = StopSignal()
    out = _Out(stop)
    n = bad = 0
    with open_live(args, prog) as session:
        feed = Feed(session, key)
        for _, k, payload in feed.items(stop, _deadline(args.duration)):
            res = decode_sample(k, payload, args.prefix)
            if isinstance(res, str):
                bad += 1
                out.line(malformed_json(k, res) if args.json else f"malformed: {k}: {res}")
                continue
            _, msg = res
            out.line(message_json(k, msg) if args.json else format_message(k, msg, args.prefix))
            n += 1
            if args.count and n >= args.count:
                break
        feed.close()
    dropped = f", {feed.dropped} dropped (queue full)" if feed.dropped else ""
    print(f"{prog}: {n} messages, {bad} malformed{dropped}", file=sys.stderr)
    return 0


# ---------------------------------------------------------------------------------------------
# hz
# ---------------------------------------------------------------------------------------------

HZ_DOC = """\
The rate of KEY in a live run (wall clock, from receive times) and the period
from the messages' own stamps (min/mean/max/std over the last --window
messages), seq gaps (messages missing), resets (a restarted publisher) and
malformed samples: one line per concrete key every --every seconds and at the
end.  Details: docs/runtime.md."""


def hz_main(argv: list[str] | None = None) -> int:
    ap = _parser(
        "zentrack hz", HZ_DOC,
        "zentrack hz r1/pose --run runs/hotswap-20260101-120000 --duration 10",
        "zentrack hz '*/cmd' --connect tcp/127.0.0.1:7447 --json",
    )  # fmt: skip
    ap.add_argument("key", help="key expression or short form (r1/pose)")
    ap.add_argument("--window", type=int, default=100, metavar="N", help="messages per window")
    ap.add_argument("--every", type=float, default=1.0, metavar="S", help="report period (s)")
    add_json(ap, "each report line")
    _stop_args(ap, "messages (all keys together)")
    add_live_args(ap)
    args = ap.parse_args(argv)
    prog = "zentrack hz"
    if args.window < 2 or args.every <= 0:
        fail(prog, "--window must be >= 2 and --every > 0")
    _check_stop(prog, args)
    key = _key(prog, args.key, args.prefix)
    stop = StopSignal()
    out = _Out(stop)
    stats: dict[str, KeyStats] = {}
    n = 0

    def report() -> None:
        for k in sorted(stats):
            r = stats[k].report()
            if args.json:
                out.line(json.dumps({"key": k, **r.as_dict()}))
            else:
                out.line(format_rate(k, r, args.prefix))

    with open_live(args, prog) as session:
        feed = Feed(session, key)
        deadline = _deadline(args.duration)
        while not stop.is_set() and not (args.count and n >= args.count):
            until = time.monotonic() + args.every
            if deadline is not None:
                until = min(until, deadline)
            for t, k, payload in feed.items(stop, until):
                s = stats.get(k) or stats.setdefault(k, KeyStats(args.window))
                res = decode_sample(k, payload, args.prefix)
                if isinstance(res, str):
                    s.bad()
                    continue
                s.add(t, res[1].seq, res[1].stamp)
                n += 1
                if args.count and n >= args.count:
                    break
            if deadline is not None and time.monotonic() >= deadline:
                break
            if not (args.count and n >= args.count):
                report()
        feed.close()
    report()
    if not stats:
        print(f"{prog}: nothing received on {key}", file=sys.stderr)
    return 0


# ---------------------------------------------------------------------------------------------
# top
# ---------------------------------------------------------------------------------------------

TOP_DOC = """\
A live run, one row per component (and a line per key it publishes): alive
(its liveliness tokens), Hz and stamp Hz, seq gaps, malformed samples,
pose->cmd latency, the Events it put, and CPU % / RSS MB with restarts for the
children of --run DIR on this machine.  The columns: docs/runtime.md."""


def read_proc(pid: int) -> ProcSample | None:
    """One reading of ``/proc/<pid>`` (None when it is gone or unreadable: not Linux)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        status = Path(f"/proc/{pid}/status").read_text()
        state, ticks = parse_stat(stat)
    except (OSError, ValueError, IndexError):
        return None
    return ProcSample(state, ticks, parse_status(status))


def read_result(run: Path | None, warned: set[str]) -> list[Component]:
    if run is None:
        return []
    path = run / "result.json"
    try:
        return components_of_result(json.loads(path.read_text()))
    except (OSError, ValueError) as e:
        if str(path) not in warned:  # once: before "go" the launcher has not written it
            warned.add(str(path))
            print(f"zentrack top: no result.json yet in {run} ({e})", file=sys.stderr)
        return []


def alive_tokens(session: zenoh.Session, prefix: str, timeout: float) -> list[AliveKey]:
    out = []
    for ke in (alive_all(prefix), run_alive_all(prefix)):
        for reply in session.liveliness().get(ke, timeout=timeout):
            ok = getattr(reply, "ok", None)
            if ok is None:
                continue
            with contextlib.suppress(WireError):
                out.append(parse_alive(str(ok.key_expr), prefix))
    return out


def top_main(argv: list[str] | None = None) -> int:
    ap = _parser(
        "zentrack top", TOP_DOC,
        "zentrack top --run runs/hotswap-20260101-120000",
        "zentrack top --once --json --connect tcp/127.0.0.1:7447",
    )  # fmt: skip
    ap.add_argument("--once", action="store_true", help="one table after one interval, exit")
    ap.add_argument("--interval", type=float, default=1.0, metavar="S", help="table period (s)")
    add_json(ap, "each interval's table (one document a line)")
    ap.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S s")
    add_live_args(ap)
    args = ap.parse_args(argv)
    prog = "zentrack top"
    if args.interval <= 0:
        fail(prog, "--interval must be > 0")
    _check_stop(prog, args)
    stop = StopSignal()
    out = _Out(stop)
    clk_tck = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    clear = not args.once and not args.json and sys.stdout.isatty()
    warned: set[str] = set()
    obs = Observer(args.prefix)
    end = _deadline(args.duration)
    with open_live(args, prog) as session:
        feed = Feed(session, all_keys(args.prefix))
        t0 = time.monotonic()
        before = {c.pid: read_proc(c.pid) for c in read_result(args.run, warned) if c.pid}
        while not stop.is_set():
            until = t0 + args.interval
            for t, k, payload in feed.items(stop, until if end is None else min(until, end)):
                obs.sample(k, payload, t)
            if stop.is_set():
                break
            t1 = time.monotonic()
            comps = components(
                read_result(args.run, warned), alive_tokens(session, args.prefix, 2.0)
            )
            now = {c.pid: read_proc(c.pid) for c in comps if c.pid}
            uses: dict[str, ProcUse | None] = {}
            alive: dict[str, str] = {}
            for c in comps:
                b = now.get(c.pid) if c.pid else None
                uses[c.label] = proc_use(before.get(c.pid), b, t1 - t0, clk_tck) if c.pid else None
                alive[c.label] = alive_cell(c, b)
            rows = top_rows(comps, obs, t1 - t0, uses, alive)
            if args.json:
                out.line(top_json(rows, t1 - t0))
            else:
                extra = f" ({feed.dropped} samples dropped: queue full)" if feed.dropped else ""
                head = f"zentrack top: {args.prefix}, {t1 - t0:.1f} s{extra}"
                out.line(
                    ("\x1b[H\x1b[2J" if clear else "")
                    + head
                    + "\n"
                    + top_table(rows, args.prefix)
                    + "\n"
                )
            if args.once or (end is not None and t1 >= end):
                break
            obs.interval()
            before, t0 = now, t1
        feed.close()
    return 0


__all__ = ["echo_main", "hz_main", "top_main"]
