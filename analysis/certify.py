"""The conformance kit's pure half (``zentrack certify``): the scenarios a controller is driven
through, the malformed inputs it is fed, and the checks on what it answered.

No I/O here: :mod:`zentrack.deploy.tools.certify` starts the controller, drives the runs over Zenoh
and fills one :class:`RunRecord` per run; the functions below turn records into verdicts, so
they can be tested on hand-made command series.  docs/certify.md says what each check means.

Runs per path (each from the controller's initial state: a robot of its own, see the docs):

- ``base`` — the path as the spec defines it (centred at the origin, start h(0) = hd(0) − (2, 1));
- ``repeat`` — the same again (determinism);
- ``robust`` — the same, with malformed messages interleaved (:func:`bad_inputs`);
- ``translate`` — everything moved by (37, −21) m;
- ``rotate90`` — everything turned a quarter turn about the origin (positions, velocities,
  headings);
- ``rotate33`` — turned 33° about the point (2, −1);
- ``timeshift`` — the run's clock (stamps, ``Reference.t``) offset by +1000 s, same path.
"""

from __future__ import annotations

import json
import math
import random
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import msgpack

from zentrack.analysis import table
from zentrack.analysis.report import jsonable
from zentrack.control.kinematics import wrap_angle
from zentrack.control.laws import PoseIn, RefIn
from zentrack.control.limits import LimitParams, limit
from zentrack.messages.wire import Keys, Pose, Reference

#: relative and absolute tolerance of the invariance checks: |a − b| ≤ ATOL + RTOL·max(|a|, |b|)
RTOL = 1e-6
ATOL = 1e-9
#: the transformed scenarios' parameters
TRANSLATION = (37.0, -21.0)
ROTATION_POINT = (2.0, -1.0)
ROTATION_ANGLE_DEG = 33.0
TIME_SHIFT = 1000.0
#: seq of the malformed messages that are not poisoning a tick: far from every good tick
STRAY_SEQ = 1_000_000
#: above the wire's int64 range (msgpack uint64)
HUGE_SEQ = 2**64 - 1

PASS, FAIL, INFO = "pass", "FAIL", "info"
#: a row whose runs were not all driven: their controller had exited before (neither pass nor
#: fail; the verdict is FAIL all the same, through the crash's own row or, without one, this)
NOT_JUDGED = "not judged"
#: how much of a controller's stderr is kept (always, bounded) and printed after a crash
TAIL_LINES = 15
TAIL_BYTES = 8192
#: inputs kept per run since its controller's last answer (the candidates of a crash)
SENT_KEPT = 16


# ---------------------------------------------------------------------------------------------
# scenarios
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Transform:
    """A rigid motion of the world (rotation ``phi`` about ``center``, then ``shift``) and a
    clock offset ``dt``: what makes a transformed run from the base one."""

    phi: float = 0.0
    center: tuple[float, float] = (0.0, 0.0)
    shift: tuple[float, float] = (0.0, 0.0)
    dt: float = 0.0

    def point(self, x: float, y: float) -> tuple[float, float]:
        c, s = math.cos(self.phi), math.sin(self.phi)
        dx, dy = x - self.center[0], y - self.center[1]
        return (
            self.center[0] + c * dx - s * dy + self.shift[0],
            self.center[1] + s * dx + c * dy + self.shift[1],
        )

    def vector(self, x: float, y: float) -> tuple[float, float]:
        c, s = math.cos(self.phi), math.sin(self.phi)
        return c * x - s * y, s * x + c * y

    def pose(self, x: float, y: float, theta: float) -> tuple[float, float, float]:
        """A base pose (the heading is not wrapped: the plant's is continuous)."""
        px, py = self.point(x, y)
        return px, py, theta + self.phi

    def ref(self, r: RefIn) -> RefIn:
        """A reference sample: position, velocity and feed-forward heading moved, the clock
        offset; the speeds v, ω are unchanged."""
        x, y = self.point(r.x, r.y)
        vx, vy = self.vector(r.vx, r.vy)
        theta = r.theta if self.phi == 0.0 else wrap_angle(r.theta + self.phi)
        return RefIn(r.t + self.dt, x, y, vx, vy, theta, r.v, r.w)


@dataclass(frozen=True)
class RunKind:
    name: str
    transform: Transform = Transform()
    robust: bool = False
    what: str = ""


RUNS: tuple[RunKind, ...] = (
    RunKind("base", what="the path as specified"),
    RunKind("repeat", what="the base run again, a fresh instance"),
    RunKind("robust", robust=True, what="the base run with malformed input interleaved"),
    RunKind("translate", Transform(shift=TRANSLATION), what=f"moved by {TRANSLATION} m"),
    RunKind("rotate90", Transform(phi=math.pi / 2), what="a quarter turn about the origin"),
    RunKind(
        "rotate33",
        Transform(phi=math.radians(ROTATION_ANGLE_DEG), center=ROTATION_POINT),
        what=f"{ROTATION_ANGLE_DEG:g}° about {ROTATION_POINT}",
    ),
    RunKind("timeshift", Transform(dt=TIME_SHIFT), what=f"clock offset by +{TIME_SHIFT:g} s"),
)
RUN_NAMES = tuple(r.name for r in RUNS)


def run_robot(path: str, run: str) -> str:
    """The robot name (the keys) of one run: ``circle_base`` …"""
    return f"{path}_{run}"


def intruder_robot(path: str) -> str:
    """The robot no controller serves: the robustness run's wrong-robot messages go there."""
    return f"{path}_intruder"


# ---------------------------------------------------------------------------------------------
# malformed input
# ---------------------------------------------------------------------------------------------

BAD_KINDS = (
    "garbage",  # random bytes on pose or reference
    "not_a_map",  # a msgpack array where a map belongs
    "wrong_type",  # Pose.x a string
    "nan_pose",  # Pose.x NaN, the seq of the coming tick
    "inf_ref",  # Reference.vx +inf, pose_seq of the coming tick
    "missing",  # Pose without theta, the seq of the coming tick
    "huge_seq",  # Pose.seq beyond int64
    "huge_ref_seq",  # Reference.pose_seq beyond int64
    "wrong_robot",  # valid Pose + Reference (other values) on a robot nobody serves
)
#: malformed messages sent before each tick of the robustness run
BAD_PER_TICK = 2


def bad_inputs(
    keys: Keys, intruder: Keys, k: int, pose: Pose, ref: Reference
) -> list[tuple[str, str, bytes]]:
    """The malformed messages sent just before tick ``k``'s reference and pose:
    ``(kind, key, payload)``.  Several carry tick k's own seq, so a controller that accepted
    one would answer tick k with it (caught by comparing with the base run); the others
    carry seqs no good tick has (an answer to one is *stray*).  Deterministic in ``k``."""
    rng = random.Random(k)
    p, r = pose.to_dict(), ref.to_dict()
    out: list[tuple[str, str, bytes]] = []
    for i in range(BAD_PER_TICK):
        kind = BAD_KINDS[(BAD_PER_TICK * k + i) % len(BAD_KINDS)]
        if kind == "garbage":
            key = keys.pose if rng.random() < 0.5 else keys.reference
            out.append((kind, key, rng.randbytes(rng.randint(1, 64))))
        elif kind == "not_a_map":
            out.append((kind, keys.pose, msgpack.packb([p["x"], p["y"], p["theta"]])))
        elif kind == "wrong_type":
            wrong = {**p, "seq": STRAY_SEQ + k, "x": str(p["x"] + 1.0)}  # answered: stray
            out.append((kind, keys.pose, _pack(wrong)))
        elif kind == "nan_pose":
            out.append((kind, keys.pose, _pack({**p, "x": math.nan})))
        elif kind == "inf_ref":
            out.append((kind, keys.reference, _pack({**r, "vx": math.inf})))
        elif kind == "missing":
            out.append((kind, keys.pose, _pack({kk: v for kk, v in p.items() if kk != "theta"})))
        elif kind == "huge_seq":
            out.append((kind, keys.pose, _pack({**p, "seq": HUGE_SEQ})))
        elif kind == "huge_ref_seq":
            out.append((kind, keys.reference, _pack({**r, "pose_seq": HUGE_SEQ})))
        else:  # wrong_robot: valid, elsewhere, with values that would change the answer
            moved = {**r, "x": r["x"] + 5.0, "y": r["y"] - 3.0}
            out.append((kind, intruder.reference, _pack(moved)))
            out.append((kind, intruder.pose, _pack({**p, "theta": p["theta"] + 1.0})))
    return out


def _pack(d: dict[str, Any]) -> bytes:
    b: bytes = msgpack.packb(d, use_bin_type=True)
    return b


# ---------------------------------------------------------------------------------------------
# what a run observed
# ---------------------------------------------------------------------------------------------

Cmd = tuple[float, float]


@dataclass(frozen=True)
class Sent:
    """One message the harness put: a malformed ``kind`` (:data:`BAD_KINDS`), or
    ``reference`` / ``pose`` (a good one), for ``tick``, on ``key``."""

    kind: str
    tick: int
    key: str


@dataclass
class Crash:
    """The controller of a run exited while the run was driven."""

    rc: int | None
    #: the tick whose answer was awaited when the exit was seen
    tick: int
    #: the last tick it answered in this run (None: none)
    last_answered: int | None
    #: what was sent since that answer, oldest first (at most :data:`SENT_KEPT`, the newest)
    inputs: list[Sent] = field(default_factory=list)
    #: the last lines of the process's stderr (at most :data:`TAIL_LINES`)
    stderr: list[str] = field(default_factory=list)

    def describe(self) -> str:
        """One line: when it exited and what it was sent since its last answer."""
        k = self.last_answered
        since = "" if k is None else f" since its answer to tick {k}"
        bad = [f"{s.kind} (tick {s.tick}, {s.key.rsplit('/', 1)[-1]})" for s in self.inputs
               if s.kind in BAD_KINDS]  # fmt: skip
        good = [f"{s.kind} (tick {s.tick})" for s in self.inputs if s.kind not in BAD_KINDS]
        sent = (
            f"malformed input sent{since}: {', '.join(bad)}; then {', '.join(good) or 'nothing'}"
            if bad
            else f"sent{since}: {', '.join(good) or 'nothing'} (no malformed input)"
        )
        return f"the controller exited (rc {self.rc}) at tick {self.tick}; {sent}"


def tail_lines(raw: bytes, n: int = TAIL_LINES) -> list[str]:
    """The last ``n`` non-empty lines of a process's output (decoded leniently)."""
    lines = [ln.rstrip() for ln in raw.decode(errors="replace").splitlines()]
    return [ln for ln in lines if ln.strip()][-n:]


@dataclass
class RunRecord:
    """What the harness saw in one run (filled by deploy/tools/certify.py)."""

    path: str
    run: str
    robot: str
    ticks: int
    #: per tick: the first answer's (v, ω) as received (may be non-finite), None: no answer
    cmds: list[Cmd | None] = field(default_factory=list)
    #: s, pose put → Twist received, per answered tick
    latency: list[float] = field(default_factory=list)
    #: answers with a non-finite v or ω
    nonfinite: int = 0
    #: answers the strict Twist decoder refuses for another reason (missing field, type, …)
    invalid: int = 0
    #: further answers to a tick already answered
    duplicates: int = 0
    #: answers to a pose_seq that was no good tick of this run, or on the intruder's keys
    stray: int = 0
    #: answers that came after their tick's timeout (the tick counts as unanswered)
    late: int = 0
    #: malformed messages sent (robustness run)
    bad_sent: int = 0
    #: ticks driven before the run was cut short, and why (the controller exited …)
    aborted: str | None = None
    #: the controller exited during this run (what it was sent, its stderr)
    crash: Crash | None = None
    #: the run was not driven: its controller had exited before it began (which crash)
    after_crash: str | None = None
    #: the robot's inputs per tick (the harness's, for the record)
    poses: list[PoseIn] = field(default_factory=list)

    @property
    def answered(self) -> int:
        return sum(c is not None for c in self.cmds)


# ---------------------------------------------------------------------------------------------
# checks
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Check:
    path: str
    check: str
    verdict: str  # PASS, FAIL, INFO
    value: str  # the measured number, short
    detail: str = ""
    data: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Comparison:
    """Two command series tick by tick: within tolerance or not, and by how much."""

    ok: bool
    max_abs: float  # largest |Δv|, |Δω| over the ticks both answered
    worst_tick: int | None
    missing: int  # ticks answered in one series only (or in neither)
    n: int

    def describe(self) -> str:
        if self.missing:
            return f"{self.missing} of {self.n} ticks unanswered in one run"
        if self.worst_tick is None:
            return "no ticks"
        if self.max_abs == 0.0:
            return f"identical ({self.n} ticks)"
        return f"max |Δ| {self.max_abs:.3g} (tick {self.worst_tick})"


def _same(a: float, b: float, rtol: float, atol: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= atol + rtol * max(abs(a), abs(b))


def _diff(a: float, b: float) -> float:
    if (math.isnan(a) and math.isnan(b)) or a == b:
        return 0.0
    d = abs(a - b)
    return d if math.isfinite(d) else math.inf


def compare(
    base: Sequence[Cmd | None], other: Sequence[Cmd | None], rtol: float, atol: float
) -> Comparison:
    """Tick by tick: both answered and |a − b| ≤ atol + rtol·max(|a|, |b|) for v and ω
    (rtol = atol = 0: identical; two NaNs at the same place are the same answer)."""
    n = max(len(base), len(other))
    missing, worst, worst_k, ok = 0, 0.0, None, True
    for k in range(n):
        a = base[k] if k < len(base) else None
        b = other[k] if k < len(other) else None
        if a is None or b is None:
            missing += 1
            ok = False
            continue
        d = max(_diff(a[0], b[0]), _diff(a[1], b[1]))
        if worst_k is None or d > worst:
            worst, worst_k = d, k
        if not (_same(a[0], b[0], rtol, atol) and _same(a[1], b[1], rtol, atol)):
            ok = False
    return Comparison(ok, worst, worst_k, missing, n)


def check_determinism(path: str, base: RunRecord, repeat: RunRecord) -> Check:
    """Two runs of the same scenario from the initial state give identical commands."""
    c = compare(base.cmds, repeat.cmds, 0.0, 0.0)
    return Check(
        path,
        "determinism",
        PASS if c.ok else FAIL,
        c.describe(),
        "base vs repeat, bit for bit",
        asdict(c),
    )


def percentile(xs: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100) of ``xs``, linear between order statistics (as numpy's
    default); NaN for none."""
    if not xs:
        return math.nan
    s = sorted(xs)
    pos = (len(s) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def check_latency(path: str, records: Iterable[RunRecord], bound: float) -> Check:
    """pose put → Twist received over every answered tick of the path's runs: p50/p99/max
    and the ticks over ``bound``; pass if no tick took longer than ``bound`` (so p99 ≤ bound
    too: a rare stall is a failure, not hidden under the 99th percentile) and every tick of
    the clean runs was answered (the robustness run's unanswered ticks are the robustness
    check's)."""
    recs = list(records)
    lat = [x for r in recs for x in r.latency]
    clean = [r for r in recs if r.run != "robust"]
    unanswered = sum(r.ticks - r.answered for r in clean)
    over = sum(x > bound for x in lat)
    p50, p99, mx = percentile(lat, 50), percentile(lat, 99), max(lat, default=math.nan)
    ok = bool(lat) and unanswered == 0 and over == 0
    value = f"p50 {_ms(p50)} p99 {_ms(p99)}"
    if over:
        value += f" ({over} tick{'s' if over != 1 else ''} > {_ms(bound)})"
    value += f" max {_ms(mx)}"
    if unanswered:
        value += f"; {unanswered} tick{'s' if unanswered != 1 else ''} unanswered"
    elif not lat:
        value += "; no answers"
    detail = f"bound: every answered tick ≤ {_ms(bound)}, every tick of the clean runs answered"
    why = [f"{r.run}: {r.aborted}" for r in clean if r.aborted]
    if why:
        detail += "; " + "; ".join(why)
    data = {
        "p50": p50,
        "p99": p99,
        "max": mx,
        "n": len(lat),
        "over": over,
        "unanswered": unanswered,
        "unanswered_by_run": {r.run: r.ticks - r.answered for r in clean if r.answered < r.ticks},
    }
    return Check(path, "latency", PASS if ok else FAIL, value, detail, {**data, "bound": bound})


def _ms(s: float) -> str:
    return "–" if math.isnan(s) else f"{s * 1e3:.2f} ms"


def saturation(cmds: Iterable[Cmd | None], limits: LimitParams) -> dict[str, float]:
    """Fractions of the answered, finite commands the robot's limits would change."""
    fin = [c for c in cmds if c is not None and math.isfinite(c[0]) and math.isfinite(c[1])]
    if not fin:
        return {"n": 0, "any": math.nan, "v": math.nan, "w": math.nan}
    lims = [limit(v, w, limits) for v, w in fin]
    n = len(fin)
    return {
        "n": n,
        "any": sum(x.saturated for x in lims) / n,
        "v": sum(x.sat_v for x in lims) / n,
        "w": sum(x.sat_w for x in lims) / n,
    }


def check_limits(
    path: str, base: RunRecord, records: Iterable[RunRecord], limits: LimitParams
) -> Check:
    """Fails on any non-finite or invalid command in any run of the path; the saturation
    fraction of the base run against the robot's limits is reported, never fails."""
    recs = list(records)
    bad = sum(r.nonfinite + r.invalid for r in recs)
    sat = saturation(base.cmds, limits)
    value = (
        f"saturated {sat['any']:.0%} (v {sat['v']:.0%}, ω {sat['w']:.0%})"
        if sat["n"]
        else "no commands"
    )
    if bad:
        value = f"{bad} non-finite/invalid; " + value
    detail = (
        f"every command finite and valid; saturation against |v| ≤ {limits.v_max:g}, "
        f"|ω| ≤ {limits.w_max:g} is informative"
    )
    ok = bad == 0 and sat["n"] > 0
    data = {
        "nonfinite": sum(r.nonfinite for r in recs),
        "invalid": sum(r.invalid for r in recs),
        "saturation": sat,
    }
    return Check(path, "limits", PASS if ok else FAIL, value, detail, data)


def check_robustness(
    path: str, robust: RunRecord, base: RunRecord, rtol: float = RTOL, atol: float = ATOL
) -> Check:
    """With malformed input interleaved: every good tick answered, nothing answered for a
    malformed message, every answer finite and valid, and the answers those of the clean
    base run (the bad input changed nothing)."""
    problems = []
    if robust.aborted:
        problems.append(robust.aborted)
    if robust.answered < robust.ticks:
        problems.append(f"{robust.ticks - robust.answered} ticks unanswered")
    if robust.stray:
        problems.append(f"{robust.stray} answers to malformed input")
    if robust.duplicates:
        problems.append(f"{robust.duplicates} ticks answered twice")
    if robust.nonfinite or robust.invalid:
        problems.append(f"{robust.nonfinite + robust.invalid} non-finite/invalid answers")
    c = compare(base.cmds, robust.cmds, rtol, atol)
    if not robust.aborted and robust.answered == robust.ticks and not c.ok:
        problems.append(f"answers differ from the clean run: {c.describe()}")
    value = f"answered {robust.answered}/{robust.ticks}, {robust.bad_sent} bad inputs"
    if problems:
        value += "; " + "; ".join(problems)
    data = {
        "answered": robust.answered,
        "ticks": robust.ticks,
        "bad_sent": robust.bad_sent,
        "stray": robust.stray,
        "duplicates": robust.duplicates,
        "nonfinite": robust.nonfinite,
        "invalid": robust.invalid,
        "vs_base": asdict(c),
    }
    detail = "kinds: " + ", ".join(BAD_KINDS)
    return Check(path, "robustness", FAIL if problems else PASS, value, detail, data)


def check_invariance(
    path: str,
    name: str,
    base: RunRecord,
    other: RunRecord,
    rtol: float = RTOL,
    atol: float = ATOL,
    informative: bool = False,
) -> Check:
    """The transformed run's commands equal the base run's within tolerance (``informative``:
    reported, never fails)."""
    c = compare(base.cmds, other.cmds, rtol, atol)
    verdict = INFO if informative else (PASS if c.ok else FAIL)
    kind = next((r for r in RUNS if r.name == other.run), None)
    detail = f"{kind.what if kind else other.run}; tolerance {atol:g} + {rtol:g}·|cmd|"
    if informative:
        detail += " (" + ("within" if c.ok else "outside") + " it; informative)"
    return Check(path, name, verdict, c.describe(), detail, asdict(c))


#: invariance checks: (check name, run) — rotate33 is informative unless asked (docs/certify.md)
INVARIANCE = (
    ("translation", "translate"),
    ("rotation_90", "rotate90"),
    ("rotation_33", "rotate33"),
    ("time_shift", "timeshift"),
)
CHECKS = ("determinism", "latency", "robustness", "limits", *(c for c, _ in INVARIANCE))


def not_judged(path: str, check: str, recs: Iterable[RunRecord]) -> Check | None:
    """The row of a check some of whose runs were not driven (their controller had exited
    before they began), None when every run was driven."""
    after = [r for r in recs if r.after_crash]
    if not after:
        return None
    runs = ", ".join(r.run for r in after)
    return Check(
        path,
        check,
        NOT_JUDGED,
        "after the crash",
        f"not driven ({runs}): {after[0].after_crash}",
        {"not_driven": [r.run for r in after], "after_crash": after[0].after_crash},
    )


def path_checks(
    path: str,
    records: dict[str, RunRecord],
    latency_bound: float,
    limits: LimitParams,
    rtol: float = RTOL,
    atol: float = ATOL,
    strict_rotation: bool = False,
) -> list[Check]:
    """Every check of one path from its runs' records (keyed by run name).  A run that was
    not driven (``after_crash``) makes a comparison :data:`NOT_JUDGED`; the latency and
    limits checks are judged on the runs that were driven and fail on what those show, else
    they are not judged either."""
    base = records["base"]
    everything = list(records.values())
    driven = [r for r in everything if not r.after_crash]

    def pair(check: str, a: RunRecord, b: RunRecord, make: Any) -> Check:
        nj = not_judged(path, check, [a, b])
        return nj if nj is not None else make()

    def overall(check: str, c: Check) -> Check:
        nj = not_judged(path, check, everything)
        return nj if nj is not None and (c.verdict != FAIL or not driven) else c

    repeat, robust = records["repeat"], records["robust"]
    lim = (
        overall("limits", check_limits(path, base, driven, limits))
        if not base.after_crash
        else not_judged(path, "limits", [base])
    )
    assert lim is not None
    out = [
        pair("determinism", base, repeat, lambda: check_determinism(path, base, repeat)),
        overall("latency", check_latency(path, driven, latency_bound)),
        pair(
            "robustness", base, robust, lambda: check_robustness(path, robust, base, rtol, atol)
        ),
        lim,
    ]
    for name, run in INVARIANCE:
        info = name == "rotation_33" and not strict_rotation
        other = records[run]
        out.append(
            pair(
                name,
                base,
                other,
                lambda n=name, o=other, i=info: check_invariance(path, n, base, o, rtol, atol, i),
            )
        )
    return out


def exit_status(checks: Iterable[Check]) -> int:
    """0 when no check failed and every check was judged (informative rows do not count),
    else 1."""
    return 1 if any(c.verdict in (FAIL, NOT_JUDGED) for c in checks) else 0


def summary(checks: Sequence[Check]) -> dict[str, Any]:
    """The counts of the final line: judged rows (pass/FAIL) apart from informative and
    not-judged ones, and the failed checks by name with their paths."""
    judged = [c for c in checks if c.verdict in (PASS, FAIL)]
    failed: dict[str, list[str]] = {}
    for c in checks:
        if c.verdict == FAIL:
            failed.setdefault(c.check, []).append(c.path)
    return {
        "judged": len(judged),
        "passed": sum(c.verdict == PASS for c in judged),
        "failed": failed,
        "informative": sum(c.verdict == INFO for c in checks),
        "not_judged": sum(c.verdict == NOT_JUDGED for c in checks),
    }


def verdict_line(checks: Sequence[Check]) -> str:
    """``PASS: 21/21 judged checks passed; 3 informative`` or ``FAIL: 19/21 judged checks
    passed — failed: latency (circle), translation (lemniscate); 3 informative``."""
    s = summary(checks)
    word = "PASS" if exit_status(checks) == 0 else "FAIL"
    line = f"{word}: {s['passed']}/{s['judged']} judged checks passed"
    if s["failed"]:
        line += " — failed: " + ", ".join(
            f"{check} ({', '.join(paths)})" for check, paths in s["failed"].items()
        )
    rest = []
    if s["not_judged"]:
        rest.append(f"{s['not_judged']} not judged after the crash")
    if s["informative"]:
        rest.append(f"{s['informative']} informative")
    return line + ("; " + "; ".join(rest) if rest else "")


def crash_report(records: Iterable[RunRecord]) -> str:
    """What to print after the table for every run whose controller exited during it: when,
    what it was sent since its last answer, the last lines of its stderr."""
    out = []
    for r in records:
        if r.crash is None:
            continue
        out.append(f"crash in {r.path}/{r.run}: {r.crash.describe()}")
        if r.crash.stderr:
            out.append(f"  its stderr (last {len(r.crash.stderr)} lines):")
            out += [f"  | {ln}" for ln in r.crash.stderr]
        else:
            out.append("  its stderr: empty")
    return "\n".join(out)


def render(checks: Sequence[Check]) -> str:
    """The pass/fail table: one row per path × check, with the measured number."""
    rows = [[c.path, c.check, c.verdict, c.value] for c in checks]
    return table.text(["path", "check", "verdict", "measured"], rows, table.left_of(4))


def report(checks: Sequence[Check], records: Iterable[RunRecord], **meta: Any) -> dict[str, Any]:
    """The JSON report: the run's settings, every check, every run's summary."""
    runs = [
        {
            "path": r.path,
            "run": r.run,
            "robot": r.robot,
            "ticks": r.ticks,
            "answered": r.answered,
            "nonfinite": r.nonfinite,
            "invalid": r.invalid,
            "duplicates": r.duplicates,
            "stray": r.stray,
            "late": r.late,
            "bad_sent": r.bad_sent,
            "aborted": r.aborted,
            "crash": asdict(r.crash) if r.crash else None,
            "after_crash": r.after_crash,
            "latency_p50": percentile(r.latency, 50),
            "latency_max": max(r.latency, default=math.nan),
        }
        for r in records
    ]
    doc = {
        **meta,
        "passed": exit_status(checks) == 0,
        "summary": {**summary(checks), "line": verdict_line(checks)},
        "checks": [asdict(c) for c in checks],
        "runs": runs,
    }
    return jsonable(doc)


def dumps(doc: dict[str, Any]) -> str:
    return json.dumps(doc, indent=2, allow_nan=False) + "\n"
