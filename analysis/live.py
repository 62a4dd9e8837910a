"""Introspection of a live run, pure: what ``zentrack echo`` / ``hz`` / ``top`` compute from the
samples they receive (made-up times and messages in the tests; the Zenoh session, ``/proc``
and the clock are the shell's, ``deploy/introspect.py``).

- :func:`resolve_key` / :func:`short_key`: ``r1/pose`` ↔ ``zentrack/r1/pose`` (through
  ``messages/wire.py``); :func:`format_message` / :func:`message_json`: one line per message.
- :class:`KeyStats`: one key's rate (receive times, wall clock) and period from the messages'
  own stamps (min/mean/max/std over a window, between consecutive seqs), seq gaps and resets,
  malformed samples — ``ros2 topic hz`` with the stamps it lacks.
- :class:`Observer`: every sample of a prefix decoded with its key's wire type, per-key
  stats, pose→command latency per controller (a Twist's ``pose_seq`` names the Pose it
  answers: the two receive times), Events counted by source and kind.
- :func:`components` / :func:`top_table`: one row per component — the launcher's run folder
  (``result.json``: label, kind, robots, pid, restarts) joined with the liveliness tokens
  seen, the keys each publishes, CPU and RSS from ``/proc`` texts (:func:`parse_stat`,
  :func:`parse_status`).
"""

from __future__ import annotations

import json
import statistics
from collections import Counter, OrderedDict, deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from zentrack.analysis.table import left_at, text
from zentrack.messages.wire import (
    DEFAULT_PREFIX,
    TOPIC_APPLIED,
    TOPIC_CMD,
    TOPIC_EVENT,
    TOPIC_POSE,
    TOPIC_REFERENCE,
    TOPIC_STATE,
    AliveKey,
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


# ---------------------------------------------------------------------------------------------
# processes (/proc texts) and components
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ProcSample:
    """One reading of a process: its state letter, CPU time (clock ticks: user + system) and
    resident memory (kB)."""

    state: str
    ticks: int
    rss_kb: int | None

    @property
    def running(self) -> bool:
        return self.state not in ("Z", "X")


def parse_stat(stat: str) -> tuple[str, int]:
    """``/proc/<pid>/stat`` → (state, utime + stime).  The command name (field 2) is in
    parentheses and may hold spaces or parentheses itself: split after the last ``)``."""
    rest = stat[stat.rindex(")") + 2 :].split()
    # rest[0] is field 3 (state); utime and stime are fields 14 and 15
    return rest[0], int(rest[11]) + int(rest[12])


def parse_status(status: str) -> int | None:
    """``/proc/<pid>/status`` → VmRSS in kB (None for a process without memory: a zombie)."""
    for line in status.splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return None


def cpu_percent(a: ProcSample, b: ProcSample, dt: float, clk_tck: int) -> float | None:
    """CPU use between two readings ``dt`` seconds apart, % of one core."""
    if dt <= 0 or b.ticks < a.ticks:
        return None
    return 100.0 * (b.ticks - a.ticks) / clk_tck / dt


#: kinds of component that declare a liveliness token (the router has none)
TOKEN_KINDS = ("logger", "launcher", "trajectory", "controller", "sim", "bridge")
#: which kinds publish a per-robot topic (events: the robot's, and everyone's ``done``)
PUBLISHERS = {
    TOPIC_POSE: ("sim", "bridge"),
    TOPIC_APPLIED: ("sim", "bridge"),
    TOPIC_EVENT: ("sim", "bridge"),
    TOPIC_REFERENCE: ("trajectory",),
    TOPIC_CMD: ("controller",),
    TOPIC_STATE: ("controller",),
}


@dataclass
class Component:
    """One row of ``top``: a child of the launcher (``result.json``) or a token seen alone."""

    label: str
    kind: str
    robots: tuple[str, ...] = ()
    #: a controller's name (the chunk of its keys); else None
    name: str | None = None
    pid: int | None = None
    restarts: int | None = None
    #: from result.json: its exit status once it exited, or why it failed
    rc: int | None = None
    failed: str | None = None
    tokens: int = 0  # tokens seen (one per robot it serves)

    def token_matches(self, a: AliveKey) -> bool:
        if a.component != self.kind:
            return False
        if a.robot is None:
            return not self.robots and (a.name == self.label or self.name in (None, a.name))
        return a.robot in self.robots and (self.kind != "controller" or a.name == self.name)

    def publishes(self, pk: ParsedKey) -> bool:
        kinds = PUBLISHERS.get(pk.topic, ())
        if self.kind not in kinds or pk.robot not in self.robots:
            return False
        return self.kind != "controller" or pk.controller == self.name

    def emits(self, robot: str, source: str) -> bool:
        """An Event's ``source`` is ``<component>/<name>`` (the chunks of its token)."""
        comp, _, name = source.partition("/")
        if comp != self.kind:
            return False
        if not self.robots:
            return name == self.label or name == self.name
        return robot in self.robots and (self.kind != "controller" or name == self.name)


def components_of_result(result: dict[str, Any]) -> list[Component]:
    """The children of a launcher's ``result.json`` (docs/runtime.md), one per label."""
    out: dict[str, Component] = {}
    for c in result.get("children") or []:
        if not isinstance(c, dict) or not isinstance(c.get("label"), str):
            continue
        label, kind = c["label"], str(c.get("kind", ""))
        robots = tuple(str(r) for r in c.get("robots") or ([c["robot"]] if c.get("robot") else []))
        name = label.rsplit("/", 1)[-1] if kind == "controller" else None
        if not robots and kind in ("logger", "launcher"):
            name = label
        pid = c.get("pid") if isinstance(c.get("pid"), int) and not c.get("remote") else None
        out[label] = Component(
            label, kind, robots, name, pid, c.get("restarts"), c.get("rc"), c.get("failed")
        )
    return list(out.values())


def label_of_token(a: AliveKey) -> str:
    """The launcher's label for the component of a token (``r1/a``, ``r1/sim``, ``logger``)."""
    if a.robot is None:
        return (
            a.name
            if a.name == a.component or a.component == "logger"
            else f"{a.component}/{a.name}"
        )
    tail = a.name if a.component == "controller" else a.component
    return f"{a.robot}/{tail}"


def components(children: Sequence[Component], tokens: Iterable[AliveKey]) -> list[Component]:
    """The run's components: the children given, and one more per token no child claims.
    Counts each component's tokens."""
    comps = [Component(**c.__dict__) for c in children]
    for c in comps:
        c.tokens = 0
    for a in sorted(set(tokens), key=lambda x: (x.robot or "", x.component, x.name)):
        owner = next((c for c in comps if c.token_matches(a)), None)
        if owner is None:
            robots = (a.robot,) if a.robot else ()
            name = a.name if a.component == "controller" or a.robot is None else None
            owner = Component(label_of_token(a), a.component, robots, name)
            comps.append(owner)
        owner.tokens += 1
    return comps


def alive_cell(c: Component, proc: ProcSample | None) -> str:
    """``yes`` when every token it should have is there (one per robot; the router, which has
    none, when its process runs), ``k/n`` when some are, ``no`` when none."""
    if c.kind not in TOKEN_KINDS:
        if proc is None:
            return "?" if c.pid is None else "no"
        return "yes" if proc.running else "no"
    need = max(1, len(c.robots))
    if c.tokens >= need:
        return "yes"
    return f"{c.tokens}/{need}" if c.tokens else "no"


@dataclass(frozen=True)
class ProcUse:
    cpu: float | None  # % of one core over the interval
    rss_kb: int | None
    running: bool


def proc_use(a: ProcSample | None, b: ProcSample | None, dt: float, clk_tck: int) -> ProcUse | None:
    if b is None:
        return None
    cpu = cpu_percent(a, b, dt, clk_tck) if a is not None else None
    return ProcUse(cpu, b.rss_kb, b.running)


TOP_HEAD = (
    "component",
    "alive",
    "key",
    "Hz",
    "stamp Hz",
    "gaps",
    "bad",
    "pose→cmd ms",
    "events",
    "cpu %",
    "rss MB",
    "restarts",
)
UNATTRIBUTED = "(other)"


def _latency_ms(xs: list[float]) -> dict[str, float] | None:
    """Median and max (ms) of an interval's pose→command latencies."""
    if not xs:
        return None
    return {"median": statistics.median(xs) * 1e3, "max": max(xs) * 1e3, "n": len(xs)}


def _ms(lat: dict[str, float] | None) -> str:
    return "–" if lat is None else f"{lat['median']:.1f} / {lat['max']:.1f}"


def top_rows(
    comps: Sequence[Component],
    obs: Observer,
    elapsed: float,
    procs: dict[str, ProcUse | None],
    alive: dict[str, str],
) -> list[dict[str, Any]]:
    """One dict per component (``--json``): its cells, and one entry per key it publishes."""
    owned: dict[str, list[str]] = {c.label: [] for c in comps}
    other: list[str] = []
    for key in sorted(obs.stats):
        pk = obs.parsed.get(key)
        owner = next((c for c in comps if pk is not None and c.publishes(pk)), None)
        (owned[owner.label] if owner else other).append(key)
    rows = []
    pseudo = [Component(UNATTRIBUTED, "")] if other or obs.stray else []
    for c in [*comps, *pseudo]:
        keys = owned.get(c.label, other if c.label == UNATTRIBUTED else [])
        ev: Counter[str] = Counter()
        for (robot, source, kind), n in obs.events.items():
            if c.emits(robot, source):
                ev[kind] += n
        pu = procs.get(c.label)
        krows = []
        for key in keys:
            r = obs.stats[key].report()
            lat = obs.latency.get(key, [])
            krows.append(
                {
                    "key": key,
                    "count": r.count,
                    "hz": r.count / elapsed if elapsed > 0 else None,
                    "stamp_hz": r.stamp_hz,
                    "gaps": r.gaps,
                    "malformed": r.malformed,
                    "latency_ms": _latency_ms(lat),
                }
            )
        rows.append(
            {
                "label": c.label,
                "kind": c.kind,
                "alive": alive.get(c.label, "?"),
                "pid": c.pid,
                "cpu": pu.cpu if pu else None,
                "rss_kb": pu.rss_kb if pu else None,
                "restarts": c.restarts,
                "rc": c.rc,
                "failed": c.failed,
                "events": dict(ev),
                "stray": obs.stray if c.label == UNATTRIBUTED else 0,
                "keys": krows,
            }
        )
    return rows


def top_table(rows: Sequence[dict[str, Any]], prefix: str = DEFAULT_PREFIX) -> str:
    """The table: a line per component, then a line per further key it publishes."""
    out: list[list[str]] = []
    for r in rows:
        ev = " ".join(f"{k} {n}" for k, n in sorted(r["events"].items())) or "–"
        if r["stray"]:
            ev = f"{ev} stray {r['stray']}" if ev != "–" else f"stray {r['stray']}"
        head = [
            r["label"],
            r["alive"],
            "",
            "",
            "",
            "",
            "",
            "",
            ev,
            _num(r["cpu"], ".1f"),
            "–" if r["rss_kb"] is None else f"{r['rss_kb'] / 1024:.1f}",
            "–" if r["restarts"] is None else str(r["restarts"]),
        ]
        keys = r["keys"] or [None]
        for i, k in enumerate(keys):
            line = head if i == 0 else [""] * len(TOP_HEAD)
            if k is not None:
                line[2:8] = [
                    short_key(k["key"], prefix),
                    _num(k["hz"], ".1f"),
                    _num(k["stamp_hz"], ".1f"),
                    str(k["gaps"]),
                    str(k["malformed"]),
                    _ms(k["latency_ms"]),
                ]
            out.append(line)
    return text(TOP_HEAD, out, left_at({0, 1, 2, 8}))


def top_json(rows: Sequence[dict[str, Any]], elapsed: float) -> str:
    return json.dumps({"interval_s": elapsed, "components": list(rows)})


__all__ = [
    "Component",
    "KeyStats",
    "Observer",
    "ProcSample",
    "ProcUse",
    "Rate",
    "alive_cell",
    "components",
    "components_of_result",
    "cpu_percent",
    "decode_sample",
    "format_message",
    "format_rate",
    "malformed_json",
    "message_json",
    "parse_stat",
    "parse_status",
    "proc_use",
    "resolve_key",
    "short_key",
    "top_json",
    "top_rows",
    "top_table",
]
