"""Wire contract v1: keys, codec round trips and strict rejection."""

from __future__ import annotations

import math

import msgpack
import pytest

from zentrack.messages import (
    MESSAGE_TYPES,
    TOPIC_TYPES,
    Applied,
    ControllerState,
    Event,
    Keys,
    Pose,
    Reference,
    Select,
    Twist,
    WireError,
    decode,
    decode_key,
    encode,
    json_schema,
    parse_key,
)

SAMPLES = [
    Pose(stamp=0.1, seq=1, x=1.0, y=-2.0, theta=0.3, v=0.5, w=-0.1),
    Reference(
        stamp=0.1,
        seq=1,
        t=0.1,
        x=1.0,
        y=0.0,
        vx=0.0,
        vy=0.25,
        theta=1.57,
        v=0.25,
        w=0.25,
        shape="circle",
        pose_seq=1,
    ),
    Reference(
        stamp=0.2,
        seq=2,
        t=0.2,
        x=1.0,
        y=0.0,
        vx=0.0,
        vy=0.25,
        theta=1.57,
        v=0.25,
        w=0.25,
        shape="circle",
    ),
    Twist(stamp=0.1, seq=7, v=0.3, w=0.2, controller="mit", pose_seq=1),
    ControllerState(
        stamp=0.1,
        seq=7,
        controller="mit",
        ex=0.1,
        ey=-0.2,
        kx=1.0,
        ky=2.0,
        law="mit",
        pose_seq=1,
        extra={"emx": 0.5, "sx": -1e-3},
    ),
    Applied(
        stamp=0.1,
        seq=1,
        v=1.0,
        w=-0.6,
        controller="mit",
        saturated=True,
        pose_seq=1,
        selected="mit",
        sat_v=True,
        sat_w=False,
    ),
    Applied(stamp=0.1, seq=1, v=0.0, w=0.0, controller="deadman", saturated=False),
    Select(stamp=3.0, seq=0, controller="fl"),
    Event(stamp=3.0, seq=0, kind="switch", detail="fixed -> fl", source="sim/r1"),
]


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(msg):
    assert decode(type(msg), encode(msg)) == msg


def test_every_type_has_a_sample_and_a_schema():
    assert {type(m) for m in SAMPLES} == set(MESSAGE_TYPES.values())
    for cls in MESSAGE_TYPES.values():
        sch = json_schema(cls)
        assert sch["type"] == "object"
        assert {"stamp", "seq"} <= set(sch["required"])
        assert set(sch["required"]) <= set(sch["properties"])



def test_schema_descriptions_live_on_the_struct_fields():
    """The units and meanings are the fields' msgspec ``Meta`` (what ``msgspec.json.schema``
    sees), not a dict beside the class: every field has one, and the schema shows it."""
    import msgspec

    for name, cls in MESSAGE_TYPES.items():
        theirs = msgspec.json.schema(cls)["$defs"][cls.__name__]["properties"]
        ours = json_schema(cls)["properties"]
        assert list(ours) == list(theirs) == list(cls.__struct_fields__), name
        for f, prop in ours.items():
            assert prop["description"], (name, f)
            assert prop["description"] == theirs[f]["description"], (name, f)


def test_schema_states_the_bounds_the_decoder_enforces():
    """The schema's bounds are the decoder's: a string past ``maxLength``, an integer past
    ``maximum`` and a float past the finite range are refused, one within them is not."""
    sch = json_schema(Event)["properties"]
    assert sch["detail"]["maxLength"] == 256 and sch["detail"]["type"] == "string"
    assert sch["seq"]["maximum"] == 2**63 - 1 and sch["seq"]["minimum"] == -(2**63)
    assert sch["stamp"]["maximum"] == -sch["stamp"]["minimum"] == 1.7976931348623157e308
    ok = SAMPLES[-1].to_dict()
    for field, good, bad in (
        ("detail", "d" * sch["detail"]["maxLength"], "d" * (sch["detail"]["maxLength"] + 1)),
        ("seq", sch["seq"]["maximum"], sch["seq"]["maximum"] + 1),
        ("stamp", sch["stamp"]["maximum"], math.inf),
    ):
        assert decode(Event, msgpack.packb(ok | {field: good})).to_dict()[field] == good
        with pytest.raises(WireError):
            decode(Event, msgpack.packb(ok | {field: bad}))
    extra = json_schema(ControllerState)["properties"]["extra"]
    assert (extra["type"], extra["maxProperties"]) == ("object", 64)
    assert "extra" not in json_schema(ControllerState)["required"]

def test_payload_is_a_msgpack_map_with_string_keys():
    raw = msgpack.unpackb(encode(SAMPLES[0]))
    assert isinstance(raw, dict) and all(isinstance(k, str) for k in raw)
    assert raw["x"] == 1.0 and raw["seq"] == 1


def test_unknown_extra_fields_are_allowed():
    d = SAMPLES[0].to_dict() | {"covariance": [1, 2, 3], "frame": "odom"}
    assert decode(Pose, msgpack.packb(d)) == SAMPLES[0]


def test_integers_accepted_for_floats():
    d = SAMPLES[0].to_dict() | {"x": 3}
    assert decode(Pose, msgpack.packb(d)).x == 3.0


@pytest.mark.parametrize(
    "mutation, match",
    [
        ({"x": "1.0"}, "Pose.x: expected a number"),
        ({"x": None}, "missing field 'x'"),
        ({"x": True}, "Pose.x: expected a number"),
        ({"x": math.nan}, "non-finite"),
        ({"x": math.inf}, "non-finite"),
        ({"y": -math.inf}, "non-finite"),
        ({"seq": 1.5}, "Pose.seq: expected an integer"),
        ({"seq": 2**64 - 1}, "out of range"),
        ({"stamp": [1]}, "Pose.stamp: expected a number"),
    ],
)
def test_rejects_bad_fields(mutation, match):
    d = SAMPLES[0].to_dict() | mutation
    with pytest.raises(WireError, match=match):
        decode(Pose, msgpack.packb(d))


def test_rejects_missing_field():
    d = SAMPLES[3].to_dict()
    del d["pose_seq"]
    with pytest.raises(WireError, match="missing field 'pose_seq'"):
        decode(Twist, msgpack.packb(d))


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"\xc1",
        b"\x93\x01\x02\x03",
        msgpack.packb([1, 2]),
        b"\x85\xa1x",
        msgpack.packb("pose"),
        msgpack.packb({1: 2}),
        b"\xdf\xff\xff\xff\xff",
    ],
)
def test_rejects_garbage(payload):
    with pytest.raises(WireError):
        decode(Pose, payload)


def test_rejects_bad_extra_and_long_strings():
    d = SAMPLES[4].to_dict() | {"extra": {"a": "x"}}
    with pytest.raises(WireError, match="extra"):
        decode(ControllerState, msgpack.packb(d))
    d = SAMPLES[7].to_dict() | {"controller": "x" * 10_000}
    with pytest.raises(WireError, match="longer than"):
        decode(Select, msgpack.packb(d))


def test_keys_build_and_parse():
    k = Keys("r1")
    assert k.pose == "zentrack/r1/pose"
    assert k.cmd("mit") == "zentrack/r1/cmd/mit"
    assert k.cmd_any == "zentrack/r1/cmd/*"
    assert Keys("r_2", prefix="lab/a").state("fl") == "lab/a/r_2/state/fl"
    assert parse_key(k.cmd("mit")).controller == "mit"
    assert parse_key("lab/a/r_2/pose", prefix="lab/a").robot == "r_2"
    for key in (k.pose, k.reference, k.cmd("a"), k.state("a"), k.applied, k.select, k.event):
        pk = parse_key(key)
        assert pk.robot == "r1" and pk.topic in TOPIC_TYPES


@pytest.mark.parametrize(
    "key",
    [
        "zentrack/r1",
        "zentrack/r1/posee",
        "zentrack/r 1/pose",
        "other/r1/pose",
        "zentrack/r1/cmd",
        "zentrack/r1/cmd/a/b",
        "zentrack/r1/pose/x",
        "zentrack//pose",
        "zentrack/r1/cmd/a*",
    ],
)
def test_rejects_bad_keys(key):
    with pytest.raises(WireError):
        parse_key(key)


@pytest.mark.parametrize("name", ["", "a b", "a/b", "a*", "é", "x" * 0])
def test_rejects_bad_names(name):
    with pytest.raises(WireError):
        Keys(name)
    with pytest.raises(WireError):
        Keys("ok").cmd(name)


def test_decode_key_uses_the_topic_type():
    pk, msg = decode_key("zentrack/r1/cmd/mit", encode(SAMPLES[3]))
    assert pk.topic == "cmd" and msg == SAMPLES[3]
    with pytest.raises(WireError):
        decode_key("zentrack/r1/pose", encode(SAMPLES[3]))  # a Twist is not a Pose
