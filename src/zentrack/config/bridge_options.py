"""Options and frame conventions of the ROS 2 robot bridge (pure: no Zenoh, no rclpy).

A scenario's ``[robots.backend_options]`` table (``backend = "ros2"``) and the flags of
``zentrack bridge ros2`` map onto :class:`BridgeOptions`; the flags win.  Parsing is strict
(msgspec, by the annotations: ``control/config.py``): an unknown option, a wrong type or a
value out of range is a :class:`ValueError` naming the option (``depth: must be >= 1, got 0``),
so ``zentrack launch`` refuses the scenario before it starts anything.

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
  body velocity does not depend on where the frames are); the commanded Twist (or
  TwistStamped, ``cmd_vel_type``, in ``cmd_frame_id``) carries v in ``linear.x`` and ω in
  ``angular.z``, everything else 0.
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass
from typing import Annotated, Any, Literal, NamedTuple

import msgspec

from zentrack.control.config import convert
from zentrack.control.kinematics import BasePose
from zentrack.messages.ros2 import yaw_from_quaternion

Transport = Literal["rclpy", "zenoh-ros2dds", "rmw-zenoh"]
#: the message on ``cmd_vel``: ROS 2 Jazzy's diff_drive_controller takes TwistStamped
CmdVelType = Literal["Twist", "TwistStamped"]
CMD_VEL_TYPES: tuple[str, ...] = typing.get_args(CmdVelType)
Reliability = Literal["reliable", "best_effort"]
TRANSPORTS: tuple[str, ...] = typing.get_args(Transport)
RELIABILITIES: tuple[str, ...] = typing.get_args(Reliability)


@dataclass(frozen=True)
class BridgeOptions:
    #: how ROS 2 is reached: ``rclpy`` (a ROS 2 node over DDS; needs the ``ros2`` extra),
    #: ``zenoh-ros2dds`` (CDR on zenoh-bridge-ros2dds keys), ``rmw-zenoh`` (CDR on rmw_zenoh
    #: keys, with its attachment) — the last two over zentrack's own Zenoh session
    transport: Transport = "rclpy"
    #: ROS namespace of the robot's topics ("" = none): "/robot1" → /robot1/cmd_vel
    namespace: str = ""
    cmd_vel: str = "cmd_vel"
    #: ``TwistStamped``: stamped with the robot's clock (rclpy: the node's clock, so
    #: ``use_sim_time`` holds; the Zenoh transports: the system clock, ROS time's default)
    #: in ``cmd_frame_id``
    cmd_vel_type: CmdVelType = "Twist"
    cmd_frame_id: str = "base_link"
    odom: str = "odom"
    #: QoS.  A best-effort subscriber matches reliable and best-effort publishers alike; a
    #: reliable publisher matches both kinds of subscriber
    odom_reliability: Reliability = "best_effort"
    cmd_vel_reliability: Reliability = "reliable"
    depth: Annotated[int, msgspec.Meta(ge=1, le=1000)] = 10
    #: odometry older than this (receive time, s) → no pose, zero Twist until it is back
    odom_timeout: Annotated[float, msgspec.Meta(gt=0)] = 0.5
    #: "odom" | "start" | (x, y, theta): see the module doc
    origin: Literal["odom", "start"] | tuple[float, float, float] = "odom"
    base_offset: float = 0.0
    #: DDS domain (rclpy; None: ROS_DOMAIN_ID or 0), the rmw_zenoh key's domain
    domain_id: Annotated[int, msgspec.Meta(ge=0, le=232)] | None = None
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
    """The ROS 2 name rules of the options (the types and ranges are the annotations')."""
    for name in ("cmd_vel", "odom"):
        v = getattr(o, name)
        if not _name_ok(v):
            raise ValueError(f"{name}: not a valid ROS 2 topic name: {v!r}")
    for name in ("namespace", "bridge_namespace"):
        v = getattr(o, name)
        if v not in ("", "/") and (not v.startswith("/") or not _name_ok(v)):
            raise ValueError(f"{name}: an absolute ROS 2 name like '/robot1', got {v!r}")
    if o.node_name and not (o.node_name.isidentifier() and o.node_name.isascii()):
        raise ValueError(f"node_name: letters, digits and '_', got {o.node_name!r}")


def parse_options(table: dict[str, Any] | None, **flags: Any) -> BridgeOptions:
    """Options from a ``backend_options`` table, then the flags that are not None; a
    :class:`~zentrack.control.config.ConfigError` (a ValueError) names the option."""
    values = {**(table or {}), **{k: v for k, v in flags.items() if v is not None}}
    return convert(values, BridgeOptions, "option")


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
