"""Options and frame conventions of the ROS 2 robot bridge (pure: no Zenoh, no rclpy).

A scenario's ``[robots.backend_options]`` table (``backend = "ros2"``) and the flags of
``zentrack bridge ros2`` map onto :class:`BridgeOptions`; the flags win.  Parsing is strict:
an unknown option or a wrong type is a :class:`ValueError` naming the option, so
``zentrack launch`` refuses the scenario before it starts anything.

Frames (REP 103/105: x forward, z up, yaw counter-clockwise from x):

- the odometry is the pose of the robot's ``child_frame_id`` (usually ``base_link``) in its
  ``frame_id`` (usually ``odom``); zentrack's Pose is the *axle midpoint* in the scenario's
  world frame.  ``base_offset`` is where base_link sits ahead of the axle midpoint (m, along
  the heading; 0 when the driver's base_link is the rotation centre, as for wheel odometry);
- ``origin`` places the odom frame in the world frame: ``"odom"`` (the same frame: the
  trajectory is drawn in odometry coordinates), ``"start"`` (the robot's pose at the first
  odometry sample of the run *is* the scenario's start pose, wherever the robot was put
  down), or ``[x, y, theta]`` (the odom frame's pose in the world frame);
- v and ω are ``twist.twist.linear.x`` and ``twist.twist.angular.z`` (in the child frame: a
  body velocity does not depend on where the frames are); the commanded Twist carries v in
  ``linear.x`` and ω in ``angular.z``, everything else 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

from zentrack.control.kinematics import BasePose
from zentrack.messages.ros2 import yaw_from_quaternion

TRANSPORTS = ("rclpy", "zenoh-ros2dds", "rmw-zenoh")
RELIABILITIES = ("reliable", "best_effort")


@dataclass(frozen=True)
class BridgeOptions:
    #: how ROS 2 is reached: ``rclpy`` (a ROS 2 node over DDS; needs the ``ros2`` extra),
    #: ``zenoh-ros2dds`` (CDR on zenoh-bridge-ros2dds keys), ``rmw-zenoh`` (CDR on rmw_zenoh
    #: keys, with its attachment) — the last two over zentrack's own Zenoh session
    transport: str = "rclpy"
    #: ROS namespace of the robot's topics ("" = none): "/robot1" → /robot1/cmd_vel
    namespace: str = ""
    cmd_vel: str = "cmd_vel"
    odom: str = "odom"
    #: QoS.  A best-effort subscriber matches reliable and best-effort publishers alike; a
    #: reliable publisher matches both kinds of subscriber
    odom_reliability: str = "best_effort"
    cmd_vel_reliability: str = "reliable"
    depth: int = 10
    #: odometry older than this (receive time, s) → no pose, zero Twist until it is back
    odom_timeout: float = 0.5
    #: "odom" | "start" | (x, y, theta): see the module doc
    origin: str | tuple[float, float, float] = "odom"
    base_offset: float = 0.0
    #: DDS domain (rclpy; None: ROS_DOMAIN_ID or 0), the rmw_zenoh key's domain
    domain_id: int | None = None
    #: zenoh-bridge-ros2dds' own ``namespace`` setting (prefix of every key it routes)
    bridge_namespace: str = "/"
    #: the ROS node's name (rclpy; default zentrack_<robot>)
    node_name: str = ""

    def __post_init__(self) -> None:
        check(self)


def _name_ok(name: str) -> bool:
    tokens = (name[1:] if name.startswith("/") else name).split("/")
    return bool(name.strip("/")) and all(
        t
        and (t[0].isalpha() or t[0] == "_")
        and all(c.isalnum() or c == "_" for c in t)
        and t.isascii()
        for t in tokens
    )


def check(o: BridgeOptions) -> None:
    """Validate option values (types are checked by :func:`parse_options`)."""
    if o.transport not in TRANSPORTS:
        raise ValueError(f"transport: one of {TRANSPORTS}, got {o.transport!r}")
    for name in ("cmd_vel", "odom"):
        v = getattr(o, name)
        if not isinstance(v, str) or not _name_ok(v):
            raise ValueError(f"{name}: not a valid ROS 2 topic name: {v!r}")
    for name in ("namespace", "bridge_namespace"):
        v = getattr(o, name)
        if v not in ("", "/") and (not v.startswith("/") or not _name_ok(v)):
            raise ValueError(f"{name}: an absolute ROS 2 name like '/robot1', got {v!r}")
    for name in ("odom_reliability", "cmd_vel_reliability"):
        if getattr(o, name) not in RELIABILITIES:
            raise ValueError(f"{name}: one of {RELIABILITIES}, got {getattr(o, name)!r}")
    if not 1 <= o.depth <= 1000:
        raise ValueError(f"depth: 1 … 1000, got {o.depth}")
    if not (math.isfinite(o.odom_timeout) and o.odom_timeout > 0):
        raise ValueError(f"odom_timeout: must be > 0 (s), got {o.odom_timeout}")
    if not math.isfinite(o.base_offset):
        raise ValueError(f"base_offset: must be finite, got {o.base_offset}")
    if isinstance(o.origin, str):
        if o.origin not in ("odom", "start"):
            raise ValueError(f"origin: 'odom', 'start' or [x, y, theta], got {o.origin!r}")
    elif len(o.origin) != 3 or not all(math.isfinite(v) for v in o.origin):
        raise ValueError(f"origin: [x, y, theta] of finite numbers, got {list(o.origin)}")
    if o.domain_id is not None and not 0 <= o.domain_id <= 232:
        raise ValueError(f"domain_id: 0 … 232, got {o.domain_id}")
    if o.node_name and not (o.node_name.isidentifier() and o.node_name.isascii()):
        raise ValueError(f"node_name: letters, digits and '_', got {o.node_name!r}")


_NUMBER = (int, float)


def _typed(name: str, value: Any) -> Any:
    """One option value from TOML/JSON, type-checked."""
    if name in ("depth", "domain_id"):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{name}: expected an integer, got {value!r}")
        return value
    if name in ("odom_timeout", "base_offset"):
        if isinstance(value, bool) or not isinstance(value, _NUMBER):
            raise ValueError(f"{name}: expected a number, got {value!r}")
        return float(value)
    if name == "origin":
        if isinstance(value, str):
            return value
        if isinstance(value, list | tuple) and all(
            isinstance(v, _NUMBER) and not isinstance(v, bool) for v in value
        ):
            return tuple(float(v) for v in value)
        raise ValueError(f"origin: 'odom', 'start' or [x, y, theta], got {value!r}")
    if not isinstance(value, str):
        raise ValueError(f"{name}: expected a string, got {value!r}")
    return value


def parse_options(table: dict[str, Any] | None, **flags: Any) -> BridgeOptions:
    """Options from a ``backend_options`` table, then the flags that are not None."""
    known = [f.name for f in fields(BridgeOptions)]
    values: dict[str, Any] = {}
    for key, value in (table or {}).items():
        if key not in known:
            raise ValueError(f"{key}: unknown option (known: {known})")
        values[key] = _typed(key, value)
    for key, value in flags.items():
        if value is not None:
            values[key] = _typed(key, value)
    return BridgeOptions(**values)


def parse_origin_flag(text: str) -> str | tuple[float, float, float]:
    """``--origin odom|start|x,y,theta``."""
    if text in ("odom", "start"):
        return text
    try:
        parts = tuple(float(p) for p in text.split(","))
    except ValueError:
        raise ValueError(f"--origin: odom, start or x,y,theta, got {text!r}") from None
    if len(parts) != 3:
        raise ValueError(f"--origin: odom, start or x,y,theta, got {text!r}")
    return parts[0], parts[1], parts[2]


def resolve_topic(namespace: str, topic: str) -> str:
    """The fully qualified ROS name: a relative topic goes into the namespace."""
    if topic.startswith("/"):
        return topic
    ns = namespace.rstrip("/")
    return f"{ns}/{topic}" if ns else f"/{topic}"


class OdomSample(NamedTuple):
    """What the bridge keeps of one odometry message."""

    x: float  # child frame position in the odom frame (m)
    y: float
    yaw: float  # rad
    v: float  # twist.twist.linear.x (m/s)
    w: float  # twist.twist.angular.z (rad/s)
    received: float  # time.monotonic() at arrival


def odom_sample(
    position: tuple[float, ...],
    orientation: tuple[float, float, float, float],
    v: float,
    w: float,
    received: float,
) -> OdomSample:
    """Check and reduce one Odometry to the planar sample; ValueError if it can't be used
    (non-finite numbers, a zero quaternion).  Nothing invalid ever reaches the controllers."""
    nums = (*position[:2], *orientation, v, w)
    if not all(isinstance(n, float | int) and math.isfinite(n) for n in nums):
        raise ValueError(f"non-finite odometry: position {position[:2]}, v {v}, w {w}")
    qx, qy, qz, qw = orientation
    if qx * qx + qy * qy + qz * qz + qw * qw < 1e-12:
        raise ValueError("odometry orientation is the zero quaternion (no heading)")
    yaw = yaw_from_quaternion(qx, qy, qz, qw)
    return OdomSample(float(position[0]), float(position[1]), yaw, float(v), float(w), received)


def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class OdomFrame:
    """Odometry pose (child frame in the odom frame) → the axle midpoint in the world frame.

    The heading is unwrapped (continuous across ±π, like the simulator's)."""

    def __init__(self, origin: str | tuple[float, ...], base_offset: float, start: BasePose):
        self.base_offset = base_offset
        self.start = start
        self.tf: tuple[float, float, float] | None = None  # odom frame in world: x, y, theta
        if origin == "odom":
            self.tf = (0.0, 0.0, 0.0)
        elif not isinstance(origin, str):
            self.tf = (float(origin[0]), float(origin[1]), float(origin[2]))
        self._theta: float | None = None

    def axle(self, x: float, y: float, yaw: float) -> tuple[float, float]:
        """The axle midpoint in the odom frame."""
        return x - self.base_offset * math.cos(yaw), y - self.base_offset * math.sin(yaw)

    def to_world(self, x: float, y: float, yaw: float) -> BasePose:
        ax, ay = self.axle(x, y, yaw)
        if self.tf is None:  # origin = "start": this first sample is the start pose
            th = self.start.theta - yaw
            c, s = math.cos(th), math.sin(th)
            self.tf = (self.start.x - (c * ax - s * ay), self.start.y - (s * ax + c * ay), th)
        tx, ty, tth = self.tf
        c, s = math.cos(tth), math.sin(tth)
        theta = yaw + tth
        if self._theta is not None:
            theta = self._theta + wrap(theta - self._theta)
        self._theta = theta
        return BasePose(tx + c * ax - s * ay, ty + s * ax + c * ay, theta)


__all__ = [
    "RELIABILITIES",
    "TRANSPORTS",
    "BridgeOptions",
    "OdomFrame",
    "OdomSample",
    "odom_sample",
    "parse_options",
    "parse_origin_flag",
    "resolve_topic",
]
