"""``zentrack top``'s table, pure: the launcher's run folder (``result.json``: label, kind,
robots, pid, restarts) joined with the liveliness tokens seen, the keys each component publishes
(:class:`~zentrack.analysis.live.Observer`), CPU and RSS from ``/proc`` texts
(:func:`parse_stat`, :func:`parse_status`; the shell reads them, ``deploy/tools/introspect.py``).
"""

from __future__ import annotations

import json
import statistics
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from zentrack.analysis.live import Observer, _num, short_key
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
    ParsedKey,
)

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
    "ProcSample",
    "ProcUse",
    "alive_cell",
    "components",
    "components_of_result",
    "cpu_percent",
    "parse_stat",
    "parse_status",
    "proc_use",
    "top_json",
    "top_rows",
    "top_table",
]
