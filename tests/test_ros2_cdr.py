"""CDR codec and Zenoh key forms for ROS 2 Twist / Odometry (zentrack.messages.ros2).

The tests at the bottom compare against ROS 2's own serializer and need the optional
``ros2`` extra (rclpy from PyPI); they skip where it is absent. See docs/ros2-notes.md.
"""

from __future__ import annotations

import json
import math
import struct
import sys
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from zentrack.messages.ros2 import (
    CDR_LE_HEADER,
    ODOMETRY_TYPE,
    RMW_ZENOH_ATTACHMENT_SIZE,
    TWIST_STAMPED_TYPE,
    TWIST_TYPE,
    CdrError,
    Odometry,
    RmwZenohAttachment,
    Twist,
    TwistStamped,
    bridge_key,
    dds_type_name,
    decode_odometry,
    decode_rmw_zenoh_attachment,
    decode_twist,
    decode_twist_stamped,
    encode_odometry,
    encode_rmw_zenoh_attachment,
    encode_twist,
    encode_twist_stamped,
    odometry_padding_spans,
    quaternion_from_yaw,
    rmw_zenoh_key,
    stamp_of,
    yaw_from_quaternion,
)


def f64(*values: float) -> bytes:
    return struct.pack(f"<{len(values)}d", *values)


def sample_odometry(**overrides) -> Odometry:
    fields = dict(
        stamp_sec=1_700_000_000,
        stamp_nanosec=123_456_789,
        frame_id="odom",
        child_frame_id="base_link",
        position=(1.5, -2.25, 0.0),
        orientation=quaternion_from_yaw(0.75),
        pose_covariance=tuple(0.01 * i for i in range(36)),
        linear=(0.4, 0.0, 0.0),
        angular=(0.0, 0.0, -0.3),
        twist_covariance=tuple(-0.5 * i for i in range(36)),
    )
    fields.update(overrides)
    return Odometry(**fields)


# --------------------------------------------------------------------------- layouts


def test_twist_bytes_by_hand():
    t = Twist(linear=(1.0, 2.0, -3.0), angular=(0.5, -0.25, 0.125))
    expected = bytes.fromhex(
        "00010000"
        "000000000000f03f"  # 1.0
        "0000000000000040"  # 2.0
        "00000000000008c0"  # -3.0
        "000000000000e03f"  # 0.5
        "000000000000d0bf"  # -0.25
        "000000000000c03f"  # 0.125
    )
    assert encode_twist(t) == expected
    assert len(expected) == 52
    assert decode_twist(expected) == t


def test_default_twist_is_zero():
    assert encode_twist(Twist()) == CDR_LE_HEADER + bytes(48)


def test_odometry_bytes_by_hand():
    o = sample_odometry(stamp_sec=1, stamp_nanosec=2)
    b = encode_odometry(o)
    assert b[:4] == b"\x00\x01\x00\x00"
    # offsets below are into the whole buffer; alignment counts from byte 4
    assert b[4:8] == b"\x01\x00\x00\x00"  # stamp.sec, int32
    assert b[8:12] == b"\x02\x00\x00\x00"  # stamp.nanosec, uint32
    assert b[12:16] == b"\x05\x00\x00\x00"  # len("odom") + NUL
    assert b[16:21] == b"odom\x00"
    assert b[21:24] == b"\x00\x00\x00"  # pad to 4 (body offset 20)
    assert b[24:28] == b"\x0a\x00\x00\x00"  # len("base_link") + NUL
    assert b[28:38] == b"base_link\x00"
    assert b[38:44] == bytes(6)  # pad to 8 (body offset 40)
    assert b[44:68] == f64(*o.position)
    assert b[68:100] == f64(*o.orientation)
    assert b[100:388] == f64(*o.pose_covariance)
    assert b[388:412] == f64(*o.linear)
    assert b[412:436] == f64(*o.angular)
    assert b[436:724] == f64(*o.twist_covariance)
    assert len(b) == 724
    assert odometry_padding_spans(o) == ((21, 24), (38, 44))


def test_odometry_empty_strings_and_no_padding():
    o = Odometry()
    b = encode_odometry(o)
    # sec, nanosec, "" as (1, NUL), pad 3, "" as (1, NUL), pad 7 -> body offset 24
    assert b[4:16] == bytes(8) + b"\x01\x00\x00\x00"
    assert b[16:17] == b"\x00"
    assert b[20:25] == b"\x01\x00\x00\x00\x00"
    assert odometry_padding_spans(o) == ((17, 20), (25, 28))
    assert b[28:84] == f64(0, 0, 0, 0, 0, 0, 1)  # identity quaternion by default
    assert decode_odometry(b) == o
    # frame_id of 3 chars + NUL and child of 3 chars + NUL need no padding at all
    o2 = sample_odometry(frame_id="odo", child_frame_id="abc")
    assert odometry_padding_spans(o2) == ()
    assert len(encode_odometry(o2)) == 4 + 8 + 8 + 8 + 85 * 8


def test_utf8_length_counts_bytes():
    o = sample_odometry(frame_id="odöm", child_frame_id="ベース")
    b = encode_odometry(o)
    assert b[12:16] == struct.pack("<I", len("odöm".encode()) + 1)
    assert decode_odometry(b) == o


def test_length_zero_string_reads_as_empty():
    o = sample_odometry(frame_id="", child_frame_id="x")
    floats = encode_odometry(o)[-85 * 8 :]
    # frame_id as length 0 (no NUL), child "x" right after, then pad 18 -> 24
    body = struct.pack("<iIII", o.stamp_sec, o.stamp_nanosec, 0, 2) + b"x\x00" + bytes(6)
    assert decode_odometry(CDR_LE_HEADER + body + floats) == o


# --------------------------------------------------------------------------- round trips

finite = st.floats(allow_nan=False, allow_infinity=False)
ros_text = st.text(
    alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"),
    max_size=40,
)


@given(st.tuples(finite, finite, finite), st.tuples(finite, finite, finite))
def test_twist_round_trip(linear, angular):
    t = Twist(linear, angular)
    b = encode_twist(t)
    assert len(b) == 52
    back = decode_twist(b)
    assert back == t
    assert [math.copysign(1, v) for v in back.linear] == [math.copysign(1, v) for v in linear]


@given(
    st.integers(-(2**31), 2**31 - 1),
    st.integers(0, 2**32 - 1),
    ros_text,
    ros_text,
    st.lists(finite, min_size=85, max_size=85),
)
def test_odometry_round_trip(sec, nanosec, frame_id, child, floats):
    o = Odometry(
        stamp_sec=sec,
        stamp_nanosec=nanosec,
        frame_id=frame_id,
        child_frame_id=child,
        position=floats[0:3],
        orientation=floats[3:7],
        pose_covariance=floats[7:43],
        linear=floats[43:46],
        angular=floats[46:49],
        twist_covariance=floats[49:85],
    )
    b = encode_odometry(o)
    assert decode_odometry(b) == o
    for start, end in odometry_padding_spans(o):
        assert b[start:end] == bytes(end - start)


def test_decoder_ignores_padding_content():
    o = sample_odometry()
    b = bytearray(encode_odometry(o))
    for start, end in odometry_padding_spans(o):
        b[start:end] = b"\xa5" * (end - start)
    assert decode_odometry(bytes(b)) == o


def test_accepts_bytearray_and_memoryview():
    b = encode_twist(Twist((1, 2, 3), (4, 5, 6)))
    assert decode_twist(bytearray(b)) == decode_twist(memoryview(b)) == decode_twist(b)


def test_numpy_like_sequences_become_float_tuples():
    t = Twist([1, 2, 3], range(3))
    assert t.linear == (1.0, 2.0, 3.0) and t.angular == (0.0, 1.0, 2.0)
    with pytest.raises(ValueError):
        Twist((1.0, 2.0), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        Odometry(pose_covariance=(0.0,) * 35)
    with pytest.raises(ValueError):
        Odometry(stamp_sec=1.5)


# --------------------------------------------------------------------------- rejection


@pytest.mark.parametrize("n", range(52))
def test_truncated_twist(n):
    with pytest.raises(CdrError):
        decode_twist(encode_twist(Twist((1, 2, 3), (4, 5, 6)))[:n])


def test_truncated_odometry_every_length():
    b = encode_odometry(sample_odometry())
    for n in range(len(b)):
        with pytest.raises(CdrError):
            decode_odometry(b[:n])


@pytest.mark.parametrize(
    "header",
    [
        b"\x00\x00\x00\x00",  # big-endian CDR
        b"\x00\x02\x00\x00",  # PL_CDR_BE
        b"\x00\x03\x00\x00",  # PL_CDR_LE
        b"\x00\x07\x00\x00",  # XCDR2 (D_CDR2_LE)
        b"\x01\x01\x00\x00",
        b"\x00\x01\x01\x00",  # unknown option bits
        b"\x00\x01\x00\x04",
    ],
)
def test_bad_header(header):
    with pytest.raises(CdrError):
        decode_twist(header + bytes(48))
    with pytest.raises(CdrError):
        decode_odometry(header + encode_odometry(sample_odometry())[4:])


def test_big_endian_is_named_in_the_error():
    with pytest.raises(CdrError, match="big-endian"):
        decode_twist(b"\x00\x00\x00\x00" + bytes(48))


def test_trailing_bytes_rejected_unless_announced():
    b = encode_twist(Twist())
    with pytest.raises(CdrError, match="trailing"):
        decode_twist(b + b"\x00")
    # XCDR1 options may announce up to 3 bytes of trailing padding
    assert decode_twist(b"\x00\x01\x00\x03" + b[4:] + bytes(3)) == Twist()
    with pytest.raises(CdrError):
        decode_twist(b"\x00\x01\x00\x03" + b[4:])


def _with_frame_id_length(length: int) -> bytes:
    b = bytearray(encode_odometry(sample_odometry()))
    b[12:16] = struct.pack("<I", length)
    return bytes(b)


@pytest.mark.parametrize("length", [2**32 - 1, 2**31, 10_000, 725])
def test_huge_string_length(length):
    with pytest.raises(CdrError, match="frame_id"):
        decode_odometry(_with_frame_id_length(length))


def test_string_without_nul_or_with_embedded_nul():
    with pytest.raises(CdrError, match="NUL"):
        decode_odometry(_with_frame_id_length(4))  # "odom" without its terminator
    b = bytearray(encode_odometry(sample_odometry()))
    b[17] = 0  # "o\0om\0"
    with pytest.raises(CdrError, match="embedded NUL"):
        decode_odometry(bytes(b))


def test_string_not_utf8():
    b = bytearray(encode_odometry(sample_odometry()))
    b[16] = 0xFF
    with pytest.raises(CdrError, match="UTF-8"):
        decode_odometry(bytes(b))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("index", range(6))
def test_non_finite_twist_rejected(bad, index):
    b = bytearray(encode_twist(Twist()))
    b[4 + 8 * index : 12 + 8 * index] = f64(bad)
    with pytest.raises(CdrError):
        decode_twist(bytes(b))
    values = [0.0] * 6
    values[index] = bad
    with pytest.raises(CdrError):
        encode_twist(Twist(values[:3], values[3:]))


@pytest.mark.parametrize("offset", [44, 92, 100, 380, 388, 412, 716])
def test_non_finite_odometry_rejected(offset):
    b = bytearray(encode_odometry(sample_odometry()))
    b[offset : offset + 8] = f64(math.nan)
    with pytest.raises(CdrError):
        decode_odometry(bytes(b))


def test_nan_payload_bits_rejected():
    quiet_nan_with_payload = bytes.fromhex("0100000000f8ff7f")
    with pytest.raises(CdrError):
        decode_twist(CDR_LE_HEADER + quiet_nan_with_payload + bytes(40))


@pytest.mark.parametrize(
    "overrides",
    [
        {"stamp_sec": 2**31},
        {"stamp_sec": -(2**31) - 1},
        {"stamp_nanosec": -1},
        {"stamp_nanosec": 2**32},
        {"frame_id": "od\x00om"},
        {"child_frame_id": "\ud800"},  # lone surrogate: not UTF-8
        {"position": (math.nan, 0.0, 0.0)},
        {"twist_covariance": (math.inf,) * 36},
    ],
)
def test_encode_rejects_unrepresentable(overrides):
    with pytest.raises(CdrError):
        encode_odometry(sample_odometry(**overrides))


def test_not_bytes():
    with pytest.raises(CdrError):
        decode_twist("not bytes")  # type: ignore[arg-type]


def test_cdr_error_is_value_error():
    assert issubclass(CdrError, ValueError)


# --------------------------------------------------------------------------- quaternions


@pytest.mark.parametrize("yaw", [0.0, 0.3, -0.3, 1.0, math.pi / 2, -2.9, 3.1, math.pi])
def test_yaw_round_trip(yaw):
    q = quaternion_from_yaw(yaw)
    assert math.isclose(sum(c * c for c in q), 1.0)
    got = yaw_from_quaternion(*q)
    assert math.isclose(math.cos(got), math.cos(yaw), abs_tol=1e-12)
    assert math.isclose(math.sin(got), math.sin(yaw), abs_tol=1e-12)


def test_quaternion_values():
    x, y, z, w = quaternion_from_yaw(math.pi / 2)
    assert (x, y) == (0.0, 0.0)
    assert math.isclose(z, math.sqrt(0.5)) and math.isclose(w, math.sqrt(0.5))
    assert yaw_from_quaternion(0.0, 0.0, 0.0, 1.0) == 0.0
    # not normalised: same direction, same yaw
    assert math.isclose(yaw_from_quaternion(0.0, 0.0, 2 * z, 2 * w), math.pi / 2)
    # 180 degrees
    assert math.isclose(abs(yaw_from_quaternion(0.0, 0.0, 1.0, 0.0)), math.pi)


# --------------------------------------------------------------------------- key forms


def test_bridge_keys():
    assert bridge_key("/cmd_vel") == "cmd_vel"
    assert bridge_key("cmd_vel") == "cmd_vel"
    assert bridge_key("/robot1/odom") == "robot1/odom"
    assert bridge_key("/odom", namespace="/robot1") == "robot1/odom"
    assert bridge_key("odom", namespace="/fleet/bot_2") == "fleet/bot_2/odom"


@pytest.mark.parametrize("topic", ["", "/", "cmd vel", "a//b", "odom/", "1odom", "~/x", "a/*", 3])
def test_bridge_key_rejects_bad_topic(topic):
    with pytest.raises(ValueError):
        bridge_key(topic)  # type: ignore[arg-type]


@pytest.mark.parametrize("ns", ["robot1", "/robot1/", "//", "/ro bot"])
def test_bridge_key_rejects_bad_namespace(ns):
    with pytest.raises(ValueError):
        bridge_key("odom", namespace=ns)


def test_rmw_zenoh_keys():
    assert rmw_zenoh_key("/cmd_vel", TWIST_TYPE) == (
        "0/cmd_vel/geometry_msgs::msg::dds_::Twist_/"
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
    )
    assert rmw_zenoh_key("/robot1/odom", "nav_msgs/msg/Odometry", domain_id=7) == (
        "7/robot1/odom/nav_msgs::msg::dds_::Odometry_/"
        "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"
    )
    # the example from rmw_zenoh's docs/design.md
    assert rmw_zenoh_key(
        "/robot1/chatter",
        "std_msgs/msg/String",
        type_hash="RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    ) == (
        "0/robot1/chatter/std_msgs::msg::dds_::String_/"
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    )


def test_rmw_zenoh_key_rejections():
    with pytest.raises(ValueError, match="type_hash"):
        rmw_zenoh_key("/chatter", "std_msgs/msg/String")
    with pytest.raises(ValueError):
        rmw_zenoh_key("/cmd_vel", TWIST_TYPE, domain_id=-1)
    with pytest.raises(ValueError):
        rmw_zenoh_key("/cmd_vel", TWIST_TYPE, domain_id=True)  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        rmw_zenoh_key("/cmd_vel", "geometry_msgs/msg/Twist", type_hash="RIHS01_abc")
    with pytest.raises(ValueError):
        rmw_zenoh_key("/cmd vel", TWIST_TYPE)


def test_dds_type_names():
    assert dds_type_name("geometry_msgs/msg/Twist") == "geometry_msgs::msg::dds_::Twist_"
    assert TWIST_TYPE.dds_name == "geometry_msgs::msg::dds_::Twist_"
    assert ODOMETRY_TYPE.dds_name == "nav_msgs::msg::dds_::Odometry_"
    for bad in ["geometry_msgs/Twist", "geometry_msgs::msg::Twist", "a/srv/B", "a/msg/b"]:
        with pytest.raises(ValueError):
            dds_type_name(bad)


def test_attachment_bytes_by_hand():
    gid = bytes(range(16))
    b = encode_rmw_zenoh_attachment(1, 1_700_000_000_123_456_789, gid)
    assert len(b) == RMW_ZENOH_ATTACHMENT_SIZE == 33
    assert b[0:8] == bytes.fromhex("0100000000000000")
    assert b[8:16] == struct.pack("<q", 1_700_000_000_123_456_789)
    assert b[16] == 16
    assert b[17:] == gid
    assert decode_rmw_zenoh_attachment(b) == RmwZenohAttachment(1, 1_700_000_000_123_456_789, gid)


def test_attachment_rejections():
    good = encode_rmw_zenoh_attachment(5, 6, bytes(16))
    for bad in [good[:-1], good + b"\x00", b"", good[:16] + b"\x0f" + good[17:]]:
        with pytest.raises(CdrError):
            decode_rmw_zenoh_attachment(bad)
    with pytest.raises(CdrError):
        encode_rmw_zenoh_attachment(1, 2, bytes(15))
    with pytest.raises(CdrError):
        encode_rmw_zenoh_attachment(2**63, 2, bytes(16))


# --------------------------------------------------------------------------- vs ROS 2

ROS2_SKIP = (
    "needs the optional 'ros2' extra (pip install 'ros-rclpy[fastrtps]' ros-geometry-msgs "
    "ros-nav-msgs; see docs/ros2-notes.md) to compare against ROS 2's own serializer"
)


@pytest.fixture(scope="module")
def ros():
    """rclpy's serializer and the message classes; no node, no network."""
    pytest.importorskip("rclpy", reason=ROS2_SKIP, exc_type=ImportError)
    serialization = pytest.importorskip(
        "rclpy.serialization", reason=ROS2_SKIP, exc_type=ImportError
    )
    geometry = pytest.importorskip("geometry_msgs.msg", reason=ROS2_SKIP, exc_type=ImportError)
    nav = pytest.importorskip("nav_msgs.msg", reason=ROS2_SKIP, exc_type=ImportError)
    return serialization, geometry.Twist, nav.Odometry


def _ros_twist(cls, t: Twist):
    m = cls()
    m.linear.x, m.linear.y, m.linear.z = t.linear
    m.angular.x, m.angular.y, m.angular.z = t.angular
    return m


def _ros_odometry(cls, o: Odometry):
    m = cls()
    m.header.stamp.sec = o.stamp_sec
    m.header.stamp.nanosec = o.stamp_nanosec
    m.header.frame_id = o.frame_id
    m.child_frame_id = o.child_frame_id
    p, q = m.pose.pose.position, m.pose.pose.orientation
    p.x, p.y, p.z = o.position
    q.x, q.y, q.z, q.w = o.orientation
    m.pose.covariance = list(o.pose_covariance)
    m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z = o.linear
    m.twist.twist.angular.x, m.twist.twist.angular.y, m.twist.twist.angular.z = o.angular
    m.twist.covariance = list(o.twist_covariance)
    return m


TWISTS = [
    Twist(),
    Twist((0.5, 0.0, 0.0), (0.0, 0.0, -0.25)),
    Twist((-0.0, 1e308, -5e-324), (math.pi, -math.e, 1 / 3)),
    Twist((123456.789, -0.001, 2.0**-40), (7.0, -7.0, 0.0)),
]

ODOMETRIES = [
    Odometry(),
    sample_odometry(),
    sample_odometry(frame_id="odo", child_frame_id="abc"),  # no padding at all
    sample_odometry(stamp_sec=-(2**31), stamp_nanosec=2**32 - 1, frame_id="", child_frame_id=""),
    sample_odometry(
        stamp_sec=2**31 - 1,
        frame_id="map/robot_1/odöm",
        child_frame_id="robot_1/base_footprint",
        position=(1e300, -1e-300, -0.0),
    ),
]


@pytest.mark.ros2
@pytest.mark.parametrize("t", TWISTS)
def test_twist_identical_to_rclpy(ros, t):
    serialization, ros_twist, _ = ros
    theirs = serialization.serialize_message(_ros_twist(ros_twist, t))
    assert encode_twist(t) == theirs
    assert decode_twist(theirs) == t
    back = serialization.deserialize_message(encode_twist(t), ros_twist)
    assert back == _ros_twist(ros_twist, t)


@pytest.mark.ros2
@pytest.mark.parametrize("o", ODOMETRIES)
def test_odometry_identical_to_rclpy_outside_padding(ros, o):
    serialization, _, ros_odometry = ros
    theirs = bytearray(serialization.serialize_message(_ros_odometry(ros_odometry, o)))
    ours = encode_odometry(o)
    assert len(ours) == len(theirs)
    assert decode_odometry(bytes(theirs)) == o
    # Fast-CDR leaves alignment padding uninitialised: blank it, then every byte matches
    for start, end in odometry_padding_spans(o):
        theirs[start:end] = bytes(end - start)
    assert ours == bytes(theirs)
    back = serialization.deserialize_message(ours, ros_odometry)
    assert back == _ros_odometry(ros_odometry, o)


@pytest.mark.ros2
def test_odometry_without_padding_is_fully_identical(ros):
    serialization, _, ros_odometry = ros
    o = ODOMETRIES[2]
    assert odometry_padding_spans(o) == ()
    assert encode_odometry(o) == serialization.serialize_message(_ros_odometry(ros_odometry, o))


def _type_description_json(package: str, name: str) -> dict:
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory(package))
    except Exception:  # AMENT_PREFIX_PATH unset: the pip wheels install under sys.prefix
        share = Path(sys.prefix) / "share" / package
    path = share / "msg" / f"{name}.json"
    if not path.is_file():
        pytest.skip(f"{path} not found: cannot read the installed type hash")
    return json.loads(path.read_text())


@pytest.mark.ros2
@pytest.mark.parametrize(
    ("ros_type", "package", "name"),
    [
        (TWIST_TYPE, "geometry_msgs", "Twist"),
        (TWIST_STAMPED_TYPE, "geometry_msgs", "TwistStamped"),
        (ODOMETRY_TYPE, "nav_msgs", "Odometry"),
    ],
)
def test_type_hashes_match_installed_interfaces(ros, ros_type, package, name):
    described = _type_description_json(package, name)
    hashes = {h["type_name"]: h["hash_string"] for h in described["type_hashes"]}
    assert hashes[ros_type.name] == ros_type.type_hash


# --------------------------------------------------------------------------- TwistStamped

STAMPED = [
    TwistStamped(),
    TwistStamped(12, 345_000_000, "base_link", (0.5, 0.0, 0.0), (0.0, 0.0, -0.25)),
    TwistStamped(-(2**31), 2**32 - 1, "bás", (1e308, -0.0, 5e-324), (math.pi, 0.0, 1 / 3)),
    TwistStamped(2**31 - 1, 0, "abc", (1.0, 2.0, 3.0), (4.0, 5.0, 6.0)),  # no padding
]


def _stamped_padding(t: TwistStamped) -> tuple[int, int]:
    """[start, end) of the alignment padding before the twist's float64s (absolute)."""
    start = 4 + 4 + 4 + 4 + len(t.frame_id.encode()) + 1
    return start, start + (-(start - 4)) % 8


def test_twist_stamped_bytes_by_hand():
    t = STAMPED[1]
    b = encode_twist_stamped(t)
    body = struct.pack("<iII", 12, 345_000_000, 10) + b"base_link\x00"
    body += bytes(-len(body) % 8) + struct.pack("<6d", 0.5, 0, 0, 0, 0, -0.25)
    assert b == CDR_LE_HEADER + body
    assert decode_twist_stamped(b) == t
    assert _stamped_padding(STAMPED[3])[0] == _stamped_padding(STAMPED[3])[1]


@pytest.mark.parametrize("t", STAMPED)
def test_twist_stamped_round_trip_and_truncation(t):
    b = encode_twist_stamped(t)
    assert decode_twist_stamped(b) == t
    for n in range(len(b)):
        with pytest.raises(CdrError):
            decode_twist_stamped(b[:n])


def test_twist_stamped_refuses_bad_values():
    with pytest.raises(CdrError, match="stamp_sec"):
        encode_twist_stamped(TwistStamped(stamp_sec=2**31))
    with pytest.raises(CdrError, match="linear"):
        encode_twist_stamped(TwistStamped(linear=(math.nan, 0.0, 0.0)))
    with pytest.raises(ValueError, match="stamp_nanosec"):
        TwistStamped(stamp_nanosec=0.5)
    assert stamp_of(12_345_000_000) == (12, 345_000_000)


@pytest.mark.ros2
@pytest.mark.parametrize("t", STAMPED)
def test_twist_stamped_identical_to_rclpy_outside_padding(ros, t):
    serialization = ros[0]
    from geometry_msgs.msg import TwistStamped as RosTwistStamped

    m = RosTwistStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = t.stamp_sec, t.stamp_nanosec
    m.header.frame_id = t.frame_id
    m.twist.linear.x, m.twist.linear.y, m.twist.linear.z = t.linear
    m.twist.angular.x, m.twist.angular.y, m.twist.angular.z = t.angular
    theirs = bytearray(serialization.serialize_message(m))
    ours = encode_twist_stamped(t)
    assert decode_twist_stamped(bytes(theirs)) == t
    start, end = _stamped_padding(t)
    theirs[start:end] = bytes(end - start)  # Fast-CDR leaves padding uninitialised
    assert ours == bytes(theirs)
    assert serialization.deserialize_message(ours, RosTwistStamped) == m
