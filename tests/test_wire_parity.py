"""The msgspec wire types refuse exactly what the v1 decoder refused, and accept the same values.

The oracle is the v1 decoder as it was (tests/legacy_wire.py, copied from zentrack 0.1.0).
Every payload — hypothesis-generated (valid maps, maps broken in one to three ways, msgpack of
anything, random bytes) and hand-made edge cases — is decoded by both: both refuse it, or both
accept it with the same field values.  Plus: the bytes our encoder writes decode with the old
decoder, and a log written before the change reads back message for message.
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path
from typing import Any

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from zentrack.messages import wire

HERE = Path(__file__).parent
_spec = importlib.util.spec_from_file_location("legacy_wire", HERE / "legacy_wire.py")
assert _spec is not None and _spec.loader is not None
legacy = importlib.util.module_from_spec(_spec)
sys.modules["legacy_wire"] = legacy  # dataclasses look their module up there
_spec.loader.exec_module(legacy)

KINDS = sorted(wire.MESSAGE_TYPES)


def both(kind: str, payload: bytes) -> tuple[Any, Any]:
    """(old result or 'refused', new result or 'refused'), results as plain dicts."""
    out = []
    for mod in (legacy, wire):
        try:
            msg = mod.decode(mod.MESSAGE_TYPES[kind], payload)
        except mod.WireError:
            out.append("refused")
        else:
            d = msg.to_dict()
            if kind == "ControllerState":
                d.setdefault("extra", {})
            out.append(d)
    return out[0], out[1]


def same(kind: str, payload: bytes) -> None:
    old, new = both(kind, payload)
    assert old == new, (kind, payload[:200], old, new)


# -- inputs ---------------------------------------------------------------------------------

FIELD_TYPES: dict[str, dict[str, str]] = {
    kind: {
        f.name: legacy._wire_type(f.type) if f.name != "extra" else "extra"
        for f in legacy.fields(cls)
    }
    for kind, cls in legacy.MESSAGE_TYPES.items()
}
EXTREME = [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0, 1.7976931348623157e308]
scalar = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**64), max_value=2**64 - 1),
    st.floats(),
    st.sampled_from(EXTREME),
    st.text(max_size=30),
    st.binary(max_size=20),
)
anything = st.recursive(
    scalar,
    lambda c: st.lists(c, max_size=5) | st.dictionaries(st.text(max_size=6), c, max_size=5),
    max_leaves=10,
)


def value_for(wtype: str) -> st.SearchStrategy:
    return {
        "float": st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.integers(-9, 9)),
        "int": st.integers(min_value=-(2**63), max_value=2**63 - 1),
        "str": st.text(max_size=12),
        "bool": st.booleans(),
        "extra": st.dictionaries(st.text(max_size=8), st.floats(), max_size=4),
    }[wtype]


@st.composite
def messages(draw: Any, kind: str) -> bytes:
    """A map of ``kind``'s fields, then broken in up to three ways (or not at all)."""
    ftypes = FIELD_TYPES[kind]
    d: dict[Any, Any] = {}
    for name, wtype in ftypes.items():
        if draw(st.integers(0, 9)) > 0:  # now and then a field is left out
            d[name] = draw(value_for(wtype))
    for op in draw(st.lists(st.integers(0, 11), max_size=3)):
        name = draw(st.sampled_from(sorted(ftypes)))
        if op == 0:
            d[name] = None
        elif op == 1:
            d[name] = draw(scalar)
        elif op == 2:
            d[name] = draw(st.sampled_from(EXTREME))
        elif op == 3:  # unknown fields, sometimes enough to break the 256-entry cap
            n = draw(st.sampled_from([1, 3, 200, 260]))
            d.update({f"u{i}": i for i in range(n)})
        elif op == 4:
            d[name] = "s" * draw(st.sampled_from([256, 257, 70_000]))
        elif op == 5:  # an unknown field holding anything (nested maps, bytes, big arrays)
            d[draw(st.text(min_size=1, max_size=5))] = draw(
                anything | st.lists(st.none(), min_size=1020, max_size=1030)
            )
        elif op == 6:
            d[name] = draw(st.sampled_from([2**63, 2**63 - 1, -(2**63), -(2**63) - 1, 1.0, True]))
        elif op == 7:
            d[name] = draw(anything)
        elif op == 8:
            d[name] = b"\xff\x00bin"
        elif op == 9:  # a non-string key, at the top or nested in an unknown field
            if draw(st.booleans()):
                d[1] = 2
            else:
                d["nested"] = {3: 4}
        elif op == 10:  # extra with many entries / long keys / non-floats
            d["extra"] = draw(
                st.sampled_from(
                    [{f"k{i}": 1.0 for i in range(65)}, {"k" * 65: 1.0}, {"a": "x"}, {"a": 1}, None]
                )
            )
        else:  # an ext type or a timestamp, in a known or an unknown field
            ext = draw(st.sampled_from([msgpack.ExtType(5, b"e"), msgpack.Timestamp(1, 0)]))
            d[name if draw(st.booleans()) else "zz"] = ext
    try:
        packed = msgpack.packb(d, use_bin_type=True, strict_types=False)
    except (OverflowError, ValueError, TypeError):
        return b"\x80"
    cut = draw(st.integers(0, 12))
    if cut == 0:
        packed = packed[: draw(st.integers(0, max(0, len(packed) - 1)))]
    elif cut == 1:
        packed += b"\x00"
    return packed


def raw_msgpack() -> st.SearchStrategy:
    def pack(v: Any) -> bytes:
        try:
            return msgpack.packb(v, use_bin_type=True)
        except (OverflowError, ValueError, TypeError):
            return b"\xc1"

    return anything.map(pack)


PAYLOADS = st.one_of(
    st.binary(max_size=80),
    raw_msgpack(),
    st.sampled_from(KINDS).flatmap(messages),
)


@settings(max_examples=3000, deadline=None, suppress_health_check=list(HealthCheck))
@given(kind=st.sampled_from(KINDS), payload=PAYLOADS)
def test_refuses_and_accepts_exactly_what_v1_did(kind: str, payload: bytes) -> None:
    same(kind, payload)


@settings(max_examples=1500, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_messages_of_their_own_kind(data: Any) -> None:
    kind = data.draw(st.sampled_from(KINDS))
    same(kind, data.draw(messages(kind)))


def _utf8_broken_unknown() -> bytes:
    good = msgpack.packb({"stamp": 0.0, "seq": 0, "controller": "a"})
    return bytes([good[0] + 1]) + good[1:] + b"\xa2zz\xa2\xff\xfe"  # "zz": invalid UTF-8


HAND_MADE = {
    "empty": b"",
    "nil": b"\xc0",
    "reserved byte": b"\xc1",
    "empty map": b"\x80",
    "deep nesting": b"\x91" * 100_000 + b"\xc0",
    "map header 2^32-1": b"\xdf\xff\xff\xff\xff",
    "str header 4 GiB": b"\xdb\xff\xff\xff\xff",
    "big unknown bin": msgpack.packb(
        {"stamp": 0.0, "seq": 0, "controller": "a", "big": b"\x00" * 200_000}, use_bin_type=True
    ),
    "10,000 keys": msgpack.packb({f"k{i}": i for i in range(10_000)}),
    "invalid UTF-8 in an unknown field": _utf8_broken_unknown(),
    "explicit nil optional + unknown": msgpack.packb(
        {"stamp": 0.0, "seq": 0, "controller": "a", "pose_seq": None, "x": [1] * 1025}
    ),
}


@pytest.mark.parametrize("name", sorted(HAND_MADE))
@pytest.mark.parametrize("kind", KINDS)
def test_hand_made(kind: str, name: str) -> None:
    same(kind, HAND_MADE[name])


SAMPLES: list[wire.Message] = [
    wire.Pose(stamp=0.1, seq=1, x=1.0, y=-2.0, theta=0.3, v=0.5, w=-0.1),
    wire.Twist(stamp=0.1, seq=7, v=0.3, w=0.2, controller="mit", pose_seq=1),
    wire.ControllerState(
        stamp=0.1, seq=7, controller="fixed", ex=0.1, ey=-0.2, kx=1.0, ky=2.0, law="fixed"
    ),
    wire.ControllerState(
        stamp=0.1,
        seq=7,
        controller="mit",
        ex=0.1,
        ey=-0.2,
        kx=1.0,
        ky=2.0,
        pose_seq=3,
        extra={"emx": 0.5},
    ),
    wire.Applied(stamp=0.1, seq=1, v=0.0, w=0.0, controller="deadman", saturated=False),
    wire.Event(stamp=3.0, seq=0, kind="switch", detail="fixed -> fl", source="sim/r1"),
]


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_new_bytes_read_by_the_old_decoder(msg: wire.Message) -> None:
    """What the msgspec encoder writes is v1: the old decoder reads the same message."""
    old = legacy.decode(legacy.MESSAGE_TYPES[msg.KIND], wire.encode(msg))
    assert old.to_dict() == msg.to_dict()
    # byte-identical to the old encoder, but for an empty ``extra``, now left out
    old_bytes = msgpack.packb(old.to_dict(), use_bin_type=True)
    if not (isinstance(msg, wire.ControllerState) and not msg.extra):
        assert wire.encode(msg) == old_bytes


def test_a_log_written_before_the_change_reads_back() -> None:
    """tests/data/wire-v1-legacy.mcap was recorded by zentrack 0.1.0 (a hot-swap lockstep run);
    the .json beside it holds what the old decoder read from it."""
    want = json.loads((HERE / "data/wire-v1-legacy.json").read_text())["messages"]
    got = []
    with open(HERE / "data/wire-v1-legacy.mcap", "rb") as f:
        for _, ch, m in make_reader(f).iter_messages():
            _, msg = wire.decode_key(ch.topic, m.data)
            got.append([ch.topic, type(msg).__name__, msg.to_dict()])
    assert len(got) == len(want) == 291
    assert got == want
    kinds = {k for _, k, _ in got}
    assert kinds == set(wire.MESSAGE_TYPES), kinds
