"""The rclpy side of ``zentrack bridge ros2 --transport rclpy``: a ROS 2 node over DDS.

Imported only for that transport (rclpy is the optional ``ros2`` extra:
``pip install -e '.[ros2]'``); the rest of zentrack never imports it.  The node subscribes
``nav_msgs/msg/Odometry`` and publishes ``geometry_msgs/msg/Twist`` (or ``TwistStamped``); it spins in its own
thread on a private rclpy context, with rclpy's signal handlers off (SIGINT/SIGTERM stay
with the bridge, which stops the robot first).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any

from zentrack.config.bridge_options import BridgeOptions, OdomSample, odom_sample

EXTRA_HINT = (
    "the rclpy transport needs the optional ROS 2 packages: pip install 'zentrack[ros2]' "
    "(from a checkout: pip install -e '.[ros2]'); or use --transport zenoh-ros2dds / "
    "rmw-zenoh, which need no ROS install"
)


class Ros2Unavailable(RuntimeError):
    """rclpy (or the message packages) cannot be imported."""


def require_rclpy() -> None:
    """Raise :class:`Ros2Unavailable`, naming the extra, unless rclpy and the messages import."""
    try:
        import rclpy  # noqa: F401
        from geometry_msgs.msg import Twist  # noqa: F401
        from nav_msgs.msg import Odometry  # noqa: F401
    except ImportError as e:
        raise Ros2Unavailable(f"{EXTRA_HINT} ({type(e).__name__}: {e})") from None


def _qos(reliability: str, depth: int) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    rel = ReliabilityPolicy.RELIABLE if reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=rel,
        durability=DurabilityPolicy.VOLATILE,
    )


class RclpyLink:
    """A ROS 2 node: Odometry in (→ ``on_odom``), Twist out (:meth:`send`)."""

    def __init__(
        self,
        opts: BridgeOptions,
        node_name: str,
        on_odom: Callable[[OdomSample], None],
        on_reject: Callable[[str, Exception | str], None],
    ) -> None:
        require_rclpy()
        import rclpy
        from geometry_msgs.msg import Twist, TwistStamped
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self._stamped = opts.cmd_vel_type == "TwistStamped"
        self._Twist = TwistStamped if self._stamped else Twist
        self._frame_id = opts.cmd_frame_id
        self._on_odom = on_odom
        self._on_reject = on_reject
        self.ctx = rclpy.Context()
        rclpy.init(
            args=[],
            context=self.ctx,
            domain_id=opts.domain_id,
            signal_handler_options=SignalHandlerOptions.NO,
        )
        ns = opts.namespace if opts.namespace not in ("", "/") else None
        self.node = rclpy.create_node(
            node_name, namespace=ns, context=self.ctx, start_parameter_services=False
        )
        self.pub = self.node.create_publisher(
            self._Twist, opts.cmd_vel, _qos(opts.cmd_vel_reliability, opts.depth)
        )
        self.sub = self.node.create_subscription(
            Odometry, opts.odom, self._odom, _qos(opts.odom_reliability, opts.depth)
        )
        self.odom_where = self.sub.topic_name
        self.cmd_where = self.pub.topic_name
        self.description = (
            f"rclpy node {self.node.get_fully_qualified_name()} (domain "
            f"{self.ctx.get_domain_id()}): odom <- {self.odom_where} ({opts.odom_reliability}), "
            f"cmd_vel -> {self.cmd_where} ({opts.cmd_vel_reliability}), depth {opts.depth}"
        )
        self._reliable = opts.cmd_vel_reliability == "reliable"
        self._stop = threading.Event()
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True, name="rclpy-spin")
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.ctx.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # shutting down
                if self._stop.is_set():
                    return
                raise

    def _odom(self, msg: Any) -> None:
        t = time.monotonic()
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        try:
            s = odom_sample(
                (p.x, p.y), (q.x, q.y, q.z, q.w), msg.twist.twist.linear.x,
                msg.twist.twist.angular.z, t,
            )  # fmt: skip
        except ValueError as e:
            self._on_reject(self.odom_where, e)
            return
        self._on_odom(s)

    def send(self, v: float, w: float) -> None:
        m = self._Twist()
        t = m
        if self._stamped:  # the node's clock: ROS time (sim time when use_sim_time is set)
            m.header.stamp = self.node.get_clock().now().to_msg()
            m.header.frame_id = self._frame_id
            t = m.twist
        t.linear.x = float(v)
        t.angular.z = float(w)
        self.pub.publish(m)

    def close(self) -> None:
        """Flush (reliable: wait, bounded, until the zero Twist is acknowledged), then stop."""
        if self._reliable:
            from rclpy.duration import Duration

            with contextlib.suppress(Exception):
                self.pub.wait_for_all_acked(Duration(seconds=0.5))
        self._stop.set()
        self._thread.join(timeout=2.0)
        with contextlib.suppress(Exception):
            self.executor.shutdown(timeout_sec=1.0)
        with contextlib.suppress(Exception):
            self.node.destroy_node()
        with contextlib.suppress(Exception):
            self.ctx.try_shutdown()
