"""Property tests of the pure parts: decoding never raises anything but WireError, and the
safety layer never lets a command outside the limits (or a non-finite one) through."""

from __future__ import annotations

import contextlib
import math

import msgpack
from hypothesis import given, settings
from hypothesis import strategies as st

from zentrack.control import supervisor as sup
from zentrack.control.limits import AccelParams, LimitParams, limit
from zentrack.messages import MESSAGE_TYPES, WireError, decode, encode, parse_key

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=300),
    st.binary(max_size=64),
)
values = st.recursive(
    scalars,
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c, max_size=4),
    max_leaves=8,
)
FIELDS = sorted({f for cls in MESSAGE_TYPES.values() for f in cls.__struct_fields__})
maps = st.dictionaries(st.sampled_from(FIELDS) | st.text(max_size=10), values, max_size=14)


@settings(max_examples=400, deadline=None)
@given(payload=st.binary(max_size=200), kind=st.sampled_from(sorted(MESSAGE_TYPES)))
def test_random_bytes_decode_or_wire_error(payload, kind):
    with contextlib.suppress(WireError):
        decode(MESSAGE_TYPES[kind], payload)


@settings(max_examples=600, deadline=None)
@given(data=maps, kind=st.sampled_from(sorted(MESSAGE_TYPES)))
def test_random_maps_decode_to_valid_messages_or_wire_error(data, kind):
    cls = MESSAGE_TYPES[kind]
    try:
        msg = decode(cls, msgpack.packb(data, use_bin_type=True))
    except WireError:
        return
    for name, val in msg.to_dict().items():
        if isinstance(val, float):
            assert math.isfinite(val), name
    assert decode(cls, encode(msg)) == msg


@settings(max_examples=300, deadline=None)
@given(key=st.text(max_size=60))
def test_random_keys_parse_or_wire_error(key):
    with contextlib.suppress(WireError):
        parse_key(key)


floats = st.floats(allow_nan=True, allow_infinity=True)


@settings(max_examples=500, deadline=None)
@given(v=floats, w=floats, mode=st.sampled_from(["clip", "scale"]))
def test_limit_never_exceeds(v, w, mode):
    p = LimitParams(mode=mode)
    out = limit(v, w, p)
    assert math.isfinite(out.v) and math.isfinite(out.w)
    assert abs(out.v) <= p.v_max and abs(out.w) <= p.w_max


@settings(max_examples=300, deadline=None)
@given(
    cmds=st.lists(
        st.tuples(st.sampled_from(["a", "b"]), floats, floats, st.floats(0, 10)), max_size=20
    ),
    now=st.floats(0, 11),
)
def test_supervisor_output_always_within_limits(cmds, now):
    p = sup.SafetyParams()
    s = sup.init("a")
    for name, v, w, t in cmds:
        s = sup.on_cmd(s, name, v, w, 0, t)
    s, d = sup.decide(s, p, now)
    assert math.isfinite(d.v) and math.isfinite(d.w)
    assert abs(d.v) <= p.limits.v_max and abs(d.w) <= p.limits.w_max


@settings(max_examples=300, deadline=None)
@given(
    cmds=st.lists(
        st.tuples(st.sampled_from(["a", "b"]), floats, floats, st.floats(0, 10), st.booleans()),
        max_size=30,
    ),
    dv_decel=st.none() | st.floats(0.05, 5.0),
)
def test_accel_limits_hold_whatever_the_commands(cmds, dv_decel):
    """With acceleration limits, every decision (realtime or lockstep, command, deadman or
    timeout) is finite, within the velocity limits, and at most one step from the last."""
    p = sup.SafetyParams(accel=AccelParams(dv_decel=dv_decel))
    T = 0.1
    up_v, up_w = p.accel.dv, p.accel.dw
    down_v, down_w = p.accel.decel()
    s = sup.init("a")
    prev = (0.0, 0.0)
    for k, (name, v, w, t, lockstep) in enumerate(cmds):
        s = sup.on_cmd(s, name, v, w, k, t)
        if lockstep:
            s, d = sup.decide_lockstep(s, p, k, T)
        else:
            s, d = sup.decide(s, p, t + 0.05, k, T)
        assert math.isfinite(d.v) and math.isfinite(d.w)
        assert abs(d.v) <= p.limits.v_max and abs(d.w) <= p.limits.w_max
        assert abs(d.v - prev[0]) <= max(up_v, down_v) * T * (1 + 1e-9)
        assert abs(d.w - prev[1]) <= max(up_w, down_w) * T * (1 + 1e-9)
        if abs(d.v) > abs(prev[0]) and d.v * prev[0] >= 0:  # speeding up: the accel limit
            assert abs(d.v) - abs(prev[0]) <= up_v * T * (1 + 1e-9)
        prev = (d.v, d.w)
        assert s.applied == prev
