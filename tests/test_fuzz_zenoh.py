"""Bad input through real Zenoh: every subscriber of every component, while the components run.

One realtime robot (router, logger, trajectory, two controllers, sim: real processes on a
loopback router) is fed, key by key, with inputs hypothesis generates in batches plus
hand-made ones: random bytes, truncated msgpack, wrong types, missing and extra fields,
NaN/±inf/1e308, huge strings and maps, deep nesting, out-of-range integers, seq out of order,
stamps far in the past and future, wildcard keys and keys that do not parse.

| subscriber | key(s) fuzzed |
|---|---|
| trajectory, controllers: ``pose`` | ``zentrack/r1/pose`` |
| controllers: ``reference`` | ``zentrack/r1/reference`` |
| sim: ``cmd/*`` | ``cmd/ghost`` (selected then), ``cmd/fixed``, other names, bad names |
| sim: ``select`` | ``zentrack/r1/select`` |
| logger: ``zentrack/**`` | all of the above, other robots' keys, unknown topics, wildcards |

A ledger records every put and, for every subscriber whose key expression it reaches, whether
that subscriber must reject it (the oracle is the wire contract's own strict decoder, plus the
component's documented extra rules).  Then:

- zero crashes: every process answers a final valid marker per subscriber, then exits 0 on
  SIGINT with its summary;
- nothing out of limits reached the actuator: every Applied the sim published (all of them are
  in the MCAP: the logger's count equals the sim's) is finite, |v| ≤ v_max, |ω| ≤ w_max, and
  (the scenario enables acceleration limits) changes from the one before by ≤ dv·T, dω·T;
- every rejection counted, exactly: each component's ``rejected`` per key == the ledger's
  count of inputs it had to reject on that key; the logger's ``malformed``/``unparsed`` per key
  == the ledger's; ``received`` ≥ what was sent (== on keys only the fuzzer uses);
- rejection logs rate-limited: at most one "dropped sample" line per second per process.

Plus the start-up checks: a bad scenario file or bad CLI flag of a component fails at start
(exit 2) with a message that names the field or flag.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zenoh
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from zentrack.components.common import parse_summaries
from zentrack.components.node import LivenessWatch
from zentrack.messages.logfile import stamp_seq
from zentrack.messages.wire import (
    NAME_RE,
    Applied,
    ControllerState,
    Event,
    Keys,
    Pose,
    Reference,
    Select,
    Twist,
    WireError,
    alive_all,
    decode,
    encode,
    event_source,
    parse_key,
    run_alive,
)

pytestmark = pytest.mark.integration

#: inputs per fuzzed key family: hypothesis batches (BATCHES x BATCH) + the hand-made cases
BATCH = 50
BATCHES = int(os.environ.get("ZENTRACK_FUZZ_BATCHES", "22"))
MIN_PER_SUBSCRIBER = 1000

PREFIX = "zentrack"
K = Keys("r1", PREFIX)
SCENARIO = """
name = "fuzz"
duration = 900.0
timing = "realtime"

[[robots]]
name = "r1"
selected = "fixed"
trajectory = { shape = "circle" }
# acceleration limits on (a Pioneer's defaults): the fuzzed commands meet both kinds of limit
safety = { accel = {} }
[[robots.controllers]]
name = "fixed"
law = "fixed"
[[robots.controllers]]
name = "mit"
law = "mit"
"""
CONTROLLERS = ("fixed", "mit")
#: a controller the test itself plays (its token, its cmd key): selected during the cmd fuzz
GHOST = "ghost"
BLOCK = zenoh.CongestionControl.BLOCK


# ---------------------------------------------------------------------------------------------
# the ledger: what was put, and what each subscriber must have received and rejected
# ---------------------------------------------------------------------------------------------


def _decodes(cls: type, payload: bytes) -> Any | None:
    try:
        return decode(cls, payload)
    except WireError:
        return None


def _concrete(key: str) -> bool:
    """Every chunk of a v1 data key is a valid name: wildcards and bad names are rejected."""
    return all(NAME_RE.match(c) for c in key.split("/"))


def pose_ok(key: str, payload: bytes) -> bool:
    return _concrete(key) and _decodes(Pose, payload) is not None


def reference_ok(key: str, payload: bytes) -> bool:
    """The controller also rejects a Reference without ``pose_seq`` (it cannot pair it)."""
    ref = _decodes(Reference, payload)
    return _concrete(key) and ref is not None and ref.pose_seq is not None


def cmd_ok(key: str, payload: bytes) -> bool:
    """The key names the command's source: its last chunk must be a valid controller name."""
    return _concrete(key) and _decodes(Twist, payload) is not None


def select_ok(key: str, payload: bytes) -> bool:
    return _concrete(key) and _decodes(Select, payload) is not None


@dataclass
class Sub:
    component: str  # the summary's "<component>/<name>"
    keyexpr: str
    ok: Callable[[str, bytes], bool]
    ke: zenoh.KeyExpr = field(init=False)
    received: Counter = field(default_factory=Counter)
    rejected: Counter = field(default_factory=Counter)

    def __post_init__(self) -> None:
        self.ke = zenoh.KeyExpr(self.keyexpr)


SUBS = [
    Sub("trajectory/r1", K.pose, pose_ok),
    *(Sub(f"controller/{c}", K.pose, pose_ok) for c in CONTROLLERS),
    *(Sub(f"controller/{c}", K.reference, reference_ok) for c in CONTROLLERS),
    Sub("sim/r1", K.cmd_any, cmd_ok),
    Sub("sim/r1", K.select, select_ok),
]
LOGGER_KE = zenoh.KeyExpr(f"{PREFIX}/**")


class Ledger:
    """Puts (congestion control BLOCK: nothing is dropped on the way) and books each input."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self.subs = [Sub(s.component, s.keyexpr, s.ok) for s in SUBS]
        self.sent = 0
        self.logged = Counter()  # logger: recorded on a data channel
        self.malformed = Counter()
        self.unparsed = Counter()
        self.per_family = Counter()
        self._lock = threading.Lock()
        self._ke_cache: dict[str, zenoh.KeyExpr] = {}
        self.ticks: set[int] = set()  # the pose seqs / reference pose_seqs that were valid

    def unused_tick(self, start: int) -> int:
        """A seq no valid pose or reference put so far claimed: a marker tick of its own."""
        with self._lock:
            while start in self.ticks:
                start += 1
            return start

    def put(self, key: str, payload: bytes, family: str) -> None:
        ke = self._ke_cache.get(key) or self._ke_cache.setdefault(key, zenoh.KeyExpr(key))
        self.session.put(ke, payload, congestion_control=BLOCK)
        with self._lock:
            if key in (K.pose, K.reference):
                m = _decodes(Pose if key == K.pose else Reference, payload)
                tick = getattr(m, "seq" if key == K.pose else "pose_seq", None)
                if tick is not None:
                    self.ticks.add(tick)
            self.sent += 1
            self.per_family[family] += 1
            for s in self.subs:
                if ke.intersects(s.ke):
                    s.received[key] += 1
                    if not s.ok(key, payload):
                        s.rejected[key] += 1
            if ke.intersects(LOGGER_KE):
                try:
                    parse_key(key, PREFIX)
                except WireError:
                    self.unparsed[key] += 1
                else:
                    if stamp_seq(payload) is None:
                        self.malformed[key] += 1
                    else:
                        self.logged[key] += 1

    def expected(self, component: str, what: str) -> Counter:
        out: Counter = Counter()
        for s in self.subs:
            if s.component == component:
                out.update(getattr(s, what))
        return +out

    def inputs(self, sub_index: int) -> int:
        return sum(self.subs[sub_index].received.values())


# ---------------------------------------------------------------------------------------------
# inputs
# ---------------------------------------------------------------------------------------------

NAN, INF = float("nan"), float("inf")
EXTREME_FLOATS = [NAN, INF, -INF, 1e308, -1e308, 5e-324, -0.0, 1.7976931348623157e308]
FIELDS = {
    Pose: {"x": float, "y": float, "theta": float, "v": float, "w": float},
    Reference: {
        "t": float,
        "x": float,
        "y": float,
        "vx": float,
        "vy": float,
        "theta": float,
        "v": float,
        "w": float,
        "shape": str,
        "pose_seq": int,
    },
    Twist: {"v": float, "w": float, "controller": str, "pose_seq": int},
    Select: {"controller": str},
}
finite = st.floats(allow_nan=False, allow_infinity=False)
any_float = st.one_of(st.floats(), st.sampled_from(EXTREME_FLOATS))
i64 = st.integers(min_value=-(2**63), max_value=2**63 - 1)
scalar = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**64 - 1),
    any_float,
    st.text(max_size=40),
    st.binary(max_size=40),
)
value = st.recursive(
    scalar,
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c, max_size=4),
    max_leaves=6,
)
names = st.one_of(
    st.sampled_from([*CONTROLLERS, GHOST, "", "a.b", "x" * 300]), st.text(max_size=12)
)


def _field_value(tp: type, fname: str) -> st.SearchStrategy:
    if tp is float:
        # stamps far in the past and future, huge and tiny values; all valid while finite
        return st.one_of(finite, st.sampled_from([1e308, -1e308, 1e-308, -1e9, 1e300]))
    if tp is int:
        return i64
    if fname == "controller":
        return st.sampled_from([*CONTROLLERS, GHOST, "nobody"]) | st.text(max_size=20)
    return st.text(max_size=20)


def valid_map(cls: type) -> st.SearchStrategy:
    """A map that decodes as ``cls`` (any seq order, any finite stamp)."""
    fields_ = {"stamp": _field_value(float, "stamp"), "seq": i64}
    fields_.update({k: _field_value(tp, k) for k, tp in FIELDS[cls].items()})
    return st.fixed_dictionaries(fields_)


@st.composite
def mutated(draw: Any, cls: type) -> bytes:
    """A valid message of ``cls`` broken in one to three ways (or not at all)."""
    d = dict(draw(valid_map(cls)))
    keys = sorted(d)
    for op in draw(st.lists(st.integers(0, 9), max_size=3)):
        k = draw(st.sampled_from(keys))
        if op == 0:  # missing field
            d.pop(k, None)
        elif op == 1:  # wrong type
            d[k] = draw(scalar)
        elif op == 2:  # non-finite / extreme number
            d[k] = draw(st.sampled_from(EXTREME_FLOATS))
        elif op == 3:  # extra fields (allowed), sometimes too many for a map (> 256)
            n = draw(st.sampled_from([1, 5, 200, 250, 300]))
            d.update({f"extra{i}": i for i in range(n)})
        elif op == 4:  # a huge string (> MAX_STRING, sometimes > the 64 KiB decoder bound)
            d[k] = "s" * draw(st.sampled_from([257, 5000, 70_000]))
        elif op == 5:  # None where a value is required
            d[k] = None
        elif op == 6:  # integer out of range / float where an int is required
            d[k] = draw(st.sampled_from([2**63, 2**64 - 1, -(2**63) - 1 + 1, 1.5, True]))
        elif op == 7:  # a nested value
            d[k] = draw(value)
        elif op == 8:  # bytes instead of a string
            d[k] = b"\xff\x00bin"
        else:  # a non-string map key
            d[1] = 2
    try:
        packed = msgpack.packb(d, use_bin_type=True, strict_types=False)
    except (OverflowError, ValueError, TypeError):
        packed = msgpack.packb({"stamp": 0.0}, use_bin_type=True)
    if draw(st.integers(0, 5)) == 0:  # truncated msgpack
        packed = packed[: draw(st.integers(0, max(0, len(packed) - 1)))]
    elif draw(st.integers(0, 20)) == 0:  # trailing garbage
        packed += b"\xc1"
    return packed


def packed_value() -> st.SearchStrategy:
    def pack(v: Any) -> bytes:
        try:
            return msgpack.packb(v, use_bin_type=True)
        except (OverflowError, ValueError, TypeError):
            return b"\xc1"

    return value.map(pack)


def payloads(cls: type) -> st.SearchStrategy:
    return st.one_of(
        st.binary(max_size=120),  # random bytes
        packed_value(),  # msgpack, but anything
        mutated(cls),
        mutated(cls),
        mutated(cls),
        valid_map(cls).map(lambda d: msgpack.packb(d, use_bin_type=True)),
    )


def hand_made(cls: type, base: dict[str, Any]) -> list[bytes]:
    """Hand-made cases for one message type, from one valid message ``base``."""
    good = msgpack.packb(base, use_bin_type=True)
    out = [
        b"",
        b"\x00",
        b"\xc1",  # never used in msgpack
        b"\x80",  # empty map
        b"\x90",  # empty array
        b"\xc0",  # nil
        b'{"stamp": 0.0, "seq": 0}',  # JSON, not msgpack
        b"\x91" * 100_000 + b"\xc0",  # arrays nested 100,000 deep
        b"\xdf\xff\xff\xff\xff",  # a map header announcing 2^32 - 1 entries
        b"\xdb\xff\xff\xff\xff",  # a str header announcing 4 GiB
        msgpack.packb({"stamp": 0.0, "seq": 0, "big": b"\x00" * 200_000}, use_bin_type=True),
        msgpack.packb({f"k{i}": i for i in range(10_000)}, use_bin_type=True),
        msgpack.packb([base], use_bin_type=True),
        msgpack.packb({**base, "extra": {"nested": [1, 2, {"deep": None}]}}, use_bin_type=True),
        msgpack.packb(msgpack.ExtType(5, b"ext"), use_bin_type=True),
        msgpack.packb({**base, "stamp": msgpack.Timestamp(1, 0)}, use_bin_type=True),
        good + b"\x00",  # trailing data
    ]
    out += [good[:i] for i in range(len(good))]  # every truncation
    for k in base:
        out.append(msgpack.packb({f: v for f, v in base.items() if f != k}, use_bin_type=True))
        for bad in (NAN, INF, -INF, None, True, "1.0", [1.0], {"v": 1}, 2**63, b"raw"):
            out.append(msgpack.packb({**base, k: bad}, use_bin_type=True))
    # valid ones: extremes that are finite, seq out of order, stamps in the past and future
    for k, tp in FIELDS.get(cls, {}).items():
        if tp is float:
            for v in (1e308, -1e308, 5e-324):
                out.append(msgpack.packb({**base, k: v}, use_bin_type=True))
    for stamp, seq in ((-1e9, 5), (1e300, -7), (0.0, 2**63 - 1), (1e-9, -(2**63)), (3.0, 0)):
        out.append(msgpack.packb({**base, "stamp": stamp, "seq": seq}, use_bin_type=True))
    return out


def logger_keys() -> st.SearchStrategy:
    """Keys under the prefix for the logger only: other robots' keys, unknown topics, names
    that do not parse.  Never a key of r1 (its components are fuzzed key by key)."""
    chunk = st.text(
        alphabet=st.characters(blacklist_characters="/*$?#", blacklist_categories=("Cs",)),
        min_size=1,
        max_size=8,
    )
    known = st.sampled_from(["pose", "reference", "applied", "select", "event", "cmd", "state"])

    def ok(key: str) -> bool:
        try:
            ke = zenoh.KeyExpr(key)
        except Exception:
            return False
        return ke.intersects(LOGGER_KE) and not ke.intersects(zenoh.KeyExpr(f"{PREFIX}/r1/**"))

    return st.one_of(
        st.builds(
            lambda r, t: f"{PREFIX}/{r}/{t}", st.sampled_from(["r2", "rX", "a.b", "é"]), known
        ),
        st.builds(lambda r, t, c: f"{PREFIX}/{r}/{t}/{c}", chunk, known, chunk),
        st.lists(chunk, min_size=1, max_size=4).map(lambda cs: "/".join([PREFIX, *cs])),
    ).filter(ok)


def batches(strategy: st.SearchStrategy, sink: Callable[[Any], None], n: int = BATCHES) -> None:
    """Run hypothesis over ``n`` batches of ``BATCH`` inputs, each handed to ``sink``."""

    @settings(
        max_examples=n,
        deadline=None,
        database=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @given(batch=st.lists(strategy, min_size=BATCH, max_size=BATCH))
    def run(batch: list[Any]) -> None:
        for item in batch:
            sink(item)

    run()


# ---------------------------------------------------------------------------------------------
# the system under test
# ---------------------------------------------------------------------------------------------


def _base(cls: type, **kw: Any) -> dict[str, Any]:
    d = {"stamp": 1.0, "seq": 3}
    d.update(
        {
            Pose: {"x": 0.1, "y": 0.2, "theta": 0.3, "v": 0.0, "w": 0.0},
            Reference: {
                "t": 1.0,
                "x": 1.0,
                "y": 0.0,
                "vx": 0.0,
                "vy": 0.25,
                "theta": 1.57,
                "v": 0.25,
                "w": 0.25,
                "shape": "circle",
                "pose_seq": 3,
            },
            Twist: {"v": 0.5, "w": 0.1, "controller": GHOST, "pose_seq": 3},
            Select: {"controller": "nobody"},
        }[cls]
    )
    d.update(kw)
    return d


def start_system(procs: Any, rt: Any, tmp: Path) -> dict[str, Any]:
    port = rt.free_port()
    ep = f"tcp/127.0.0.1:{port}"
    scen = rt.write_scenario(tmp / "fuzz.toml", SCENARIO)
    router = procs.start(rt.zentrack_argv("router", "--listen", ep))
    router.wait_line(lambda s: s.startswith("ZENTRACK_READY"), 60)
    common = ["--connect", ep, "--mode", "client", "--timing", "realtime"]  # no timing: logger
    mcap = tmp / "fuzz.mcap"
    children = {
        "logger": procs.start(rt.zentrack_argv("logger", "--out", str(mcap), *common[:4])),
        "trajectory/r1": procs.start(
            rt.zentrack_argv("trajectory", "--robot", "r1", "--scenario", str(scen), *common)
        ),
    }
    for c in CONTROLLERS:
        children[f"controller/{c}"] = procs.start(
            rt.zentrack_argv(
                "controller",
                "--robot",
                "r1",
                "--scenario",
                str(scen),
                "--controller-name",
                c,
                "--law",
                c,
                *common,
            )
        )
    waits = [K.alive("trajectory", "r1"), run_alive(PREFIX, "logger", "logger")]
    waits += [K.alive_controller(c) for c in CONTROLLERS]
    wf = [a for w in waits for a in ("--wait-for", w)]
    children["sim/r1"] = procs.start(
        rt.zentrack_argv("sim", "--robot", "r1", "--scenario", str(scen), *common, *wf)
    )
    return {"router": router, "children": children, "endpoint": ep, "mcap": mcap}


def stop(child: Any, timeout: float = 30) -> int:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(child.proc.pid, signal.SIGINT)
    return child.wait(timeout)


def summary_of(child: Any) -> dict[str, Any]:
    sums = parse_summaries(child.text)
    assert sums, f"no summary:\n{child.text[-3000:]}"
    return sums[-1]


def test_fuzz_every_subscriber_through_zenoh(procs, rt, tmp_path) -> None:
    t_start = time.monotonic()
    sysm = start_system(procs, rt, tmp_path)
    ch = sysm["children"]
    with rt.client_session(sysm["endpoint"]) as s:
        ledger = Ledger(s)
        poses = rt.Recorder(s, K.pose, Pose)
        refs = rt.Recorder(s, K.reference, Reference)
        states = {c: rt.Recorder(s, K.state(c), ControllerState) for c in CONTROLLERS}
        applied = rt.Recorder(s, K.applied, Applied)
        events = rt.Recorder(s, K.event, Event)
        poses.wait_for(lambda p: p.seq >= 5, 90)  # running, every controller answering
        for c in CONTROLLERS:
            states[c].wait_for(lambda m: True, 30)
        t_fuzz = time.monotonic()

        # -- pose: trajectory + both controllers (+ logger) ------------------------------------
        for p in hand_made(Pose, _base(Pose)):
            ledger.put(K.pose, p, "pose")
        batches(payloads(Pose), lambda p: ledger.put(K.pose, p, "pose"))
        # marker: a valid pose the trajectory answers
        m1 = ledger.unused_tick(10**12 + 1)
        ledger.put(K.pose, encode(Pose(stamp=2.0, seq=m1, x=0, y=0, theta=0, v=0, w=0)), "marker")
        refs.wait_for(lambda r: r.pose_seq == m1, 30)

        # -- reference: both controllers (+ logger) ---------------------------------------------
        for p in hand_made(Reference, _base(Reference)):
            ledger.put(K.reference, p, "reference")
        batches(payloads(Reference), lambda p: ledger.put(K.reference, p, "reference"))
        # marker: my reference (x = 7) first, then its pose: each controller answers with it
        # (the first reference for a tick wins; the trajectory's own answer to this pose comes
        # later and is refused as a duplicate).  The tick is one no fuzzed input claimed.
        m2 = ledger.unused_tick(m1 + 1)
        ref = Reference(**{**_base(Reference), "seq": 0, "x": 7.0, "pose_seq": m2})
        ledger.put(K.reference, encode(ref), "marker")
        ledger.put(K.pose, encode(Pose(stamp=3.0, seq=m2, x=0, y=0, theta=0, v=0, w=0)), "marker")
        for c in CONTROLLERS:
            _, st_ = states[c].wait_for(lambda m: m.pose_seq == m2, 30)
            assert st_.ex > 6.0, f"{c} answered the marker pose with another reference"

        # -- cmd/*: the sim, while the test's own 'ghost' controller is selected ---------------
        token = s.liveliness().declare_token(K.alive_controller(GHOST))
        ledger.put(K.select, encode(Select(stamp=0.0, seq=0, controller=GHOST)), "marker")
        events.wait_for(lambda e: e.kind == "switch" and e.detail.endswith(f"-> {GHOST}"), 30)
        cmd_keys = [K.cmd(GHOST), K.cmd("fixed"), K.cmd("zz")]
        bad_cmd_keys = [f"{K.base}/cmd/a.b", f"{K.base}/cmd/a b", f"{K.base}/cmd/*"]
        for i, p in enumerate(hand_made(Twist, _base(Twist))):
            ledger.put(cmd_keys[i % len(cmd_keys)], p, "cmd")
        for key in bad_cmd_keys:  # valid payloads on keys that name no valid controller
            ledger.put(
                key, encode(Twist(stamp=0, seq=0, v=9.0, w=9.0, controller="x", pose_seq=0)), "cmd"
            )
        # valid, huge, answering the robot's latest tick (so they are fresh)
        _, last = applied.wait_for(lambda a: a.pose_seq is not None, 30, after=time.monotonic())
        for v, w in ((1e308, -1e308), (5.0, 0.0), (0.0, -50.0), (-2.0, 3.0)):
            ledger.put(
                K.cmd(GHOST),
                encode(Twist(stamp=0, seq=1, v=v, w=w, controller=GHOST, pose_seq=last.pose_seq)),
                "cmd",
            )
        cmd_key = st.sampled_from(cmd_keys + bad_cmd_keys)
        batches(st.tuples(cmd_key, payloads(Twist)), lambda kp: ledger.put(kp[0], kp[1], "cmd"))
        # marker: a valid command from ghost answering the robot's latest tick (the robot
        # refuses a command whose pose is older than cmd_timeout) is applied as is, once the
        # acceleration limits' ramp has reached it; answered again at each new tick until it
        # shows, so a slow test process cannot make it stale
        t_m = t_first = time.monotonic()
        for _ in range(300):
            applied.wait_for(lambda a: a.pose_seq is not None, 30, after=t_m)
            t_m, last = applied.snapshot()[-1]  # the latest tick: an answer to it is fresh
            marker = Twist(
                stamp=0.0, seq=9, v=0.31415, w=-0.2718, controller=GHOST, pose_seq=last.pose_seq
            )
            ledger.put(K.cmd(GHOST), encode(marker), "marker")
            if any(
                t > t_first and a.controller == GHOST and a.v == 0.31415
                for t, a in applied.snapshot()
            ):
                break
        else:
            raise AssertionError("the ghost's marker command was never applied")

        # -- select: the sim (+ logger) ---------------------------------------------------------
        for p in hand_made(Select, _base(Select)):
            ledger.put(K.select, p, "select")
        batches(payloads(Select), lambda p: ledger.put(K.select, p, "select"))
        # wildcard keys reach several subscribers at once: never data keys
        for key in (f"{K.base}/**", f"{PREFIX}/*/pose", f"{PREFIX}/**", f"{K.base}/cmd/a$*"):
            for base in (_base(Pose), _base(Select, controller="fixed")):
                ledger.put(key, msgpack.packb(base), "wildcard")
        # marker: a valid select of a running controller takes effect
        t_m = time.monotonic()
        ledger.put(K.select, encode(Select(stamp=0.0, seq=1, controller="fixed")), "marker")
        events.wait_for(
            lambda e: e.kind in ("switch", "select") and "fixed" in e.detail, 30, after=t_m
        )

        # -- the logger alone: keys of other robots, unknown topics, names that do not parse ----
        bad_keys = [f"{PREFIX}/r1/unknown", f"{PREFIX}/r1/cmd/a/b", f"{PREFIX}/r1/pose/x"]
        bad_keys += [f"{PREFIX}/r1", f"{PREFIX}/@run/x", f"{PREFIX}/r2/applied"]
        for i, p in enumerate(hand_made(Applied, {"stamp": 0.0, "seq": 0, "v": 9.0})):
            ledger.put(bad_keys[i % len(bad_keys)], p, "keys")
        batches(
            st.tuples(logger_keys(), st.one_of(st.binary(max_size=60), mutated(Pose))),
            lambda kp: ledger.put(kp[0], kp[1], "keys"),
            n=max(4, BATCHES // 3),
        )
        # marker for the logger: the ghost's done marker on r1/event, then its token goes
        done = Event(
            stamp=0.0, seq=0, kind="done", detail="", source=event_source("controller", GHOST)
        )
        ledger.put(K.event, encode(done), "marker")
        events.wait_for(lambda e: e.kind == "done" and e.source == f"controller/{GHOST}", 30)
        token.undeclare()
        t_fuzzed = time.monotonic()

        # everyone still running and processing: one more tick answered by a real controller
        ledger_pose_seq = poses.snapshot()[-1][1].seq
        applied.wait_for(lambda a: (a.pose_seq or 0) > ledger_pose_seq + 2, 30)
        watch = LivenessWatch(s, [alive_all(PREFIX), run_alive(PREFIX, "logger", "logger")])
        assert not watch.wait_present([K.alive("sim", "r1"), K.alive_controller("mit")], 5)
        watch.undeclare()

    # -- stop in order; every process exits 0 with a summary -------------------------------------
    rcs = {"sim/r1": stop(ch["sim/r1"])}
    for name in ("trajectory/r1", *(f"controller/{c}" for c in CONTROLLERS)):
        rcs[name] = stop(ch[name])
    rcs["logger"] = stop(ch["logger"], 60)
    rcs["router"] = stop(sysm["router"])
    texts = {n: c.text for n, c in ch.items()}
    bad_rc = {n: rc for n, rc in rcs.items() if rc != 0}
    errs = {n: [x for x in texts.get(n, "").splitlines() if " ERROR " in x][:5] for n in bad_rc}
    assert not bad_rc, (bad_rc, errs)
    sums = {n: summary_of(c) for n, c in ch.items()}
    fuzz_s = t_fuzzed - t_fuzz
    per_sub = {
        f"{s.component}:{s.keyexpr.rsplit('/', 1)[-1]}": ledger.inputs(i)
        for i, s in enumerate(ledger.subs)
    }
    logger_inputs = (
        sum(ledger.logged.values()) + sum(ledger.malformed.values()) + sum(ledger.unparsed.values())
    )
    print(
        f"\nfuzz: {ledger.sent} puts in {fuzz_s:.1f} s ({dict(ledger.per_family)}); "
        f"inputs per subscriber {per_sub}, logger {logger_inputs}; "
        f"test wall time {time.monotonic() - t_start:.1f} s"
    )
    for name, n in per_sub.items():
        assert n >= MIN_PER_SUBSCRIBER, f"{name}: only {n} inputs"
    assert logger_inputs >= MIN_PER_SUBSCRIBER

    # -- every rejection counted, exactly --------------------------------------------------------
    normal = {K.pose, K.reference, K.select, *(K.cmd(c) for c in CONTROLLERS)}
    for name in ("trajectory/r1", "sim/r1", *(f"controller/{c}" for c in CONTROLLERS)):
        got = sums[name]
        want_rej = ledger.expected(name, "rejected")
        assert {k: v for k, v in got["rejected"].items() if v} == dict(want_rej), name
        want_rx = ledger.expected(name, "received")
        for key, n in want_rx.items():
            have = got["received"].get(key, 0)
            assert have >= n if key in normal else have == n, (name, key, have, n)
        # rate-limited rejection logs: at most one line a second (plus the first)
        lines = texts[name].count("dropped sample on")
        assert lines <= fuzz_s + 3, f"{name}: {lines} rejection log lines in {fuzz_s:.0f} s"
        warn = sum(" WARNING " in x or " ERROR " in x for x in texts[name].splitlines())
        print(f"{name}: {lines} rejection log lines, {warn} warnings/errors in all")
    for c in CONTROLLERS:  # at least the trajectory's answer to the marker pose m2
        assert sums[f"controller/{c}"]["duplicate"] >= 1, sums[f"controller/{c}"]
    lg = sums["logger"]
    assert lg["dropped"] == 0
    assert {k: v for k, v in lg["malformed"].items() if v} == dict(+ledger.malformed)
    assert {k: v for k, v in lg["unparsed"].items() if v} == dict(+ledger.unparsed)
    for key, n in ledger.logged.items():
        have = lg["channels"].get(key, 0)
        assert have >= n if key in normal | {K.event} else have == n, (key, have, n)

    # -- nothing out of limits ever reached the actuator -----------------------------------------
    from zentrack.config.scenario import load_scenario

    safety = load_scenario(tmp_path / "fuzz.toml").robot("r1").safety
    lim, acc, T = safety.limits, safety.accel, load_scenario(tmp_path / "fuzz.toml").T
    assert acc is not None
    log = rt.read_log(sysm["mcap"])
    app = log.msgs(K.applied)
    assert len(app) == sums["sim/r1"]["published"][K.applied] == lg["channels"][K.applied]
    bad = [a for a in app if not (math.isfinite(a.v) and math.isfinite(a.w))]
    bad += [a for a in app if abs(a.v) > lim.v_max or abs(a.w) > lim.w_max]
    assert not bad, bad[:5]
    ghost_applied = [a for a in app if a.controller == GHOST]
    assert any(a.saturated for a in ghost_applied), "the huge valid commands were clipped"
    # the acceleration limits held at the actuator: each decision one step at most from the last
    # (the robot's first decision starts from rest)
    seq = sorted(app, key=lambda a: a.seq)
    assert [a.seq for a in seq] == list(range(len(seq)))
    steps = list(zip([(0.0, 0.0), *((a.v, a.w) for a in seq)], seq, strict=False))
    jumps = [(p, a) for p, a in steps if abs(a.v - p[0]) > acc.dv * T * (1 + 1e-9)]
    jumps += [(p, a) for p, a in steps if abs(a.w - p[1]) > acc.dw * T * (1 + 1e-9)]
    assert not jumps, jumps[:5]
    assert all(a.sat_dv is not None and a.sat_dw is not None for a in app)
    assert any(a.sat_dv for a in ghost_applied), "the huge valid commands were ramped"
    assert sums["sim/r1"]["sat_dv"] == sum(a.sat_dv for a in app)
    assert all(math.isfinite(p.x) and math.isfinite(p.y) for p in log.msgs(K.pose))
    print(
        f"applied: {len(app)} ticks, {len(ghost_applied)} from the fuzzed key, "
        f"{sum(a.saturated for a in app)} saturated ({sum(a.sat_dv for a in app)} by the v "
        f"acceleration limit), max |v| {max(abs(a.v) for a in app):.3f}, "
        f"max |w| {max(abs(a.w) for a in app):.3f}; controller stats "
        + json.dumps(
            {
                c: {
                    k: sums[f"controller/{c}"][k]
                    for k in ("answered", "nonfinite", "errors", "unpaired", "duplicate")
                }
                for c in CONTROLLERS
            }
        )
    )


# ---------------------------------------------------------------------------------------------
# bad scenario files and flags fail at start, naming the field
# ---------------------------------------------------------------------------------------------

GOOD = """
name = "ok"
duration = 1.0
[[robots]]
name = "r1"
trajectory = { shape = "circle" }
[[robots.controllers]]
name = "fixed"
law = "fixed"
"""

#: name -> (file text, what the message must name)
BAD_SCENARIOS = {
    "duration": (GOOD.replace("duration = 1.0", 'duration = "long"'), ["duration"]),
    "law": (GOOD.replace('law = "fixed"', 'law = "nosuch"'), ["robots[0].controllers[0]", "law"]),
    "params": (
        GOOD.replace('law = "fixed"', 'law = "fixed"\nparams = { kx = "high" }'),
        ["robots[0].controllers[0].params", "kx"],
    ),
    "name": (GOOD.replace('name = "r1"', 'name = "r 1"'), ["robots[0].name"]),
    "T": (GOOD.replace("duration = 1.0", "duration = 1.0\nT = -0.1"), ["T:"]),
    "period": (
        GOOD.replace('shape = "circle" }', 'shape = "circle", period = -5.0 }'),
        ["robots[0].trajectory", "period"],
    ),
    "cmd_timeout": (
        GOOD.replace(
            "[[robots.controllers]]", "safety = { cmd_timeout = 0.0 }\n[[robots.controllers]]"
        ),
        ["robots[0].safety", "cmd_timeout"],
    ),
    "unknown": (GOOD + "speed = 3\n", ["speed"]),
    "toml": ("name = \n", ["not valid TOML"]),
}


def _run_all(argvs: dict[str, list[str]], cwd: Path, timeout: float = 60) -> dict[str, Any]:
    """Start every command at once (start-up dominates), then collect."""
    running = {
        k: subprocess.Popen(a, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for k, a in argvs.items()
    }
    out = {}
    for k, p in running.items():
        try:
            text, _ = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            text, _ = p.communicate()
            out[k] = (None, text)
            continue
        out[k] = (p.returncode, text)
    return out


def _in_process(argv: list[str]) -> tuple[int | None, str]:
    """``zentrack <argv>`` in this interpreter (for inputs that fail before any session):
    its exit status and everything it printed or logged."""
    import io
    import logging

    from zentrack.deploy.cli import main

    buf = io.StringIO()
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    root = logging.getLogger()
    saved = root.handlers[:]
    root.handlers.clear()  # the component's basicConfig binds to the redirected stderr

    def too_long(signum: int, frame: Any) -> None:
        raise TimeoutError("still running: the bad input was accepted")

    old_alarm = signal.signal(signal.SIGALRM, too_long)
    signal.alarm(10)  # a case that does not fail would run (and block) forever
    try:
        with contextlib.redirect_stderr(buf), contextlib.redirect_stdout(buf):
            try:
                rc: int | None = main(argv)
            except SystemExit as e:
                rc = e.code if isinstance(e.code, int) else 1
            except TimeoutError as e:
                rc = None
                print(e)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old_alarm)
        root.handlers[:] = saved
        for sig, h in handlers.items():
            signal.signal(sig, h)
    return rc, buf.getvalue()


def _check(results: dict[str, tuple[int | None, str]], expect: dict[str, list[str]]) -> None:
    failures = []
    for k, (rc, text) in results.items():
        if rc != 2 or not all(w in text for w in expect[k]):
            failures.append(f"{k}: rc {rc}, expected a message naming {expect[k]}: {text[-600:]}")
        elif "Traceback" in text:
            failures.append(f"{k}: traceback instead of a message: {text[-600:]}")
        else:
            print(f"  {k}: {text.strip().splitlines()[-1][:160]}")
    assert not failures, "\n".join(failures)


def _bad_flags(good: Path, tmp: Path) -> dict[str, tuple[list[str], str]]:
    """name -> (argv, what the message must name)."""
    return {
        "controller --law": (["controller", "--law", "nosuch"], "--law"),
        "controller --param": (["controller", "--law", "fixed", "--param", "kx"], "--param"),
        "controller --param type": (["controller", "--law", "fixed", "--param", "kx=abc"], "kx"),
        "controller --param nan": (["controller", "--law", "fixed", "--param", "kx=nan"], "kx"),
        "controller --param name": (
            ["controller", "--law", "fixed", "--param", "bogus=1"],
            "bogus",
        ),
        "controller --T": (["controller", "--law", "fixed", "--T", "fast"], "--T"),
        "controller name": (
            ["controller", "--law", "fixed", "--controller-name", "a.b"],
            "controller name",
        ),
        "controller not in scenario": (
            ["controller", "--scenario", str(good), "--robot", "r1", "--controller-name", "zz"],
            "zz",
        ),
        "trajectory --shape": (["trajectory", "--shape", "square"], "--shape"),
        "trajectory --period": (["trajectory", "--period", "-1"], "period"),
        "trajectory --r": (["trajectory", "--r", "nan"], "trajectory.r"),
        "trajectory --robot": (["trajectory", "--robot", "r/1"], "robot name"),
        "sim --robot not in scenario": (["sim", "--robot", "r9", "--scenario", str(good)], "r9"),
        "sim --timing": (["sim", "--timing", "fast"], "--timing"),
        "sim --set": (
            ["sim", "--scenario", str(good), "--robot", "r1", "--set", "duration=-1"],
            "duration",
        ),
        "sim --scenario missing": (["sim", "--scenario", str(tmp / "nope.toml")], "nope.toml"),
        "sim --prefix": (["sim", "--prefix", "a//b"], "prefix"),
        "logger --queue-size": (
            ["logger", "--out", str(tmp / "x.mcap"), "--queue-size", "0"],
            "--queue-size",
        ),
        "logger --out": (["logger", "--out", str(tmp / "no" / "dir" / "x.mcap")], "--out"),
        "logger --metadata-json": (
            ["logger", "--out", str(tmp / "y.mcap"), "--metadata-json", str(good)],
            "--metadata-json",
        ),
        "router --mode": (["router", "--mode", "peer"], "--mode"),
        "any --zenoh-config": (
            ["trajectory", "--zenoh-config", str(tmp / "none.json5")],
            "--zenoh-config",
        ),
        "launch --set": (
            [
                "launch",
                str(good),
                "--set",
                "robots.0.controllers.0.law=nosuch",
                "--out",
                str(tmp / "o"),
            ],
            "law",
        ),
        "launch --set syntax": (
            ["launch", str(good), "--set", "duration", "--out", str(tmp / "o")],
            "duration",
        ),
    }


def test_bad_scenarios_and_flags_fail_at_start_naming_the_field(rt, tmp_path) -> None:
    """Every bad scenario file (through launch, sim, trajectory, controller) and every bad
    flag exits 2 with a message naming the field or flag, no traceback.  Checked in this
    interpreter (they fail before any session opens); a few as real processes too."""
    good = rt.write_scenario(tmp_path / "good.toml", GOOD)
    cases: dict[str, list[str]] = {}
    expect: dict[str, list[str]] = {}
    for i, (fld, (text, what)) in enumerate(BAD_SCENARIOS.items()):
        path = rt.write_scenario(tmp_path / f"bad{i}.toml", text)
        cases[f"launch:{fld}"] = ["launch", str(path), "--out", str(tmp_path / f"o{i}")]
        expect[f"launch:{fld}"] = what
        for comp in ("sim", "trajectory", "controller"):
            cases[f"{comp}:{fld}"] = [comp, "--robot", "r1", "--scenario", str(path)]
            expect[f"{comp}:{fld}"] = what
    for k, (argv, what) in _bad_flags(good, tmp_path).items():
        cases[k] = argv
        expect[k] = [what]
    t0 = time.monotonic()
    res = {k: _in_process(argv) for k, argv in cases.items()}
    print(f"\n{len(res)} bad starts (in process) checked in {time.monotonic() - t0:.1f} s")
    _check(res, expect)
    real = ["launch:params", "sim:period", "controller --param type", "logger --queue-size"]
    t0 = time.monotonic()
    res = _run_all({k: rt.zentrack_argv(*cases[k]) for k in real}, tmp_path)
    print(f"{len(res)} as real processes in {time.monotonic() - t0:.1f} s")
    _check(res, {k: expect[k] for k in real})


def test_every_component_documents_its_flags(rt) -> None:
    """``--help`` of every component works (without Zenoh running) and lists the transport flags."""
    for c in ("trajectory", "controller", "sim", "logger", "router", "launch"):
        rc, text = _in_process([c, "--help"])
        assert rc == 0 and ("--zenoh-config" in text or c == "launch"), (c, text[-500:])
