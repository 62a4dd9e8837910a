"""``zentrack bridge ros2 --scenario FILE --robot r1 [--transport …]``: a real ROS 2 robot as a
zentrack robot component, drop-in for ``zentrack sim``.

It is the one robot process (components/robot_process.py: its config, :func:`run`; the
realtime loop of components/tick_loop.py, the same safety layer and selection) on the ROS 2
backend this module holds (:class:`RosRobot`, built by the ``ros2`` kind of
components/backend.py; a plugin's kind runs as ``zentrack bridge KIND``): it publishes Pose,
Applied and Events, subscribes ``cmd/*`` and ``select``, and on the ROS side subscribes
``nav_msgs/msg/Odometry`` (default ``odom``) and publishes ``geometry_msgs/msg/Twist``
(default ``cmd_vel``).  At each tick (1/T on the drift-free ticker) the latest odometry is
the pose; the decided command is sent at once.  Odometry older than ``odom_timeout``: no
pose, zero Twist every tick until it is back (Events ``odom_stale``/``odom_ok``).  The
deadman (``cmd_timeout``) and the end of the run (done, Ctrl-C, SIGTERM) send a zero Twist.

Transports (``--transport`` / ``backend_options.transport``):

- ``rclpy``: a ROS 2 node over DDS (optional extra: ``pip install -e '.[ros2]'``);
- ``zenoh-ros2dds``: raw CDR on the keys zenoh-bridge-ros2dds routes (``cmd_vel``,
  ``odom``, ``<bridge_namespace>/…``) over zentrack's own Zenoh session; no ROS install;
- ``rmw-zenoh``: raw CDR on rmw_zenoh data keys (``<domain>/<topic>/<type>/<hash>``), with
  rmw_zenoh's 33-byte attachment on what it publishes.

Malformed odometry (bad CDR, non-finite numbers, a zero quaternion) is dropped and counted per
key in the summary's ``rejected``; it never moves the robot.  A real robot runs in realtime
only.  Options, frames and safety: docs/robots.md.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import threading
import time
import uuid
from collections.abc import Callable
from typing import Any

import zenoh

from zentrack.components.backend import Backend
from zentrack.components.robot_process import add_robot_args, main_of
from zentrack.components.tick_loop import Outputs, Robot
from zentrack.config.backends import BUILTIN, backends
from zentrack.config.bridge_options import (
    CMD_VEL_TYPES,
    RELIABILITIES,
    TRANSPORTS,
    BridgeOptions,
    OdomFrame,
    OdomSample,
    odom_sample,
    parse_origin_flag,
    resolve_topic,
)
from zentrack.control import supervisor as sup
from zentrack.control.laws import PoseIn
from zentrack.control.spec import initial_pose
from zentrack.messages import ros2 as cdr
from zentrack.options import Parser, fail


class ZenohCdrLink:
    """ROS 2 traffic that is already on Zenoh: raw CDR on zenoh-bridge-ros2dds or rmw_zenoh
    keys, over the bridge's own session."""

    def __init__(
        self,
        session: zenoh.Session,
        opts: BridgeOptions,
        on_odom: Callable[[OdomSample], None],
        on_reject: Callable[[str, Exception | str], None],
    ) -> None:
        self._on_odom = on_odom
        self._on_reject = on_reject
        cmd_topic = resolve_topic(opts.namespace, opts.cmd_vel)
        odom_topic = resolve_topic(opts.namespace, opts.odom)
        self.rmw = opts.transport == "rmw-zenoh"
        self.stamped = opts.cmd_vel_type == "TwistStamped"
        self.frame_id = opts.cmd_frame_id
        if self.rmw:
            domain = opts.domain_id
            if domain is None:
                domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
            cmd_type = cdr.TWIST_STAMPED_TYPE if self.stamped else cdr.TWIST_TYPE
            self.cmd_where = cdr.rmw_zenoh_key(cmd_topic, cmd_type, domain)
            # any type hash: a distro whose Odometry hash differs still reaches us
            odom_key = cdr.rmw_zenoh_key(odom_topic, cdr.ODOMETRY_TYPE, domain)
            self.odom_where = odom_key.rsplit("/", 1)[0] + "/*"
            self._gid = uuid.uuid4().bytes
            self._seq = 0
        else:
            self.cmd_where = cdr.bridge_key(cmd_topic, opts.bridge_namespace)
            self.odom_where = cdr.bridge_key(odom_topic, opts.bridge_namespace)
        block = opts.cmd_vel_reliability == "reliable"
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self.pub = session.declare_publisher(self.cmd_where, congestion_control=cc, express=True)
        self.sub = session.declare_subscriber(self.odom_where, self._sample)
        self.description = (
            f"{opts.transport}: odom <- '{self.odom_where}', cmd_vel -> '{self.cmd_where}' "
            f"(ROS names {odom_topic}, {cmd_topic})"
        )

    def _sample(self, sample: zenoh.Sample) -> None:
        t = time.monotonic()
        key = str(sample.key_expr)
        try:
            o = cdr.decode_odometry(sample.payload.to_bytes())
            s = odom_sample(o.position, o.orientation, o.linear[0], o.angular[2], t)
        except ValueError as e:  # CdrError is a ValueError
            self._on_reject(key, e)
            return
        except Exception as e:  # anything else is still a bad sample, never a crash
            self._on_reject(key, f"{type(e).__name__}: {e}")
            return
        self._on_odom(s)

    def send(self, v: float, w: float) -> None:
        lin, ang = (v, 0.0, 0.0), (0.0, 0.0, w)
        if self.stamped:  # the system clock: ROS time unless a driver uses sim time
            sec, nanosec = cdr.stamp_of(time.time_ns())
            payload = cdr.encode_twist_stamped(
                cdr.TwistStamped(sec, nanosec, self.frame_id, lin, ang)
            )
        else:
            payload = cdr.encode_twist(cdr.Twist(lin, ang))
        if self.rmw:
            self._seq += 1
            att = cdr.encode_rmw_zenoh_attachment(self._seq, time.time_ns(), self._gid)
            self.pub.put(payload, attachment=att)
        else:
            self.pub.put(payload)

    def close(self) -> None:
        for x in (self.sub, self.pub):
            with contextlib.suppress(Exception):
                x.undeclare()


class RosRobot(Backend):
    """The bridge's backend: the latest odometry is the pose, the decision goes to cmd_vel."""

    def __init__(self, r: Robot, out: Outputs, opts: BridgeOptions, log: Any) -> None:
        self.r = r
        self.out = out
        self.opts = opts
        self.log = log
        self.frame = OdomFrame(opts.origin, opts.base_offset, initial_pose(r.spec))
        self.link: Any = None
        self._cond = threading.Condition()
        self.latest: OdomSample | None = None
        self.stale = False
        self.counts = {
            "odom_received": 0,
            "odom_rejected": 0,
            "twists_sent": 0,
            "zero_twists_sent": 0,
            "stale_ticks": 0,
            "stale_events": 0,
        }

    # -- link callbacks (transport threads) ------------------------------------------------

    def on_odom(self, s: OdomSample) -> None:
        with self._cond:
            self.latest = s
            self.counts["odom_received"] += 1
            self._cond.notify_all()

    def on_reject(self, where: str, err: Exception | str) -> None:
        with self._cond:
            self.counts["odom_rejected"] += 1
        self.r.rejections.reject(where, err)

    # -- Backend ---------------------------------------------------------------------------

    def prepare(self, stop: threading.Event, timeout: float) -> str | None:
        """Ready once the first odometry has arrived (bounded)."""
        self.log.info("ros2 %s", self.link.description)
        self.log.info(
            "frames: origin %s, base_offset %g m; odom_timeout %g s, cmd_timeout %g s",
            self.opts.origin,
            self.opts.base_offset,
            self.opts.odom_timeout,
            self.r.safety.cmd_timeout,
        )
        self.send(0.0, 0.0)  # a known state before anything else
        deadline = time.monotonic() + timeout
        with self._cond:
            while self.latest is None and not stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    return (
                        f"no odometry on {self.link.odom_where} within {timeout:g} s "
                        "(is the robot's driver running, with the same topic, namespace, "
                        "domain and a matching QoS?)"
                    )
                self._cond.wait(min(left, 0.2))
        self.log.info("odometry is there: %s", self.latest)
        return None

    def measure(self, k: int) -> PoseIn | None:
        with self._cond:
            s = self.latest
        age = None if s is None else time.monotonic() - s.received
        tk = k * self.r.T
        if s is None or age is None or age > self.opts.odom_timeout:
            self.counts["stale_ticks"] += 1
            if not self.stale:
                self.stale = True
                self.counts["stale_events"] += 1
                last = "never" if age is None else f"{age:.3f} s ago"
                self.out.events(tk, [("odom_stale", f"no odometry since {last}: robot stopped")])
            return None
        if self.stale:
            self.stale = False
            self.out.events(tk, [("odom_ok", f"odometry is back ({age:.3f} s old)")])
        p = self.frame.to_world(s.x, s.y, s.yaw)
        return PoseIn(p.x, p.y, p.theta, s.v, s.w)

    def actuate(self, k: int, v: float, w: float) -> None:
        self.send(v, w)

    def dropout(self, k: int) -> None:
        # no (fresh) odometry: stop the robot (with acceleration limits: a ramp to zero)
        r = self.r
        with r.cond:
            r.sv, v, w = sup.stop_step(r.sv, r.safety, r.T)
        self.send(v, w)

    def send(self, v: float, w: float) -> None:
        try:
            self.link.send(v, w)
        except Exception as e:  # a transport error must not end the safety loop
            self.log.error("sending Twist failed: %s", e)
            return
        self.counts["twists_sent"] += 1
        if v == 0.0 and w == 0.0:
            self.counts["zero_twists_sent"] += 1

    def close(self) -> None:
        if self.link is None:
            return
        self.send(0.0, 0.0)  # the robot stops when the bridge does
        self.log.info("zero Twist sent; closing %s", self.opts.transport)
        self.link.close()
        self.link = None

    def summary(self) -> dict[str, Any]:
        return {"ros2": {"transport": self.opts.transport, **self.counts}}


def make_backend(
    r: Robot, opts: BridgeOptions, log: Any
) -> Callable[[zenoh.Session, Outputs], Backend]:
    def make(session: zenoh.Session, out: Outputs) -> Backend:
        be = RosRobot(r, out, opts, log)
        if opts.transport == "rclpy":
            from zentrack.components.ros2_node import RclpyLink

            name = opts.node_name or f"zentrack_{r.name.replace('-', '_')}"
            be.link = RclpyLink(opts, name, be.on_odom, be.on_reject)
        else:
            be.link = ZenohCdrLink(session, opts, be.on_odom, be.on_reject)
        return be

    return make


def make_ros2_backend(
    session: zenoh.Session, out: Outputs, r: Robot, opts: BridgeOptions, log: Any
) -> Backend:
    """The ``ros2`` backend's ``make`` (zentrack.config.backends)."""
    return make_backend(r, opts, log)(session, out)


def ros2_preflight(opts: BridgeOptions) -> None:
    """The ``ros2`` backend's ``preflight`` (zentrack.config.backends): the rclpy transport
    needs the optional ``ros2`` extra — said at start, naming it."""
    if opts.transport != "rclpy":
        return
    from zentrack.components.ros2_node import Ros2Unavailable, require_rclpy  # rclpy: optional

    try:
        require_rclpy()
    except Ros2Unavailable as e:
        raise ValueError(str(e)) from None


def add_ros2_args(ap: argparse.ArgumentParser) -> None:
    g = ap.add_argument_group("ROS 2 (override the scenario's [robots.backend_options])")
    g.add_argument("--transport", choices=TRANSPORTS, default=None, help="default: rclpy")
    g.add_argument("--namespace", default=None, help="ROS namespace of the topics, e.g. /robot1")
    g.add_argument("--cmd-vel", dest="cmd_vel", default=None, help="Twist topic (cmd_vel)")
    g.add_argument("--cmd-vel-type", dest="cmd_vel_type", choices=CMD_VEL_TYPES, default=None,
                   help="Twist or TwistStamped (Jazzy's diff_drive_controller) (Twist)")  # fmt: skip
    g.add_argument("--cmd-frame-id", dest="cmd_frame_id", default=None,
                   help="TwistStamped header.frame_id (base_link)")  # fmt: skip
    g.add_argument("--odom", default=None, help="Odometry topic (odom)")
    g.add_argument("--odom-reliability", choices=RELIABILITIES, default=None,
                   help="odometry subscriber QoS (best_effort)")  # fmt: skip
    g.add_argument("--cmd-vel-reliability", choices=RELIABILITIES, default=None,
                   help="Twist publisher QoS (reliable)")  # fmt: skip
    g.add_argument("--depth", type=int, default=None, help="QoS history depth (10)")
    g.add_argument("--odom-timeout", type=float, default=None,
                   help="odometry older than this (s) stops the robot (0.5)")  # fmt: skip
    g.add_argument("--origin", default=None, metavar="odom|start|X,Y,THETA",
                   help="the odom frame in the world frame (odom)")  # fmt: skip
    g.add_argument("--base-offset", type=float, default=None,
                   help="base_link ahead of the axle midpoint (m, 0)")  # fmt: skip
    g.add_argument("--domain-id", type=int, default=None, help="ROS domain (ROS_DOMAIN_ID)")
    g.add_argument("--bridge-namespace", default=None,
                   help="zenoh-bridge-ros2dds' namespace setting (/)")  # fmt: skip
    g.add_argument("--node-name", default=None, help="ROS node name (zentrack_<robot>)")


#: the ROS 2 flags (add_ros2_args' dests) that override ``backend_options``, by option name
ROS2_FLAGS = (
    "transport", "namespace", "cmd_vel", "cmd_vel_type", "cmd_frame_id", "odom",
    "odom_reliability", "cmd_vel_reliability", "depth", "odom_timeout", "base_offset",
    "domain_id", "bridge_namespace", "node_name",
)  # fmt: skip


def ros2_flag_options(args: argparse.Namespace) -> dict[str, Any]:
    """The backend options the ROS 2 flags give (in ``main``: they go into the process
    config's ``backend_options``, over the scenario's table); ``ValueError`` naming a flag."""
    flags = {k: getattr(args, k) for k in ROS2_FLAGS if getattr(args, k) is not None}
    if args.origin is not None:
        flags["origin"] = parse_origin_flag(args.origin)
    return flags


BRIDGE_HELP = """\
A real robot as a zentrack robot process, drop-in for zentrack sim: the same
safety layer and selection, the plant swapped for the robot (ros2: Odometry in,
Twist out; or a backend a package adds).  Started by zentrack launch.
Details: docs/robots.md."""


def main(argv: list[str] | None = None) -> int:
    """``zentrack bridge KIND``: the robot process (components/robot_process.py) on the
    backend KIND — ``ros2`` with its transport flags, or a plugin's."""
    ap = Parser(
        prog="zentrack bridge",
        description=BRIDGE_HELP,
        epilog="examples:\n  zentrack bridge ros2 --scenario deploy/bridge_circle.toml --robot r1 "
        "-e tcp/127.0.0.1:7447",
    )
    kinds = ap.add_subparsers(dest="kind", required=True, metavar="KIND")
    p = kinds.add_parser(
        "ros2",
        help="a ROS 2 robot (Odometry in, Twist out)",
        description=BRIDGE_HELP,
        epilog="examples:\n  zentrack bridge ros2 --scenario deploy/bridge_circle.toml --robot r1 "
        "-e tcp/127.0.0.1:7447",
    )
    add_robot_args(p)
    add_ros2_args(p)
    p.set_defaults(parser_of_kind=p)
    try:
        plugins = {n: b for n, b in backends().items() if n not in BUILTIN}
    except ValueError as e:  # a plugin that does not load: say which, at start
        fail("zentrack bridge", str(e))
    for name, kind in plugins.items():  # backends installed packages add (zentrack.backends)
        sub = kinds.add_parser(name, help=kind.description or f"backend {name}")
        add_robot_args(sub)
        sub.set_defaults(parser_of_kind=sub)

    def options(args: argparse.Namespace) -> dict[str, Any]:
        return ros2_flag_options(args) if args.kind == "ros2" else {}

    return main_of(ap, argv, "bridge", options)


if __name__ == "__main__":
    sys.exit(main())
