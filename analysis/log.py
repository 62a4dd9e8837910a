"""Reading zentrack MCAP logs: channels → decoded messages → per-robot arrays.

:func:`read_log` decodes every data channel with the wire contract's strict decoder (samples
that do not decode are counted per channel, not used).  :func:`to_result` aligns one robot's
messages on its ticks — Pose seq k ↔ Reference ``pose_seq`` k ↔ Twist/ControllerState
``pose_seq`` k ↔ Applied ``pose_seq`` k — and returns the same
:class:`~zentrack.control.simulate.SimResult` arrays as an in-process run, so that one metrics
function (``analysis.metrics.result_row``) serves both.  Messages without ``pose_seq`` (an
optional field) are aligned by stamp instead: the latest one stamped at or before the tick.
"""

from __future__ import annotations

import gc
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from itertools import repeat
from operator import attrgetter, is_, methodcaller
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader

from zentrack.analysis.mcapread import Batch, IntactReader, decode_joined, iter_batches
from zentrack.analysis.pieces import Piece, missing_pieces, others_beside, run_files
from zentrack.control.config import ConfigError, convert
from zentrack.control.kinematics import A_DEFAULT, T_DEFAULT
from zentrack.control.limits import SAT_FLAGS, AccelParams
from zentrack.control.simulate import SimResult
from zentrack.messages.wire import (
    LOG_MALFORMED_PREFIX,
    LOG_METADATA_LOGGER,
    LOG_METADATA_RUN,
    TOPIC_APPLIED,
    TOPIC_CMD,
    TOPIC_EVENT,
    TOPIC_POSE,
    TOPIC_REFERENCE,
    TOPIC_SELECT,
    TOPIC_STATE,
    TOPIC_TYPES,
    Message,
    WireError,
    parse_key,
)


@dataclass
class Channel:
    """The decoded messages of one key, in file (receive) order.

    Field columns (:meth:`col`) are built once per field and kept (rebuilt if ``msgs`` grew)."""

    key: str
    robot: str
    topic: str
    controller: str | None
    msgs: list[Message] = field(default_factory=list)
    log_time: list[int] = field(default_factory=list)
    rejected: int = 0
    _cache: dict[Any, tuple[int, Any]] = field(default_factory=dict, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.msgs)

    def _cached(self, key: Any, make: Any) -> Any:
        hit = self._cache.get(key)
        if hit is not None and hit[0] == len(self.msgs):
            return hit[1]
        value = make()
        self._cache[key] = (len(self.msgs), value)
        return value

    def values(self, name: str) -> list[Any]:
        """One field of every message (None where an optional field is absent), read by a
        C-level ``map`` of ``attrgetter`` rather than a Python generator per message."""
        return list(map(attrgetter(name), self.msgs))

    def col(self, name: str, dtype: Any = float, default: Any = math.nan) -> np.ndarray:
        """One field of every message as an array (``default`` where it is None).  The array
        is shared between calls: do not write to it."""
        key = ("col", name, np.dtype(dtype).str, repr(default))
        out: np.ndarray = self._cached(key, lambda: self._col(name, dtype, default))
        return out

    def _col(self, name: str, dtype: Any, default: Any) -> np.ndarray:
        get, n = attrgetter(name), len(self.msgs)
        out: np.ndarray | None = None
        if dtype is float and isinstance(default, float) and math.isnan(default):
            out = np.fromiter(map(get, self.msgs), dtype=float, count=n)  # None reads as NaN
        elif np.dtype(dtype).kind in "iu":
            try:  # None raises here
                out = np.fromiter(map(get, self.msgs), dtype=dtype, count=n)
            except TypeError:
                out = None
        if out is None:
            vals = self.values(name)
            if None in vals:
                vals = [default if v is None else v for v in vals]
            if dtype is object:
                out = np.empty(n, dtype=object)
                out[:] = vals
            else:
                out = np.fromiter(vals, dtype=dtype, count=n)
        out.flags.writeable = False
        return out

    def has(self, name: str) -> bool:
        """True when every message carries the (optional) field."""
        if not self.msgs:
            return False
        return bool(self._cached(("has", name), lambda: None not in self.values(name)))

    def times(self) -> np.ndarray:
        """``log_time`` as an int64 array (shared between calls: do not write to it)."""

        def make() -> np.ndarray:
            out = np.asarray(self.log_time, dtype=np.int64)
            out.flags.writeable = False
            return out

        out: np.ndarray = self._cached("times", make)
        return out

    def seq_loss(self) -> int:
        """Messages missing by seq (per publisher: Event.source for ``event``)."""
        if not self.msgs:
            return 0
        return int(self._cached("seq_loss", self._seq_loss))

    def _seq_loss(self) -> int:
        seqs = self.col("seq", np.int64)
        if self.topic != TOPIC_EVENT and not hasattr(self.msgs[0], "source"):
            return _gaps(seqs)
        src = np.asarray([getattr(m, "source", "") or "" for m in self.msgs], dtype=object)
        return sum(_gaps(seqs[src == s]) for s in dict.fromkeys(src.tolist()))


def _gaps(seqs: np.ndarray) -> int:
    d = np.diff(seqs)
    return int(np.sum(d[d > 1] - 1))


@dataclass
class RobotLog:
    name: str
    pose: Channel | None = None
    reference: Channel | None = None
    applied: Channel | None = None
    event: Channel | None = None
    select: Channel | None = None
    cmd: dict[str, Channel] = field(default_factory=dict)
    state: dict[str, Channel] = field(default_factory=dict)


@dataclass
class RunLog:
    #: the (first) file
    path: Path
    run: dict[str, str]
    #: the logger's counts (of every logger process of the run, summed: :func:`merge_counts`)
    logger: dict[str, Any]
    #: the scenario table (``scenario`` of the run metadata; launcher metadata unwrapped)
    scenario: dict[str, Any] | None
    channels: dict[str, Channel]
    robots: dict[str, RobotLog]
    malformed: dict[str, int]
    #: every file read, in order (the pieces of a split, a restarted logger's files)
    paths: list[Path] = field(default_factory=list)
    #: what the reader met on the way: files cut short, missing pieces
    notes: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        if self.scenario and isinstance(self.scenario.get("name"), str):
            return self.scenario["name"]
        return self.path.stem

    def T(self) -> float:
        if self.scenario:
            v = self.scenario.get("T")
            if isinstance(v, int | float) and v > 0:
                return float(v)
        return T_DEFAULT

    def a(self, robot: str) -> float:
        """The offset of point h for a robot (scenario ``robots[].a``, else A_DEFAULT)."""
        for r in (self.scenario or {}).get("robots", []) or []:
            if isinstance(r, dict) and r.get("name") == robot:
                v = r.get("a")
                if isinstance(v, int | float):
                    return float(v)
        return A_DEFAULT

    def accel(self, robot: str) -> AccelParams | None:
        """A robot's acceleration limits (scenario ``robots[].safety.accel``; None: none, or
        not a valid table)."""
        for r in (self.scenario or {}).get("robots", []) or []:
            if isinstance(r, dict) and r.get("name") == robot:
                safety = r.get("safety")
                doc = safety.get("accel") if isinstance(safety, dict) else None
                if isinstance(doc, dict):
                    try:
                        return convert(doc, AccelParams)
                    except ConfigError:
                        return None
        return None

    def loss(self) -> dict[str, int]:
        """Messages missing per channel (seq gaps), for every channel."""
        return {k: c.seq_loss() for k, c in sorted(self.channels.items())}

    def rejected(self) -> dict[str, int]:
        return {k: c.rejected for k, c in sorted(self.channels.items()) if c.rejected}


def _scenario(run: dict[str, str]) -> dict[str, Any] | None:
    text = run.get("scenario")
    if not text:
        return None
    try:
        doc = json.loads(text)
    except ValueError:
        return None
    if isinstance(doc, dict) and isinstance(doc.get("scenario"), dict) and "robots" not in doc:
        doc = doc["scenario"]  # the launcher's metadata.json wraps the resolved scenario
    return doc if isinstance(doc, dict) else None


#: payloads of one channel decoded in one call (at least; a chunk's worth are added at once)
BATCH = 8192


class _Pending:
    """A channel's payloads not decoded yet (joined), with their sizes and log times."""

    __slots__ = ("count", "parts", "sizes", "times")

    def __init__(self) -> None:
        self.parts: list[bytes] = [b"\xdd\0\0\0\0"]
        self.sizes: list[np.ndarray] = []
        self.times: list[np.ndarray] = []
        self.count = 0

    def add(self, data: bytes, sizes: np.ndarray, times: np.ndarray) -> None:
        self.parts.append(data)
        self.sizes.append(sizes)
        self.times.append(times)
        self.count += len(sizes)

    def flush_into(self, c: Channel, cls: type[Message]) -> None:
        if not self.count:
            return
        self.parts[0] = b"\xdd" + self.count.to_bytes(4, "big")
        sizes = np.concatenate(self.sizes)
        times = np.concatenate(self.times)
        msgs, kept = decode_joined(cls, b"".join(self.parts), sizes)
        c.msgs.extend(msgs)
        if kept is not None:
            c.rejected += len(sizes) - len(kept)
            times = times[kept]
        c.log_time.extend(times.tolist())
        self.__init__()  # type: ignore[misc]


def read_log(path: str | Path | Sequence[str | Path]) -> RunLog:
    """Read and strictly decode every data channel of a zentrack MCAP log: one file, a run
    folder or the files of one run (the pieces of a split, a restarted logger's files: read
    in the order they were written, ``analysis/pieces.py``) — one run either way.

    The payloads of a channel are decoded ``BATCH`` at a time in one msgspec call
    (:func:`~zentrack.analysis.mcapread.decode_joined`: exactly what ``wire.decode`` keeps
    and refuses); the cyclic garbage collector is paused meanwhile (the decoded messages
    hold no cycles, and its passes over a growing heap of them cost more than the decode).
    A file cut short (a killed logger) is read up to its last complete chunk, with a note."""
    sources = [path] if isinstance(path, str | Path) else list(path)
    paused = gc.isenabled()
    gc.disable()
    try:
        log = _read_log(run_files(sources))
    finally:
        if paused:
            gc.enable()
    one = Path(sources[0])
    if len(sources) == 1 and one.is_file():
        others = others_beside(one, (p.name for p in one.parent.iterdir()))
        if others:
            log.notes.append(
                f"read {one.name} only; its folder holds {len(others)} more file(s) of the "
                f"run ({', '.join(others[:3])}{', …' if len(others) > 3 else ''}): give the "
                f"folder to read them all"
            )
    return log


def merge_counts(counts: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The ``zentrack.logger`` counts of several logger processes as one: numbers summed,
    maps of numbers summed per key, anything else the last one's (one process: its own)."""
    if len(counts) == 1:
        return dict(counts[0])
    out: dict[str, Any] = {}
    for c in counts:
        for k, v in c.items():
            have = out.get(k)
            if _number(v) and (k not in out or _number(have)):
                out[k] = (have or 0) + v
            elif isinstance(v, dict) and all(map(_number, v.values())) and isinstance(have, dict):
                out[k] = {**have, **{kk: have.get(kk, 0) + vv for kk, vv in v.items()}}
            else:
                out[k] = v
    out["loggers"] = len(counts)
    return out


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _read_log(pieces: list[Piece]) -> RunLog:
    channels: dict[str, Channel] = {}
    malformed: dict[str, int] = {}
    runs: list[dict[str, str]] = []
    loggers: dict[tuple[str, int], dict[str, Any]] = {}
    notes = missing_pieces(pieces)
    for piece in pieces:
        with open(piece.path, "rb") as f:
            if piece.complete:
                reader = make_reader(f)
                metas = list(reader.iter_metadata())
                _read_batches(iter_batches(f, reader), piece.prefix, channels, malformed)
            else:
                intact = IntactReader(f)
                _read_batches(intact.batches(), piece.prefix, channels, malformed)
                metas = intact.metadata
                notes.append(
                    f"{piece.path.name} is cut short (a killed logger?): read up to its last "
                    f"complete chunk ({intact.chunks} chunks"
                    + (f", {intact.bad_chunks} bad ones skipped" if intact.bad_chunks else "")
                    + "; zentrack recover makes a finished copy)"
                )
        for md in metas:
            if md.name == LOG_METADATA_RUN:
                runs.append(dict(md.metadata))
            elif md.name == LOG_METADATA_LOGGER:
                loggers[piece.logger] = {k: _json(v) for k, v in md.metadata.items()}
    robots: dict[str, RobotLog] = {}
    for c in channels.values():
        r = robots.setdefault(c.robot, RobotLog(c.robot))
        if c.topic == TOPIC_POSE:
            r.pose = c
        elif c.topic == TOPIC_REFERENCE:
            r.reference = c
        elif c.topic == TOPIC_APPLIED:
            r.applied = c
        elif c.topic == TOPIC_EVENT:
            r.event = c
        elif c.topic == TOPIC_SELECT:
            r.select = c
        elif c.topic == TOPIC_CMD and c.controller:
            r.cmd[c.controller] = c
        elif c.topic == TOPIC_STATE and c.controller:
            r.state[c.controller] = c
    run = runs[0] if runs else {}
    logger = merge_counts(list(loggers.values())) if loggers else {}
    paths = [p.path for p in pieces]
    return RunLog(paths[0], run, logger, _scenario(run), channels, robots, malformed, paths, notes)


def _json(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        return text


def _read_batches(
    batches: Iterable[Batch], prefix: str, channels: dict[str, Channel], malformed: dict[str, int]
) -> None:
    """Decode one file's batches onto the run's channels (by key: a key's messages of every
    file on one Channel, in file order)."""
    targets: dict[int, tuple[Channel, type[Message], _Pending] | None] = {}
    for b in batches:
        csum = np.concatenate(([0], np.cumsum(b.sizes))).tolist()
        for j, cid in enumerate(b.channel):
            lo, hi = b.bounds[j], b.bounds[j + 1]
            if cid not in targets:
                targets[cid] = _target(b.channels[cid].topic, prefix, channels)
            t = targets[cid]
            if t is None:
                topic = b.channels[cid].topic
                malformed[topic] = malformed.get(topic, 0) + hi - lo
                continue
            c, cls, pend = t
            pend.add(b.data[csum[lo] : csum[hi]], b.sizes[lo:hi], b.log_time[lo:hi])
            if pend.count >= BATCH:
                pend.flush_into(c, cls)
    for t in targets.values():
        if t is not None:
            t[2].flush_into(t[0], t[1])


def _target(
    topic: str, prefix: str, channels: dict[str, Channel]
) -> tuple[Channel, type[Message], _Pending] | None:
    """The Channel, message type and pending payloads of an MCAP channel's topic; None for
    the logger's malformed-sample channels and keys that are not zentrack data keys."""
    if topic.startswith(LOG_MALFORMED_PREFIX):
        return None
    try:
        pk = parse_key(topic, prefix)
    except WireError:
        return None
    c = channels.get(topic) or Channel(topic, pk.robot, pk.topic, pk.controller)
    channels[topic] = c
    return c, TOPIC_TYPES[pk.topic], _Pending()


# ---------------------------------------------------------------------------------------------
# alignment
# ---------------------------------------------------------------------------------------------


def align_seq(ticks: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """For each tick, the index of the (last) message whose key equals it, or -1."""
    if len(keys) == 0:
        return np.full(len(ticks), -1, dtype=np.int64)
    order = np.argsort(keys, kind="stable")
    sk = keys[order]
    pos = np.searchsorted(sk, ticks, side="right") - 1
    pc = np.clip(pos, 0, None)
    ok = (pos >= 0) & (sk[pc] == ticks)
    return np.where(ok, order[pc], -1)


def align_stamp(t: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    """For each time, the index of the latest message stamped at or before it, or -1."""
    if len(stamps) == 0:
        return np.full(len(t), -1, dtype=np.int64)
    order = np.argsort(stamps, kind="stable")
    pos = np.searchsorted(stamps[order], t + 1e-9, side="right") - 1
    return np.where(pos >= 0, order[np.clip(pos, 0, None)], -1)


def _index(ch: Channel | None, ticks: np.ndarray, t: np.ndarray) -> np.ndarray:
    if ch is None or not ch.msgs:
        return np.full(len(ticks), -1, dtype=np.int64)
    if ch.has("pose_seq"):
        return align_seq(ticks, ch.col("pose_seq", np.int64))
    return align_stamp(t, ch.col("stamp"))


def _take(values: np.ndarray, idx: np.ndarray, fill: Any = math.nan) -> np.ndarray:
    out = np.full(len(idx), fill, dtype=values.dtype if values.dtype != np.int64 else float)
    ok = idx >= 0
    out[ok] = values[idx[ok]]
    return out


def tick_grid(
    log: RunLog, pose: Channel, from_start: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ticks, t, index of the Pose at each tick or -1)``.

    When the robot numbers its poses by tick (seq k stamped k·T, as the zentrack sim does),
    the grid is every tick up to the last one, so ticks without a pose (drop-outs, missed
    deadlines) are there too — exactly the in-process run's ticks.  It starts at tick 0 when
    ``from_start`` (the log holds the robot's ``start`` Event), else at the first pose.
    Otherwise the grid is the poses received."""
    seqs = pose.col("seq", np.int64)
    stamps = pose.col("stamp")
    order = np.argsort(seqs, kind="stable")
    s = seqs[order]
    keep = np.ones(len(s), dtype=bool)  # a pose seen twice (a restarted robot): keep the last
    keep[:-1] = s[1:] != s[:-1]
    order, s = order[keep], s[keep]
    T = log.T()
    by_tick = len(s) > 0 and s[0] >= 0 and bool(np.allclose(stamps[order], s * T, atol=1e-6))
    if not by_tick or s[-1] - s[0] > 10 * len(s) + 1000:
        return s, stamps[order], order
    k0 = 0 if from_start else int(s[0])
    grid = np.arange(k0, int(s[-1]) + 1, dtype=np.int64)
    idx = np.full(len(grid), -1, dtype=np.int64)
    idx[s - k0] = order
    t = grid * T
    t[s - k0] = stamps[order]
    return grid, t, idx


def robot_started_in_log(r: RobotLog) -> bool:
    """True when the log holds the robot's ``start`` Event (the sim/bridge puts it before
    tick 0), i.e. the log covers the run from its first tick."""
    if r.event is None:
        return False
    return any(
        m.kind == "start" and m.source.split("/", 1)[0] in ("sim", "bridge")  # type: ignore[attr-defined]
        for m in r.event.msgs
    )


def _ffill(values: np.ndarray, have: np.ndarray, initial: float) -> np.ndarray:
    """Hold the last value over the ticks without one (``initial`` before the first)."""
    pos = np.where(have, np.arange(len(have)), -1)
    np.maximum.accumulate(pos, out=pos)
    out = np.where(pos >= 0, values[np.clip(pos, 0, None)], initial)
    return out.astype(float)


def to_result(log: RunLog, robot: str) -> SimResult:
    """One robot's messages as :class:`SimResult` arrays on its ticks.

    Ticks without a Pose have NaN pose, reference and controller arrays; the applied command
    is held over ticks without an Applied message (zero before the first one: the robot
    starts at rest), as the robot does — the in-process run records the same."""
    r = log.robots[robot]
    if r.pose is None or not r.pose.msgs:
        raise ValueError(f"{log.path}: robot {robot!r} has no Pose messages")
    a = log.a(robot)
    ticks, t, pi = tick_grid(log, r.pose, robot_started_in_log(r))
    n = len(ticks)
    pose = {k: _take(r.pose.col(k), pi) for k in ("x", "y", "theta", "v", "w")}
    h = {
        "x": pose["x"] + a * np.cos(pose["theta"]),
        "y": pose["y"] + a * np.sin(pose["theta"]),
    }
    has_pose = pi >= 0
    ri = np.where(has_pose, _index(r.reference, ticks, t), -1)
    ref: dict[str, np.ndarray] = {}
    for k in ("t", "x", "y", "vx", "vy", "theta", "v", "w"):
        col = r.reference.col(k) if r.reference else np.empty(0)
        ref[k] = _take(col, ri)
    shape = ""
    if r.reference and r.reference.msgs:
        shape = r.reference.msgs[0].shape  # type: ignore[attr-defined]

    names = sorted(set(r.cmd) | set(r.state))
    cmd: dict[str, dict[str, np.ndarray]] = {}
    extra: dict[str, dict[str, np.ndarray]] = {}
    nan = np.full(n, math.nan)
    for c in names:
        tw, st = r.cmd.get(c), r.state.get(c)
        ci = np.where(has_pose, _index(tw, ticks, t), -1)
        si = np.where(has_pose, _index(st, ticks, t), -1)
        row = {
            "v": _take(tw.col("v"), ci) if tw else nan.copy(),
            "w": _take(tw.col("w"), ci) if tw else nan.copy(),
        }
        for k in ("ex", "ey", "kx", "ky"):
            row[k] = _take(st.col(k), si) if st else nan.copy()
        cmd[c] = row
        extra[c] = {}
        if st:
            extras = st.values("extra")
            for ek in sorted(set().union(*extras)):
                vals = np.fromiter(
                    map(methodcaller("get", ek, math.nan), extras), dtype=float, count=len(extras)
                )
                extra[c][ek] = _take(vals, si)

    ap = r.applied
    ai = _index(ap, ticks, t) if ap else np.full(n, -1, dtype=np.int64)
    have = ai >= 0
    applied: dict[str, np.ndarray] = {}
    for k in ("v", "w"):
        applied[k] = _ffill(_take(ap.col(k), ai), have, 0.0) if ap else np.zeros(n)
    for flag in SAT_FLAGS:
        applied[flag] = (
            _take(ap.col(flag, bool, False), ai, False) if ap else np.zeros(n, dtype=bool)
        )
    source, selected, current = _sources(ap, ai, has_pose, names[0] if names else "")
    res = SimResult(
        robot=robot,
        t=t,
        pose=pose,
        h=h,
        ref=ref,
        cmd=cmd,
        extra=extra,
        applied=applied,
        source=source,
        selected=selected or [current],
        trajectory=shape,
        supervisor=None,  # type: ignore[arg-type]
        final_states={},
        accel=log.accel(robot),
    )
    res.late = late_answers(r, ticks, ai, selected)  # type: ignore[attr-defined]
    return res


def _sources(
    ap: Channel | None, ai: np.ndarray, has_pose: np.ndarray, fallback: str
) -> tuple[list[str], list[str], str]:
    """Per tick: the Applied's source (``controller``; "dropout" without a pose, "missing"
    without an Applied) and the selected controller (the Applied's ``selected``, else its
    source; held over ticks without one; before the first one, the first one known, else
    ``fallback``), and the selection at the last tick."""
    n = len(ai)
    have = ai >= 0
    if ap is None or not have.any():
        gone = np.where(has_pose, "missing", "dropout").tolist()
        return gone, [fallback] * n, fallback
    src = ap.col("controller", object)
    sel = ap.col("selected", object, None)
    cur = np.where(np.fromiter(map(is_, sel, repeat(None)), bool, len(sel)), src, sel)
    first = str(cur[ai[np.argmax(have)]])
    initial = first or fallback
    at = np.clip(ai, 0, None)
    source = np.where(have, src[at], np.where(has_pose, "missing", "dropout"))
    pos = np.where(have, np.arange(n), -1)
    np.maximum.accumulate(pos, out=pos)
    chosen = np.where(pos >= 0, cur[at[np.clip(pos, 0, None)]], initial)
    selected: list[str] = chosen.tolist()
    return source.tolist(), selected, selected[-1] if selected else initial


def late_answers(r: RobotLog, ticks: np.ndarray, ai: np.ndarray, selected: list[str]) -> int:
    """Ticks whose selected controller's answer was missing, or logged after the robot's
    decision (its Applied): deadline misses as seen by the logger."""
    if r.applied is None:
        return 0
    has = ai >= 0
    a_time = r.applied.times()
    sel = np.asarray(selected, dtype=object)[has]
    tk = ticks[has]
    at = a_time[ai[has]]
    late = 0
    for c in set(selected):
        mask = sel == c
        tw = r.cmd.get(c)
        if tw is None or not tw.msgs:
            late += int(np.count_nonzero(mask))
            continue
        idx = align_seq(tk[mask], tw.col("pose_seq", np.int64))
        ct = tw.times()
        ok = idx >= 0
        answer = np.where(ok, ct[np.clip(idx, 0, None)], np.iinfo(np.int64).max)
        late += int(np.count_nonzero(answer > at[mask]))
    return late


def events(log: RunLog, robot: str) -> list[Any]:
    """A robot's Events in stamp order."""
    ch = log.robots[robot].event
    if ch is None:
        return []
    return sorted(ch.msgs, key=lambda m: m.stamp)
