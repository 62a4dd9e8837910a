"""The ROS 2 bridge with rclpy over real DDS: ``zentrack launch deploy/bridge_circle.toml``
(backend = "ros2", transport rclpy) drives a ROS 2 node written here that plays the robot
(unicycle kinematics from /cmd_vel, nav_msgs/Odometry on /odom at 10 Hz).

DDS multicasts on every interface, so the whole run — this robot node, the launcher and all
its children — happens in a private network namespace with only loopback
(``unshare --net`` + ``ip link set lo up``), with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
and a private ROS_DOMAIN_ID.  This file is also the driver run inside the namespace
(``python tests/test_bridge_ros2.py drive …``); the test reads what it wrote.

Needs the optional extra (``pip install -e '.[test,ros2]'``); skipped without it, or where
``unshare --net`` is not permitted.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parent.parent
BRIDGE_CIRCLE = REPO / "deploy" / "bridge_circle.toml"
DURATION = 12.0
KILL_AT = 10.5  # s after the launcher's "go"
ODOM_RATE = 10.0
POSE0 = (-1.0, 2.0, -0.5)  # the robot's odometry at start (origin = "start" aligns it)

pytestmark = [pytest.mark.ros2, pytest.mark.integration]


# ---------------------------------------------------------------------------------------------
# the driver (inside the namespace)
# ---------------------------------------------------------------------------------------------


class FakeRosRobot:
    """A ROS 2 node playing a differential-drive robot: Twist in on /cmd_vel, exact unicycle
    kinematics, Odometry out on /odom at ``rate`` Hz (reliable, as RosAria publishes)."""

    def __init__(self, rate: float, pose0: tuple[float, float, float], stamped: bool) -> None:
        import rclpy
        from geometry_msgs.msg import Twist, TwistStamped
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        from zentrack.control.kinematics import BasePose

        self._Odometry = Odometry
        self.ctx = rclpy.Context()
        rclpy.init(args=[], context=self.ctx, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("fake_p3dx", context=self.ctx)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.lock = threading.Lock()
        self.pose = BasePose(*pose0)
        self.v = self.w = 0.0
        self.t_last = time.monotonic()
        self.twists: list[tuple[float, float, float]] = []
        #: TwistStamped: (stamp in s, frame_id, wall time at receipt) of each
        self.stamps: list[tuple[float, str, float]] = []
        self.odom_published = 0
        self.stamped = stamped
        cls = TwistStamped if stamped else Twist
        self.sub = self.node.create_subscription(cls, "/cmd_vel", self._on_cmd, qos)
        self.pub = self.node.create_publisher(Odometry, "/odom", qos)
        self.timer = self.node.create_timer(1.0 / rate, self._publish)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def _advance(self, now: float) -> None:
        from zentrack.control.kinematics import integrate_arc

        self.pose = integrate_arc(self.pose, self.v, self.w, now - self.t_last)
        self.t_last = now

    def _on_cmd(self, msg: Any) -> None:
        t = time.monotonic()
        twist = msg.twist if self.stamped else msg
        with self.lock:
            self._advance(t)
            self.v, self.w = twist.linear.x, twist.angular.z
            self.twists.append((t, self.v, self.w))
            if self.stamped:
                st = msg.header.stamp
                self.stamps.append((st.sec + st.nanosec * 1e-9, msg.header.frame_id, time.time()))

    def _publish(self) -> None:
        from zentrack.messages.ros2 import quaternion_from_yaw

        with self.lock:
            self._advance(time.monotonic())
            x, y, th = self.pose
            v, w = self.v, self.w
        m = self._Odometry()
        m.header.stamp = self.node.get_clock().now().to_msg()
        m.header.frame_id = "odom"
        m.child_frame_id = "base_link"
        m.pose.pose.position.x, m.pose.pose.position.y = x, y
        q = quaternion_from_yaw(th)
        o = m.pose.pose.orientation
        o.x, o.y, o.z, o.w = q
        m.twist.twist.linear.x, m.twist.twist.angular.z = v, w
        self.pub.publish(m)
        self.odom_published += 1

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=2)
        with contextlib.suppress(Exception):
            self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.ctx.try_shutdown()


class Canary:
    """How late this machine wakes a 100 Hz sleeper (as tests/conftest.py's Canary)."""

    def __init__(self) -> None:
        self.worst = 0.0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        due = time.monotonic()
        while not self._stop.is_set():
            due += 0.01
            self._stop.wait(max(0.0, due - time.monotonic()))
            late = time.monotonic() - due
            self.worst = max(self.worst, late)
            due = max(due, time.monotonic() - 0.01)

    def stop(self) -> float:
        self._stop.set()
        self._t.join(timeout=2)
        return self.worst


def drive(out: Path, duration: float, kill_at: float, cmd_vel_type: str) -> int:
    """Inside the namespace: the robot node, then ``zentrack launch``; SIGKILL the controller
    ``kill_at`` s after the start; write result.json."""
    robot = FakeRosRobot(ODOM_RATE, POSE0, stamped=cmd_vel_type == "TwistStamped")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    argv = [sys.executable, "-m", "zentrack", "launch", str(BRIDGE_CIRCLE), "--out",
            str(out / "run"), "--port", str(port), "--set", f"duration={duration}",
            "--set", f"robots.r1.backend_options.cmd_vel_type={cmd_vel_type}",
            "--verbose"]  # fmt: skip  (--verbose: the children's "started … (pid N)" lines on stdout too)
    t_start = time.monotonic()
    lc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
        env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True,
    )  # fmt: skip
    lines: list[str] = []
    go = threading.Event()

    def pump() -> None:
        assert lc.stdout is not None
        for line in lc.stdout:
            lines.append(line)
            if "] go: " in line:
                go.set()

    threading.Thread(target=pump, daemon=True).start()
    t_kill = None
    killed_pid = None
    stall = load = None
    try:
        if go.wait(120):
            t_go = time.monotonic()
            time.sleep(max(0.0, t_go + kill_at - time.monotonic()))
            pids = re.findall(r"started r1/fixed \(pid (\d+)\)", "".join(lines))
            killed_pid = int(pids[-1])
            canary = Canary()
            t_kill = time.monotonic()
            os.kill(killed_pid, signal.SIGKILL)
            time.sleep(0.6)
            stall = canary.stop()
            load = os.getloadavg()[0]
        rc = lc.wait(timeout=duration + 90)
    finally:
        if lc.poll() is None:
            os.killpg(lc.pid, signal.SIGKILL)
            rc = lc.wait()
        robot.close()
    with robot.lock:
        twists = list(robot.twists)
        stamps = list(robot.stamps)
    result = {
        "rc": rc,
        "t_start": t_start,
        "t_kill": t_kill,
        "killed_pid": killed_pid,
        "stall": stall,
        "load": load,
        "twists": twists,
        "stamps": stamps,
        "odom_published": robot.odom_published,
        "pose_final": list(robot.pose),
        "launcher": "".join(lines),
    }
    (out / "result.json").write_text(json.dumps(result))
    return 0


# ---------------------------------------------------------------------------------------------
# the test (outside)
# ---------------------------------------------------------------------------------------------


def _netns_or_skip() -> None:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        pytest.skip("needs unshare and ip (util-linux, iproute2) for a loopback-only netns")
    r = subprocess.run(
        ["unshare", "--net", "--", "ip", "link", "set", "lo", "up"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    if r.returncode != 0:
        pytest.skip(
            "a private network namespace is not permitted here (unshare --net: "
            f"{r.stderr.strip()}); DDS must not run outside one"
        )


def mcap_counts(path: Path) -> Counter[str]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return Counter(ch.topic for _, ch, _ in make_reader(f).iter_messages())


@pytest.mark.parametrize("cmd_vel_type", ["Twist", "TwistStamped"])
def test_rclpy_robot_drives_the_circle_and_stops_on_a_dead_controller(
    tmp_path, rt, cmd_vel_type
) -> None:
    """``TwistStamped``: what ROS 2 Jazzy's diff_drive_controller takes; the robot node here
    subscribes that type, and every command carries the bridge node's clock and base_link."""
    pytest.importorskip(
        "rclpy", reason="rclpy is not installed: the optional ros2 extra (pip install -e "
        "'.[test,ros2]')",
    )  # fmt: skip
    pytest.importorskip("nav_msgs.msg", reason="nav_msgs (ros2 extra) is not installed")
    _netns_or_skip()
    t0 = time.monotonic()
    domain = 20 + os.getpid() % 80  # private: nothing else on this machine uses it
    env = {k: v for k, v in os.environ.items() if not k.startswith(("ROS_", "RMW_"))}
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    argv = [
        "unshare", "--net", "--", "sh", "-c", 'ip link set lo up && exec "$@"', "sh",
        sys.executable, __file__, "drive", "--out", str(tmp_path),
        "--duration", str(DURATION), "--kill-at", str(KILL_AT), "--cmd-vel-type", cmd_vel_type,
    ]  # fmt: skip
    p = subprocess.Popen(
        argv, env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, start_new_session=True,
    )  # fmt: skip
    try:
        text, _ = p.communicate(timeout=DURATION + 180)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    wall = time.monotonic() - t0
    assert p.returncode == 0, text[-6000:]
    res = json.loads((tmp_path / "result.json").read_text())
    out = res["launcher"]
    run = tmp_path / "run"

    # the controller was killed: a failure of the run, which still ends in order
    assert res["t_kill"] is not None, out[-4000:]
    assert res["rc"] == 1 and "FAILED: r1/fixed exited with -9" in out, out[-4000:]
    assert "swept" not in out, "a child needed the final sweep"

    # the log has every message every component says it published
    rows = json.loads((run / "summaries.json").read_text())
    counts = mcap_counts(run / "run.mcap")
    sent: Counter[str] = Counter()
    for row in rows:  # the SIGKILLed controller printed none: its keys are not checked
        sent.update(row.get("published") or {})
    log = rt.read_log(run / "run.mcap")
    # the launcher's own Events (e.g. 'failed') are no component's
    counts["zentrack/r1/event"] -= sum(
        e.source.startswith("launcher/") for e in log.msgs("zentrack/r1/event")
    )
    assert sent and all(counts[key] == n for key, n in sent.items()), (sent, counts)
    bridge = next(r for r in rows if r["component"] == "bridge")
    n = round(DURATION / 0.1) + 1
    assert bridge["completed"] and bridge["rejected"] == {}
    assert bridge["ticks"] + bridge["missed_ticks"] == n  # a stalled machine may skip one
    # a pose at every tick that ran, but those with stale odometry (none unless stalled)
    assert bridge["published"]["zentrack/r1/pose"] == bridge["ticks"] - bridge["dropouts"]
    assert bridge["dropouts"] == bridge["ros2"]["stale_ticks"]
    # (a loaded machine may delay an answer beyond cmd_timeout now and then: the deadman
    # holds the robot for that tick, logged; the one that matters here follows the kill)
    assert bridge["deadman_events"] >= 1

    poses = log.msgs("zentrack/r1/pose")
    assert [a.pose_seq for a in log.msgs("zentrack/r1/applied")] == [p.seq for p in poses]
    evs = [e for e in log.msgs("zentrack/r1/event") if e.source == "bridge/r1"]
    kinds = [e.kind for e in evs]
    assert kinds[0] == "start" and kinds[-1] == "done", kinds
    assert evs[-2].kind == "deadman" and evs[-2].stamp >= KILL_AT - 0.5, evs[-3:]

    # tracking: the error of h at the controller's last sample before it was killed
    st = log.msgs("zentrack/r1/state/fixed")
    err = math.hypot(st[-1].ex, st[-1].ey)
    # zero Twist on /cmd_vel after the kill
    t_kill = res["t_kill"]
    twists = res["twists"]
    zero = next((t for t, v, w in twists if t > t_kill and v == 0.0 and w == 0.0), None)
    assert zero is not None, "no zero Twist on /cmd_vel after the kill"
    last_cmd = max(t for t, v, w in twists if t < t_kill)
    after = [(v, w) for t, v, w in twists if t >= zero]
    print(
        f"rclpy bridge: final |h error| {err * 100:.2f} cm at t = {st[-1].stamp:.1f} s; "
        f"zero Twist on /cmd_vel {(zero - t_kill) * 1e3:.0f} ms after SIGKILL "
        f"({(zero - last_cmd) * 1e3:.0f} ms after the last command); {len(twists)} Twists, "
        f"{res['odom_published']} Odometry; late p99 {bridge.get('late_p99_ms')} ms; "
        f"{bridge['deadman_events']} deadman events; "
        f"test wall time {wall:.1f} s"
    )
    assert err < 0.10
    stamps = res["stamps"]
    if cmd_vel_type == "TwistStamped":
        assert len(stamps) == len(twists) and {f for _, f, _ in stamps} == {"base_link"}
        st = [s for s, _, _ in stamps]
        assert st == sorted(st), "stamps never go back"
        # the node's clock is the system clock here: a stamp is its sending time
        assert all(abs(recv - s) < 5.0 for s, _, recv in stamps)
    else:
        assert stamps == []
    assert all(vw == (0.0, 0.0) for vw in after), "moved again after the deadman"
    assert twists[-1][1:] == [0.0, 0.0] and bridge["ros2"]["zero_twists_sent"] >= 2
    # timing, judged only when the machine kept time: a 100 Hz sleeper next to the robot node
    # woke at most 50 ms late around the kill, and the bridge ran the deadman at most 50 ms
    # after it was due
    latency = zero - t_kill
    m = re.search(r"last (?:tick \d+, )?([0-9.]+) s (?:ago|old)", evs[-2].detail)
    late = float(m.group(1)) - 0.3 if m else math.inf
    stall = res["stall"]
    timing = f"zero Twist {latency:.3f} s after the kill"
    if stall > 0.05 or late > 0.05:
        pytest.skip(
            f"timing not judged: sleeper stall {stall * 1e3:.0f} ms, deadman "
            f"{late * 1e3:.0f} ms late (load {res['load']:.1f}); {timing}"
        )
    assert latency <= 0.4, timing


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("cmd", choices=["drive"])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--duration", type=float, default=DURATION)
    ap.add_argument("--kill-at", type=float, default=KILL_AT)
    ap.add_argument("--cmd-vel-type", default="Twist")
    a = ap.parse_args()
    sys.exit(drive(a.out, a.duration, a.kill_at, a.cmd_vel_type))
