"""ROS 2 wire formats for ``geometry_msgs/msg/Twist``, ``geometry_msgs/msg/TwistStamped`` and
``nav_msgs/msg/Odometry``.

Pure Python (stdlib only; rclpy is never imported here). This module gives:

* Frozen dataclasses :class:`Twist`, :class:`TwistStamped` and :class:`Odometry` (flat,
  documented fields).
* A CDR codec: :func:`encode_twist`, :func:`decode_twist`, :func:`encode_twist_stamped`,
  :func:`decode_twist_stamped`, :func:`encode_odometry`, :func:`decode_odometry`.
* Planar-quaternion helpers :func:`yaw_from_quaternion`, :func:`quaternion_from_yaw`.
* Zenoh key expressions for ROS 2 traffic that is already on Zenoh, in both forms
  (:func:`bridge_key` and :func:`rmw_zenoh_key`), plus the rmw_zenoh attachment codec
  (:func:`encode_rmw_zenoh_attachment`, :func:`decode_rmw_zenoh_attachment`).

Wire format
-----------
What ROS 2 puts on the wire (rmw_fastrtps, rmw_cyclonedds and rmw_zenoh all use it,
and zenoh-bridge-ros2dds forwards it unchanged) is plain CDR (XCDR version 1),
little-endian, after a 4-byte encapsulation header ``00 01 00 00`` (representation
``CDR_LE``, then two option bytes). Each primitive is aligned to its own size (float64 to
8), counting from the first byte *after* the header. A string is a uint32 length that
counts the NUL terminator, then UTF-8 bytes, then the NUL.

``Twist`` is 52 bytes: the header, then six float64 (linear xyz, angular xyz).

``TwistStamped`` is the header, ``int32 sec``, ``uint32 nanosec``, ``frame_id``, padding to 8,
then the six float64 of the twist.

``Odometry`` is the header, then ``int32 sec``, ``uint32 nanosec``, ``frame_id``; padding
to 4; ``child_frame_id``; padding to 8; then 85 float64: position xyz, orientation xyzw,
36 pose covariance, linear xyz, angular xyz, 36 twist covariance.

Padding bytes: :func:`encode_odometry` writes zeros. ROS 2's own serializer (Fast-CDR,
behind ``rclpy.serialization.serialize_message``) leaves them *uninitialised*, so ROS
output can carry arbitrary bytes there; the decoder ignores their content. Every other
byte is identical to ROS 2's output (see ``tests/test_ros2_cdr.py``).
:func:`odometry_padding_spans` says where the padding is.

Decoding is strict. Every problem raises :class:`CdrError` (a ``ValueError``):

* shorter than the layout needs, or bytes left over after it;
* an encapsulation header other than ``00 01 ..`` (big-endian ``00 00`` is refused too),
  or option bytes other than the XCDR1 "trailing padding count" (``00 00``..``00 03``);
* a string whose length runs past the end of the buffer, has no NUL terminator, contains
  an embedded NUL or is not UTF-8 (a length of 0 is read as the empty string, as
  Fast-CDR does);
* a float64 that is NaN or infinite.

The encoders raise :class:`CdrError` too, for values the wire can't carry or ROS 2 would
reject: non-finite floats, integers out of range, strings with NUL.

Zenoh key expressions
---------------------
*zenoh-bridge-ros2dds* (eclipse-zenoh/zenoh-plugin-ros2dds): the key is the full ROS
name without its leading ``/``, prefixed by the bridge's ``namespace`` setting when that
is not ``/``. The payload is the raw CDR above, header included, with no attachment.
``bridge_key("/cmd_vel") == "cmd_vel"``,
``bridge_key("/odom", namespace="/robot1") == "robot1/odom"``.

*rmw_zenoh* (ros2/rmw_zenoh, ``docs/design.md`` and ``liveliness_utils.cpp``): the data
key is ``<domain_id>/<fully qualified name without leading and trailing "/">/<DDS type
name>/<type hash>``. The DDS type name is ``<pkg>::msg::dds_::<Name>_``. The type hash is
the REP-2016 ``RIHS01_`` string (sha256 of the type description) that rosidl generates.
For the two types here:

* ``geometry_msgs/msg/Twist``: ``geometry_msgs::msg::dds_::Twist_``,
  ``RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a``
* ``nav_msgs/msg/Odometry``: ``nav_msgs::msg::dds_::Odometry_``,
  ``RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0``

(read from the type-description JSON files in the ``ros-geometry-msgs`` /
``ros-nav-msgs`` 5.5.1 wheels, and equal to what rclpy's ``get_publishers_info_by_topic``
reports at run time. A hash covers field names and types only; a distro that changed
either would change it, and the key would no longer match.) So ``/cmd_vel`` on domain
0 is ``0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45...8d2a``.

Each rmw_zenoh sample carries a 33-byte attachment (zenoh-ext serialization): int64
sequence number (little-endian; starts at 1 per publisher), int64 source timestamp (ns
since the Unix epoch, little-endian), one byte with the GID length (always 16), then the
16-byte publisher GID. rmw_zenoh subscribers *drop* samples that have no attachment.
The GID rmw_zenoh makes itself is the XXH3-128 of the publisher's liveliness key; a
subscriber only copies it into ``message_info``, so any 16 stable bytes work.

Not covered here: the liveliness tokens
(``@ros2_lv/<domain>/<zid>/<nid>/<id>/MP/<enclave>/<ns>/<node>/<topic>/<type>/<hash>/<qos>``,
with ``/`` written as ``%``) that make a publisher appear in ``ros2 topic list``. They
are not needed for an rmw_zenoh subscriber to receive data. Also not covered: services,
and rmw_zenoh releases from before its zenoh 1.0 port (late 2024), whose attachment was
a key/value map (``sequence_number``, ``source_timestamp``, ``source_gid``) instead.

Why one file of ~600 lines: one CDR codec — the primitives (alignment, strings, sequences) and
the two messages built on them, the key forms and the attachment are used together by every
transport; split by message, the primitives would have to be shared or repeated.
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

__all__ = [
    "CDR_LE_HEADER",
    "ODOMETRY_TYPE",
    "RMW_ZENOH_ATTACHMENT_SIZE",
    "TWIST_STAMPED_TYPE",
    "TWIST_TYPE",
    "CdrError",
    "Odometry",
    "RmwZenohAttachment",
    "RosType",
    "Twist",
    "TwistStamped",
    "bridge_key",
    "dds_type_name",
    "decode_odometry",
    "decode_rmw_zenoh_attachment",
    "decode_twist",
    "decode_twist_stamped",
    "encode_odometry",
    "encode_rmw_zenoh_attachment",
    "encode_twist",
    "encode_twist_stamped",
    "odometry_padding_spans",
    "quaternion_from_yaw",
    "rmw_zenoh_key",
    "stamp_of",
    "yaw_from_quaternion",
]


class CdrError(ValueError):
    """Bytes that are not a valid encoding (or a value that can't be encoded)."""


#: Encapsulation header of little-endian plain CDR (XCDR1), with zero option bytes.
CDR_LE_HEADER = b"\x00\x01\x00\x00"

_HDR = 4
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1
_UINT32_MAX = 2**32 - 1
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


# --------------------------------------------------------------------------- messages


def _vec(value: Sequence[float], n: int, name: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except TypeError as exc:
        raise ValueError(f"{name}: expected {n} numbers, got {value!r}") from exc
    if len(out) != n:
        raise ValueError(f"{name}: expected {n} numbers, got {len(out)}")
    return out


_ZERO3 = (0.0, 0.0, 0.0)
_ZERO36 = (0.0,) * 36


@dataclass(frozen=True)
class Twist:
    """``geometry_msgs/msg/Twist``.

    ``linear``: (x, y, z) in m/s; ``angular``: (x, y, z) in rad/s. For a planar
    differential-drive robot only ``linear[0]`` (forward speed) and ``angular[2]``
    (yaw rate) matter. Sequences (lists, numpy arrays) are turned into float tuples.
    """

    linear: tuple[float, float, float] = _ZERO3
    angular: tuple[float, float, float] = _ZERO3

    def __post_init__(self) -> None:
        object.__setattr__(self, "linear", _vec(self.linear, 3, "linear"))
        object.__setattr__(self, "angular", _vec(self.angular, 3, "angular"))


@dataclass(frozen=True)
class TwistStamped:
    """``geometry_msgs/msg/TwistStamped`` (what ROS 2 Jazzy's diff_drive_controller takes on
    ``cmd_vel`` by default), flattened: ``header.stamp`` (``stamp_sec`` int32,
    ``stamp_nanosec`` uint32), ``header.frame_id``, then the twist's ``linear`` and ``angular``.
    """

    stamp_sec: int = 0
    stamp_nanosec: int = 0
    frame_id: str = ""
    linear: tuple[float, float, float] = _ZERO3
    angular: tuple[float, float, float] = _ZERO3

    def __post_init__(self) -> None:
        object.__setattr__(self, "linear", _vec(self.linear, 3, "linear"))
        object.__setattr__(self, "angular", _vec(self.angular, 3, "angular"))
        _check_header(self)


def _check_header(m: TwistStamped | Odometry) -> None:
    """The header fields of a stamped message: ints (an integral float is taken), a str."""
    for name in ("stamp_sec", "stamp_nanosec"):
        v = getattr(m, name)
        if isinstance(v, bool) or not isinstance(v, int):
            try:
                iv = int(v)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{name}: expected an int, got {v!r}") from exc
            if iv != v:
                raise ValueError(f"{name}: expected an int, got {v!r}")
            object.__setattr__(m, name, iv)
    for name in ("frame_id", "child_frame_id"):
        if hasattr(m, name) and not isinstance(getattr(m, name), str):
            raise ValueError(f"{name}: expected a str, got {getattr(m, name)!r}")


@dataclass(frozen=True)
class Odometry:
    """``nav_msgs/msg/Odometry``, flattened.

    Fields, in wire order:

    * ``stamp_sec`` (int32), ``stamp_nanosec`` (uint32): ``header.stamp``.
    * ``frame_id``: ``header.frame_id``, the frame of the pose (usually ``"odom"``).
    * ``child_frame_id``: the frame of the twist (usually ``"base_link"``).
    * ``position``: (x, y, z), m; ``pose.pose.position``.
    * ``orientation``: quaternion (x, y, z, w); ``pose.pose.orientation``. The default
      is the identity (0, 0, 0, 1), as in ROS 2.
    * ``pose_covariance``: 36 floats, row-major 6x6 over (x, y, z, rot x, rot y, rot z).
    * ``linear``, ``angular``: (x, y, z); ``twist.twist``, in ``child_frame_id``.
    * ``twist_covariance``: 36 floats, row-major 6x6, same order.
    """

    stamp_sec: int = 0
    stamp_nanosec: int = 0
    frame_id: str = ""
    child_frame_id: str = ""
    position: tuple[float, float, float] = _ZERO3
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    pose_covariance: tuple[float, ...] = field(default=_ZERO36)
    linear: tuple[float, float, float] = _ZERO3
    angular: tuple[float, float, float] = _ZERO3
    twist_covariance: tuple[float, ...] = field(default=_ZERO36)

    def __post_init__(self) -> None:
        for name, n in (
            ("position", 3),
            ("orientation", 4),
            ("pose_covariance", 36),
            ("linear", 3),
            ("angular", 3),
            ("twist_covariance", 36),
        ):
            object.__setattr__(self, name, _vec(getattr(self, name), n, name))
        _check_header(self)


# --------------------------------------------------------------------------- quaternions


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rotation about z, rad, in (-pi, pi]) of the quaternion (x, y, z, w).

    The quaternion need not be normalised. For a non-planar rotation this is the yaw of
    the z-y-x (yaw, pitch, roll) decomposition.
    """
    # w^2 + x^2 - y^2 - z^2 equals 1 - 2(y^2 + z^2) for a unit quaternion, and keeps the
    # ratio right (so the angle) for any scale
    return math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) for a rotation of ``yaw`` rad about z."""
    half = 0.5 * yaw
    return (0.0, 0.0, math.sin(half), math.cos(half))


# --------------------------------------------------------------------------- CDR writer


class _Writer:
    """Little-endian XCDR1 body writer; offsets count from the end of the header."""

    def __init__(self) -> None:
        self.buf = bytearray(CDR_LE_HEADER)
        self.padding: list[tuple[int, int]] = []  # absolute [start, end) in buf

    def align(self, n: int) -> None:
        pad = -(len(self.buf) - _HDR) % n
        if pad:
            self.padding.append((len(self.buf), len(self.buf) + pad))
            self.buf += bytes(pad)

    def int32(self, v: int, name: str) -> None:
        if not _INT32_MIN <= v <= _INT32_MAX:
            raise CdrError(f"{name}: {v} is out of int32 range")
        self.align(4)
        self.buf += struct.pack("<i", v)

    def uint32(self, v: int, name: str) -> None:
        if not 0 <= v <= _UINT32_MAX:
            raise CdrError(f"{name}: {v} is out of uint32 range")
        self.align(4)
        self.buf += struct.pack("<I", v)

    def string(self, s: str, name: str) -> None:
        if "\x00" in s:
            raise CdrError(f"{name}: a ROS 2 string cannot contain NUL")
        try:
            raw = s.encode("utf-8")
        except UnicodeEncodeError as exc:
            raise CdrError(f"{name}: not encodable as UTF-8") from exc
        self.uint32(len(raw) + 1, name)
        self.buf += raw + b"\x00"

    def float64s(self, values: Sequence[float], name: str) -> None:
        for v in values:
            if not math.isfinite(v):
                raise CdrError(f"{name}: non-finite value {v!r}")
        self.align(8)
        self.buf += struct.pack(f"<{len(values)}d", *values)


# --------------------------------------------------------------------------- CDR reader


class _Reader:
    def __init__(self, data: bytes | bytearray | memoryview, what: str) -> None:
        if not isinstance(data, bytes | bytearray | memoryview):
            raise CdrError(f"{what}: expected bytes, got {type(data).__name__}")
        self.data = bytes(data)
        self.what = what
        if len(self.data) < _HDR:
            raise CdrError(f"{what}: truncated: {len(self.data)} bytes, no encapsulation header")
        rep, opt = self.data[0:2], self.data[2:4]
        if rep == b"\x00\x00":
            raise CdrError(f"{what}: big-endian CDR (header 00 00) is not supported")
        if rep != b"\x00\x01":
            raise CdrError(
                f"{what}: encapsulation {rep.hex(' ')} is not plain little-endian CDR (00 01)"
            )
        if opt[0] != 0 or opt[1] & 0xFC:
            raise CdrError(f"{what}: unsupported encapsulation options {opt.hex(' ')}")
        self.trailing_padding = opt[1] & 0x03
        self.pos = _HDR

    def _need(self, n: int, name: str) -> None:
        if self.pos + n > len(self.data):
            raise CdrError(
                f"{self.what}: truncated reading {name}: need {n} bytes at offset "
                f"{self.pos}, have {len(self.data) - self.pos}"
            )

    def align(self, n: int, name: str) -> None:
        pad = -(self.pos - _HDR) % n
        self._need(pad, name)
        self.pos += pad  # padding content is not checked: Fast-CDR leaves it uninitialised

    def int32(self, name: str) -> int:
        self.align(4, name)
        self._need(4, name)
        (v,) = struct.unpack_from("<i", self.data, self.pos)
        self.pos += 4
        return int(v)

    def uint32(self, name: str) -> int:
        self.align(4, name)
        self._need(4, name)
        (v,) = struct.unpack_from("<I", self.data, self.pos)
        self.pos += 4
        return int(v)

    def string(self, name: str) -> str:
        n = self.uint32(f"{name} length")
        if n == 0:
            return ""
        if n > len(self.data) - self.pos:
            raise CdrError(
                f"{self.what}: {name}: string length {n} runs past the end "
                f"({len(self.data) - self.pos} bytes left)"
            )
        raw = self.data[self.pos : self.pos + n]
        self.pos += n
        if raw[-1] != 0:
            raise CdrError(f"{self.what}: {name}: string is not NUL-terminated")
        body = raw[:-1]
        if 0 in body:
            raise CdrError(f"{self.what}: {name}: string contains an embedded NUL")
        try:
            return body.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise CdrError(f"{self.what}: {name}: string is not valid UTF-8") from exc

    def float64s(self, n: int, name: str) -> tuple[float, ...]:
        self.align(8, name)
        self._need(8 * n, name)
        values = struct.unpack_from(f"<{n}d", self.data, self.pos)
        self.pos += 8 * n
        for i, v in enumerate(values):
            if not math.isfinite(v):
                raise CdrError(f"{self.what}: {name}[{i}] is {v!r}")
        return tuple(float(v) for v in values)

    def vec3(self, name: str) -> tuple[float, float, float]:
        x, y, z = self.float64s(3, name)
        return x, y, z

    def quat(self, name: str) -> tuple[float, float, float, float]:
        x, y, z, w = self.float64s(4, name)
        return x, y, z, w

    def finish(self) -> None:
        left = len(self.data) - self.pos
        if left != self.trailing_padding:
            raise CdrError(
                f"{self.what}: {left} unexpected trailing bytes after the message "
                f"(header announces {self.trailing_padding} bytes of padding)"
            )


# --------------------------------------------------------------------------- codecs


def encode_twist(t: Twist) -> bytes:
    """``geometry_msgs/msg/Twist`` as CDR bytes (52 bytes, header included)."""
    w = _Writer()
    w.float64s(t.linear, "linear")
    w.float64s(t.angular, "angular")
    return bytes(w.buf)


def decode_twist(data: bytes | bytearray | memoryview) -> Twist:
    """Parse CDR bytes of a ``geometry_msgs/msg/Twist``; raises :class:`CdrError`."""
    r = _Reader(data, "Twist")
    linear = r.vec3("linear")
    angular = r.vec3("angular")
    r.finish()
    return Twist(linear, angular)


def encode_twist_stamped(t: TwistStamped) -> bytes:
    """``geometry_msgs/msg/TwistStamped`` as CDR bytes."""
    w = _Writer()
    w.int32(t.stamp_sec, "stamp_sec")
    w.uint32(t.stamp_nanosec, "stamp_nanosec")
    w.string(t.frame_id, "frame_id")
    w.float64s(t.linear, "linear")
    w.float64s(t.angular, "angular")
    return bytes(w.buf)


def decode_twist_stamped(data: bytes | bytearray | memoryview) -> TwistStamped:
    """Parse CDR bytes of a ``geometry_msgs/msg/TwistStamped``; raises :class:`CdrError`."""
    r = _Reader(data, "TwistStamped")
    sec = r.int32("stamp_sec")
    nanosec = r.uint32("stamp_nanosec")
    frame_id = r.string("frame_id")
    linear = r.vec3("linear")
    angular = r.vec3("angular")
    r.finish()
    return TwistStamped(sec, nanosec, frame_id, linear, angular)


def stamp_of(t_ns: int) -> tuple[int, int]:
    """A time in nanoseconds as ``builtin_interfaces/Time`` (sec, nanosec)."""
    sec, nanosec = divmod(t_ns, 1_000_000_000)
    return sec, nanosec


def _write_odometry(o: Odometry) -> _Writer:
    w = _Writer()
    w.int32(o.stamp_sec, "stamp_sec")
    w.uint32(o.stamp_nanosec, "stamp_nanosec")
    w.string(o.frame_id, "frame_id")
    w.string(o.child_frame_id, "child_frame_id")
    w.float64s(o.position, "position")
    w.float64s(o.orientation, "orientation")
    w.float64s(o.pose_covariance, "pose_covariance")
    w.float64s(o.linear, "linear")
    w.float64s(o.angular, "angular")
    w.float64s(o.twist_covariance, "twist_covariance")
    return w


def encode_odometry(o: Odometry) -> bytes:
    """``nav_msgs/msg/Odometry`` as CDR bytes (header included, padding zeroed)."""
    return bytes(_write_odometry(o).buf)


def odometry_padding_spans(o: Odometry) -> tuple[tuple[int, int], ...]:
    """Alignment-padding byte ranges ``[start, end)`` of ``encode_odometry(o)``.

    Offsets are into the whole buffer (header included). These are the only bytes in
    which ROS 2's own serializer may differ (it leaves them uninitialised).
    """
    return tuple(_write_odometry(o).padding)


def decode_odometry(data: bytes | bytearray | memoryview) -> Odometry:
    """Parse CDR bytes of a ``nav_msgs/msg/Odometry``; raises :class:`CdrError`."""
    r = _Reader(data, "Odometry")
    sec = r.int32("stamp_sec")
    nanosec = r.uint32("stamp_nanosec")
    frame_id = r.string("frame_id")
    child_frame_id = r.string("child_frame_id")
    position = r.vec3("position")
    orientation = r.quat("orientation")
    pose_cov = r.float64s(36, "pose_covariance")
    linear = r.vec3("linear")
    angular = r.vec3("angular")
    twist_cov = r.float64s(36, "twist_covariance")
    r.finish()
    return Odometry(
        stamp_sec=sec,
        stamp_nanosec=nanosec,
        frame_id=frame_id,
        child_frame_id=child_frame_id,
        position=position,
        orientation=orientation,
        pose_covariance=pose_cov,
        linear=linear,
        angular=angular,
        twist_covariance=twist_cov,
    )


# --------------------------------------------------------------------------- key forms


@dataclass(frozen=True)
class RosType:
    """A ROS 2 message type as rmw_zenoh names it on the wire."""

    name: str  # e.g. "geometry_msgs/msg/Twist"
    type_hash: str  # REP-2016 "RIHS01_<64 hex>"

    @property
    def dds_name(self) -> str:
        return dds_type_name(self.name)


TWIST_TYPE = RosType(
    "geometry_msgs/msg/Twist",
    "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
)
ODOMETRY_TYPE = RosType(
    "nav_msgs/msg/Odometry",
    "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
)
TWIST_STAMPED_TYPE = RosType(
    "geometry_msgs/msg/TwistStamped",
    "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
)
_KNOWN_TYPES = {t.name: t for t in (TWIST_TYPE, TWIST_STAMPED_TYPE, ODOMETRY_TYPE)}

_TYPE_NAME_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/msg/([A-Z][A-Za-z0-9]*)$")
_TYPE_HASH_RE = re.compile(r"^RIHS01_[0-9a-f]{64}$")
_TOKEN_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def dds_type_name(ros_type: str) -> str:
    """``"pkg/msg/Name"`` -> ``"pkg::msg::dds_::Name_"`` (the DDS / rmw_zenoh type name)."""
    m = _TYPE_NAME_RE.match(ros_type)
    if not m:
        raise ValueError(f"not a ROS 2 message type name (pkg/msg/Name): {ros_type!r}")
    return f"{m.group(1)}::msg::dds_::{m.group(2)}_"


def _ros_name(name: str, what: str) -> str:
    """Validate a ROS 2 topic name (absolute or relative to ``/``); return it without '/'."""
    if not isinstance(name, str):
        raise ValueError(f"{what}: expected a str, got {name!r}")
    stripped = name[1:] if name.startswith("/") else name
    tokens = stripped.split("/")
    if not stripped or not all(_TOKEN_RE.match(t) for t in tokens):
        raise ValueError(
            f"{what}: {name!r} is not a valid ROS 2 name (tokens of [A-Za-z0-9_], "
            "not starting with a digit, separated by single '/', no trailing '/', no '~' or '{}')"
        )
    return stripped


def bridge_key(topic: str, namespace: str = "/") -> str:
    """Zenoh key under which zenoh-bridge-ros2dds routes the ROS 2 topic ``topic``.

    ``topic`` is the full ROS name as the DDS side sees it (``"/cmd_vel"``,
    ``"/robot1/odom"``; a leading ``/`` is optional). ``namespace`` is the bridge's
    ``namespace`` setting (default ``"/"``, i.e. none), which the bridge puts in front of
    every name it routes. Examples: ``bridge_key("/cmd_vel") == "cmd_vel"``,
    ``bridge_key("odom", namespace="/robot1") == "robot1/odom"``.
    """
    key = _ros_name(topic, "topic")
    if namespace != "/":
        if not isinstance(namespace, str) or not namespace.startswith("/"):
            raise ValueError(f"namespace: must start with '/', got {namespace!r}")
        key = f"{_ros_name(namespace, 'namespace')}/{key}"
    return key


def rmw_zenoh_key(
    topic: str,
    ros_type: RosType | str,
    domain_id: int = 0,
    type_hash: str | None = None,
) -> str:
    """Zenoh data key of a topic published by rmw_zenoh.

    ``<domain_id>/<topic without the leading '/'>/<pkg>::msg::dds_::<Name>_/<RIHS01 hash>``.

    ``topic`` is the fully qualified name, namespace included (``"/robot1/odom"``).
    ``ros_type`` is :data:`TWIST_TYPE`, :data:`ODOMETRY_TYPE`, or a type name; for other
    type names pass ``type_hash`` (the ``RIHS01_`` string). Example:
    ``rmw_zenoh_key("/cmd_vel", TWIST_TYPE) ==
    "0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45...8d2a"``.
    """
    if isinstance(domain_id, bool) or not isinstance(domain_id, int) or domain_id < 0:
        raise ValueError(f"domain_id: expected a non-negative int, got {domain_id!r}")
    if isinstance(ros_type, str):
        known = _KNOWN_TYPES.get(ros_type)
        if type_hash is None:
            if known is None:
                raise ValueError(f"no built-in type hash for {ros_type!r}: pass type_hash")
            type_hash = known.type_hash
        ros_type = RosType(ros_type, type_hash)
    elif type_hash is None:
        type_hash = ros_type.type_hash
    if not _TYPE_HASH_RE.match(type_hash):
        raise ValueError(f"type_hash: expected 'RIHS01_' + 64 hex digits, got {type_hash!r}")
    return f"{domain_id}/{_ros_name(topic, 'topic')}/{ros_type.dds_name}/{type_hash}"


# --------------------------------------------------------------------------- attachment

RMW_ZENOH_ATTACHMENT_SIZE = 8 + 8 + 1 + 16
_GID_SIZE = 16


@dataclass(frozen=True)
class RmwZenohAttachment:
    """The attachment rmw_zenoh puts on every published sample.

    ``sequence_number``: per publisher, from 1; ``source_timestamp_ns``: publish time, ns
    since the Unix epoch; ``source_gid``: 16 bytes identifying the publisher.
    """

    sequence_number: int
    source_timestamp_ns: int
    source_gid: bytes


def encode_rmw_zenoh_attachment(
    sequence_number: int, source_timestamp_ns: int, source_gid: bytes
) -> bytes:
    """The 33 attachment bytes: int64 LE, int64 LE, ``0x10``, 16 GID bytes."""
    for name, v in (
        ("sequence_number", sequence_number),
        ("source_timestamp_ns", source_timestamp_ns),
    ):
        if isinstance(v, bool) or not isinstance(v, int) or not _INT64_MIN <= v <= _INT64_MAX:
            raise CdrError(f"{name}: expected an int64, got {v!r}")
    gid = bytes(source_gid)
    if len(gid) != _GID_SIZE:
        raise CdrError(f"source_gid: expected {_GID_SIZE} bytes, got {len(gid)}")
    return struct.pack("<qqB", sequence_number, source_timestamp_ns, _GID_SIZE) + gid


def decode_rmw_zenoh_attachment(data: bytes | bytearray | memoryview) -> RmwZenohAttachment:
    """Parse an rmw_zenoh sample attachment; raises :class:`CdrError` unless exactly 33
    bytes with a GID length of 16."""
    raw = bytes(data)
    if len(raw) != RMW_ZENOH_ATTACHMENT_SIZE:
        raise CdrError(
            f"rmw_zenoh attachment: expected {RMW_ZENOH_ATTACHMENT_SIZE} bytes, got {len(raw)}"
        )
    seq, ts, gid_len = struct.unpack_from("<qqB", raw, 0)
    if gid_len != _GID_SIZE:
        raise CdrError(f"rmw_zenoh attachment: GID length {gid_len}, expected {_GID_SIZE}")
    return RmwZenohAttachment(seq, ts, raw[17:])
