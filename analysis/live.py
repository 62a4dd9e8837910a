"""Introspection of a live run, pure: what ``zentrack echo`` / ``hz`` / ``top`` compute from the
samples they receive (made-up times and messages in the tests; the Zenoh session, ``/proc``
and the clock are the shell's, ``deploy/tools/introspect.py``).

- :func:`resolve_key` / :func:`short_key`: ``r1/pose`` ↔ ``zentrack/r1/pose`` (through
  ``messages/wire.py``); :func:`format_message` / :func:`message_json`: one line per message.
- :class:`KeyStats`: one key's rate (receive times, wall clock) and period from the messages'
  own stamps (min/mean/max/std over a window, between consecutive seqs), seq gaps and resets,
  malformed samples — ``ros2 topic hz`` with the stamps it lacks.
- :class:`Observer`: every sample of a prefix decoded with its key's wire type, per-key
  stats, pose→command latency per controller (a Twist's ``pose_seq`` names the Pose it
  answers: the two receive times), Events counted by source and kind.
- ``zentrack top``'s table (one row per component, CPU and RSS from ``/proc`` texts):
  :mod:`zentrack.analysis.top`.
"""

from __future__ import annotations

import json
import statistics
from collections import Counter, OrderedDict, deque
from dataclasses import dataclass, field
from typing import Any

from zentrack.messages.wire import (
    DEFAULT_PREFIX,
    TOPIC_CMD,
    TOPIC_STATE,
    Event,
    Keys,
    Message,
    ParsedKey,
    Pose,
    Twist,
    WireError,
    decode_key,
    every_robot,
    parse_key,
)

# ---------------------------------------------------------------------------------------------
# keys and messages
# ---------------------------------------------------------------------------------------------


def resolve_key(spec: str, prefix: str = DEFAULT_PREFIX) -> str:
    """The key expression of ``spec``: a full expression under ``prefix`` as given, or a short
    form ``<robot>/<topic>[/<controller>]`` built by :class:`~zentrack.messages.wire.Keys`
    (``r1/pose``, ``r1/cmd/a``; ``r1/cmd`` / ``r1/cmd/*`` every controller's; ``*/pose``
    every robot's).  Raises :class:`WireError` for anything else."""
    spec = spec.strip("/")
    if spec == prefix or spec.startswith(prefix + "/"):
        return spec
    parts = spec.split("/")
    if not 2 <= len(parts) <= 3:
        raise WireError(
            f"{spec!r}: expected a key under {prefix!r} or <robot>/<topic>[/<controller>]"
        )
    robot, topic = parts[0], parts[1]
    sub = parts[2] if len(parts) == 3 else None
    if robot == "*":
        return every_robot(
            prefix, topic, sub or ("*" if topic in (TOPIC_CMD, TOPIC_STATE) else None)
        )
    keys = Keys(robot, prefix)
    if topic in (TOPIC_CMD, TOPIC_STATE):
        if sub is None or sub == "*":
            return keys.cmd_any if topic == TOPIC_CMD else keys.state_any
        return keys.cmd(sub) if topic == TOPIC_CMD else keys.state(sub)
    if sub is not None:
        raise WireError(f"{spec!r}: {topic} takes no sub-key")
    return keys.of(topic)


def short_key(key: str, prefix: str = DEFAULT_PREFIX) -> str:
    """``zentrack/r1/pose`` → ``r1/pose`` (a key under another prefix as it is)."""
    return key[len(prefix) + 1 :] if key.startswith(prefix + "/") else key


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, dict):
        return json.dumps(v, separators=(",", ":"))
    return str(v)


def format_message(key: str, msg: Message, prefix: str = DEFAULT_PREFIX) -> str:
    """One readable line: ``r1/pose Pose seq=12 stamp=1.2 x=0.51 …`` (fields as on the wire)."""
    d = msg.to_dict()
    stamp = f"{d.pop('stamp'):.10g}"  # seconds of a long run keep their tenths
    head = f"{short_key(key, prefix)} {msg.KIND} seq={d.pop('seq')} stamp={stamp}"
    return " ".join([head, *(f"{k}={_fmt(v)}" for k, v in d.items())])


def message_json(key: str, msg: Message) -> str:
    """One JSON object: ``{"key": …, "type": "Pose", "msg": {…the wire map…}}``."""
    return json.dumps({"key": key, "type": msg.KIND, "msg": msg.to_dict()})


def malformed_json(key: str, reason: str) -> str:
    return json.dumps({"key": key, "malformed": reason})


def decode_sample(
    key: str, payload: bytes, prefix: str = DEFAULT_PREFIX
) -> tuple[ParsedKey, Message] | str:
    """The parsed key and message, or the reason it is malformed (never raises)."""
    try:
        return decode_key(key, payload, prefix)
    except WireError as e:
        return str(e)
    except Exception as e:  # anything else is still a bad sample, never a crash
        return f"{type(e).__name__}: {e}"


# ---------------------------------------------------------------------------------------------
# rates
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Rate:
    """One key's numbers (s; None where there is not enough to say)."""

    count: int
    malformed: int
    gaps: int
    resets: int
    rate: float | None  # Hz, from receive times (wall clock) over the window
    period_mean: float | None  # s, from the messages' stamps, consecutive seqs
    period_min: float | None
    period_max: float | None
    period_std: float | None
    periods: int  # stamp periods in the window

    @property
    def stamp_hz(self) -> float | None:
        return 1.0 / self.period_mean if self.period_mean else None

    def as_dict(self) -> dict[str, Any]:
        return {**self.__dict__, "stamp_hz": self.stamp_hz}


@dataclass
class KeyStats:
    """One publisher's key: receive times and stamp periods over the last ``window`` messages;
    seq gaps (messages missing: the seq jumped forward) and resets (it went back: a restarted
    publisher, which counts from 0 again) over the whole run.  A period is the stamp
    difference of two messages with consecutive seqs, so a missed tick is a gap, not a long
    period."""

    window: int = 100
    count: int = 0
    malformed: int = 0
    gaps: int = 0
    resets: int = 0
    recv: deque[float] = field(default_factory=deque)
    periods: deque[float] = field(default_factory=deque)
    last: tuple[int, float] | None = None  # (seq, stamp)

    def __post_init__(self) -> None:
        self.recv = deque(self.recv, maxlen=self.window)
        self.periods = deque(self.periods, maxlen=self.window)

    def add(self, t: float, seq: int, stamp: float) -> None:
        self.count += 1
        self.recv.append(t)
        if self.last is not None:
            seq0, stamp0 = self.last
            if seq == seq0 + 1:
                self.periods.append(stamp - stamp0)
            elif seq > seq0:
                self.gaps += seq - seq0 - 1
            else:
                self.resets += 1
        self.last = (seq, stamp)

    def bad(self) -> None:
        self.malformed += 1

    def report(self) -> Rate:
        r = list(self.recv)
        rate = (len(r) - 1) / (r[-1] - r[0]) if len(r) >= 2 and r[-1] > r[0] else None
        p = list(self.periods)
        return Rate(
            count=self.count,
            malformed=self.malformed,
            gaps=self.gaps,
            resets=self.resets,
            rate=rate,
            period_mean=statistics.fmean(p) if p else None,
            period_min=min(p) if p else None,
            period_max=max(p) if p else None,
            period_std=statistics.pstdev(p) if p else None,
            periods=len(p),
        )


def _num(x: float | None, spec: str) -> str:
    return "–" if x is None else format(x, spec)


def format_rate(key: str, r: Rate, prefix: str = DEFAULT_PREFIX) -> str:
    """One ``hz`` line: rate (wall clock), stamp period, gaps, malformed."""
    return (
        f"{short_key(key, prefix)}: rate {_num(r.rate, '.3f')} Hz (wall, {r.count} msgs) | "
        f"stamp period mean {_num(r.period_mean, '.4f')} s min {_num(r.period_min, '.4f')} "
        f"max {_num(r.period_max, '.4f')} std {_num(r.period_std, '.5f')} "
        f"({r.periods} periods) | gaps {r.gaps} resets {r.resets} malformed {r.malformed}"
    )


# ---------------------------------------------------------------------------------------------
# what top sees
# ---------------------------------------------------------------------------------------------

#: poses remembered per robot for pairing commands with them (a command answers a recent one)
POSE_MEMORY = 256


@dataclass
class Observer:
    """Every sample under a prefix: per-key stats, pose→command latency, Events by source.

    ``sample(key, payload, t)`` takes the receive time ``t`` (s, any monotonic clock).  The
    latency of a Twist is its receive time minus that of the Pose whose seq is its
    ``pose_seq`` (same robot), both seen here: the controller's answer time plus one hop more
    than the pose took.  :meth:`interval` starts a new window of stats (events and latency
    samples are per interval too; seq bookkeeping carries over)."""

    prefix: str = DEFAULT_PREFIX
    window: int = 100
    stats: dict[str, KeyStats] = field(default_factory=dict)
    parsed: dict[str, ParsedKey] = field(default_factory=dict)
    #: cmd key -> latencies (s) in this interval
    latency: dict[str, list[float]] = field(default_factory=dict)
    #: (robot, source, kind) -> count, since the start
    events: Counter[tuple[str, str, str]] = field(default_factory=Counter)
    #: samples on keys that are no v1 data key
    stray: int = 0
    _poses: dict[str, OrderedDict[int, float]] = field(default_factory=dict)

    def sample(self, key: str, payload: bytes, t: float) -> None:
        res = decode_sample(key, payload, self.prefix)
        if isinstance(res, str):
            if key in self.parsed or self._data_key(key):
                self._stats(key).bad()
            else:
                self.stray += 1
            return
        pk, msg = res
        self.parsed[key] = pk
        self._stats(key).add(t, msg.seq, msg.stamp)
        if isinstance(msg, Pose):
            seen = self._poses.setdefault(pk.robot, OrderedDict())
            seen[msg.seq] = t
            seen.move_to_end(msg.seq)
            while len(seen) > POSE_MEMORY:
                seen.popitem(last=False)
        elif isinstance(msg, Twist):
            seen_by = self._poses.get(pk.robot)
            t_pose = seen_by.get(msg.pose_seq) if seen_by is not None else None
            if t_pose is not None and t >= t_pose:
                self.latency.setdefault(key, []).append(t - t_pose)
        elif isinstance(msg, Event):
            self.events[(pk.robot, msg.source, msg.kind)] += 1

    def _data_key(self, key: str) -> bool:
        try:
            self.parsed[key] = parse_key(key, self.prefix)
        except WireError:
            return False
        return True

    def _stats(self, key: str) -> KeyStats:
        s = self.stats.get(key)
        if s is None:
            s = self.stats[key] = KeyStats(self.window)
        return s

    def interval(self) -> None:
        """Forget this interval's rates and latencies (keep seqs, to count gaps across)."""
        for k, s in self.stats.items():
            fresh = KeyStats(self.window, gaps=s.gaps, resets=s.resets, last=s.last)
            self.stats[k] = fresh
        self.latency = {}


__all__ = [
    "KeyStats",
    "Observer",
    "Rate",
    "decode_sample",
    "format_message",
    "format_rate",
    "malformed_json",
    "message_json",
    "resolve_key",
    "short_key",
]
