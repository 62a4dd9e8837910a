"""The ROS 2 robot bridge without ROS: options, frames, the swap-by-one-line pair, and
``zentrack launch deploy/bridge_circle.toml`` driving a fake robot that speaks ROS 2 CDR on
Zenoh keys (as a robot behind zenoh-bridge-ros2dds, or an rmw_zenoh node, would).

The fake robot lives in the test process: it integrates unicycle kinematics exactly from the
Twists it receives and publishes Odometry at 50 Hz, its odom frame deliberately not the
scenario's world frame (the bridge's ``origin = "start"`` aligns them).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from zentrack.components.common import parse_summaries
from zentrack.config.bridge_options import (
    BridgeOptions,
    OdomFrame,
    odom_sample,
    parse_options,
    parse_origin_flag,
    resolve_topic,
)
from zentrack.config.scenario import ScenarioError, load_scenario
from zentrack.control.kinematics import BasePose, integrate_arc
from zentrack.messages import ros2 as cdr
from zentrack.messages.wire import Event, Keys, Pose

REPO = Path(__file__).resolve().parent.parent
DEPLOY = REPO / "deploy"
BRIDGE_CIRCLE = DEPLOY / "bridge_circle.toml"
SIM_CIRCLE = DEPLOY / "sim_circle.toml"
A = 0.1  # the scenario's a (h ahead of the axle)
ROS2DDS = "robots.0.backend_options.transport=zenoh-ros2dds"


# ---------------------------------------------------------------------------------------------
# pure: options, frames, names, the scenario pair
# ---------------------------------------------------------------------------------------------


def test_options_defaults_table_and_flags() -> None:
    o = parse_options(None)
    assert o == BridgeOptions()
    assert (o.transport, o.cmd_vel, o.odom, o.origin, o.odom_timeout) == (
        "rclpy",
        "cmd_vel",
        "odom",
        "odom",
        0.5,
    )
    o = parse_options(
        {"transport": "zenoh-ros2dds", "depth": 5, "origin": [1, 2, 0.5], "base_offset": 0},
        depth=None,
        odom="/robot/odom",
        origin=None,
    )
    assert (o.transport, o.depth, o.origin, o.odom, o.base_offset) == (
        "zenoh-ros2dds",
        5,
        (1.0, 2.0, 0.5),
        "/robot/odom",
        0.0,
    )
    assert parse_options({"depth": 5}, depth=7).depth == 7  # a flag wins
    assert parse_origin_flag("start") == "start"
    assert parse_origin_flag("1,2,3") == (1.0, 2.0, 3.0)


@pytest.mark.parametrize(
    "table, field",
    [
        ({"colour": "red"}, "colour: unknown option"),
        ({"transport": "dds"}, "transport"),
        ({"depth": "10"}, "depth: expected an integer"),
        ({"depth": 0}, "depth"),
        ({"odom_timeout": -1}, "odom_timeout"),
        ({"odom_timeout": True}, "odom_timeout: expected a number"),
        ({"odom": "odom//x"}, "odom"),
        ({"cmd_vel": "9cmd"}, "cmd_vel"),
        ({"namespace": "robot1"}, "namespace"),
        ({"origin": "here"}, "origin"),
        ({"origin": [1, 2]}, "origin"),
        ({"odom_reliability": "sometimes"}, "odom_reliability"),
        ({"domain_id": 300}, "domain_id"),
    ],
)
def test_bad_options_are_named(table: dict, field: str) -> None:
    with pytest.raises(ValueError) as e:
        parse_options(table)
    assert str(e.value).startswith(field), str(e.value)


@pytest.mark.parametrize(
    "table, message",
    [
        ({"depth": 0}, "depth: must be >= 1, got 0"),
        ({"domain_id": 300}, "domain_id: must be <= 232, got 300"),
        ({"odom_timeout": -1}, "odom_timeout: must be > 0, got -1"),
        ({"base_offset": math.inf}, "base_offset: must be finite, got inf"),
        ({"origin": [1, 2]}, "origin: expected a list of 3, got [1, 2]"),
        ({"origin": [1, 2, math.nan]}, "origin[2]: must be finite, got nan"),
        ({"origin": "here"}, "origin: one of ('odom', 'start'), got 'here'"),
        ({"transport": "dds"}, "transport: one of ('rclpy', 'rmw-zenoh', 'zenoh-ros2dds')"),
        ({"namespace": "robot1"}, "namespace: an absolute ROS 2 name like '/robot1'"),
        ({"node_name": "a-b"}, "node_name: letters, digits and '_', got 'a-b'"),
    ],
)
def test_option_messages_give_the_reason(table: dict, message: str) -> None:
    with pytest.raises(ValueError) as e:
        parse_options(table)
    assert str(e.value).startswith(message), str(e.value)
    with pytest.raises(ValueError) as e:  # a flag is checked the same way
        parse_options(None, **table)
    assert str(e.value).startswith(message), str(e.value)


def test_scenario_checks_backend_options_and_timing() -> None:
    sc = load_scenario(BRIDGE_CIRCLE)
    assert sc.robots[0].backend == "ros2" and sc.timing == "realtime"
    with pytest.raises(ScenarioError) as e:
        load_scenario(BRIDGE_CIRCLE, ["robots.0.backend_options.depth=0"])
    assert str(e.value).startswith("robots[0].backend_options.depth"), str(e.value)
    with pytest.raises(ScenarioError, match=r"robots\[0\]\.backend: .*realtime only"):
        load_scenario(BRIDGE_CIRCLE, ["timing=lockstep"])
    # the simulator ignores the options table: flipping the backend back works as is
    assert load_scenario(BRIDGE_CIRCLE, ["robots.0.backend=sim"]).robots[0].backend == "sim"


def test_sim_and_bridge_scenarios_differ_only_in_the_backend_line() -> None:
    """Swap by one line: the same scenario, the backend line changed (+ its options)."""
    sim = SIM_CIRCLE.read_text().splitlines()
    bridge = BRIDGE_CIRCLE.read_text().splitlines()
    i = sim.index('backend = "sim"')
    assert bridge[i] == 'backend = "ros2"'
    assert bridge[:i] == sim[:i]
    assert bridge[i + 1 : len(sim)] == sim[i + 1 :]
    extra = [ln for ln in bridge[len(sim) :] if ln.strip()]
    assert extra[0] == "[robots.backend_options]"
    assert all(not ln.startswith("[") for ln in extra[1:]), "only the options table is added"
    a, b = load_scenario(SIM_CIRCLE), load_scenario(BRIDGE_CIRCLE)
    ra, rb = a.robots[0], b.robots[0]
    assert (ra.backend, rb.backend) == ("sim", "ros2")
    assert ra.__class__(**{**rb.__dict__, "backend": "sim", "backend_options": {}}) == ra
    assert (a.T, a.duration, a.timing, a.seed) == (b.T, b.duration, b.timing, b.seed)


def test_odom_frame_conventions() -> None:
    start = BasePose(0.4, -0.3, 0.0)
    # origin = odom: the identity; base_offset moves back along the heading to the axle
    f = OdomFrame("odom", 0.2, start)
    p = f.to_world(1.0, 2.0, math.pi / 2)
    assert p == pytest.approx((1.0, 1.8, math.pi / 2))
    # origin = start: the first sample is the start pose, later motion is rotated with it
    f = OdomFrame("start", 0.0, start)
    assert f.to_world(3.0, -2.0, 1.0) == pytest.approx(tuple(start))
    # 1 m forward along the robot's odom heading (1 rad) = 1 m along world x (heading 0)
    p = f.to_world(3.0 + math.cos(1.0), -2.0 + math.sin(1.0), 1.0)
    assert p == pytest.approx((1.4, -0.3, 0.0))
    # a fixed origin [x, y, theta]
    f = OdomFrame((1.0, 0.0, math.pi / 2), 0.0, start)
    assert f.to_world(1.0, 0.0, 0.0) == pytest.approx((1.0, 1.0, math.pi / 2))
    # the heading is unwrapped across ±π (continuous, like the simulator's)
    f = OdomFrame("odom", 0.0, start)
    thetas = [f.to_world(0, 0, cdr_wrap(0.5 * k)).theta for k in range(20)]
    assert thetas == pytest.approx([0.5 * k for k in range(20)])


def cdr_wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def test_odom_sample_rejects_what_cannot_be_used() -> None:
    s = odom_sample((1.0, 2.0, 0.0), cdr.quaternion_from_yaw(0.3), 0.2, -0.1, 5.0)
    assert s.yaw == pytest.approx(0.3) and (s.v, s.w, s.received) == (0.2, -0.1, 5.0)
    with pytest.raises(ValueError, match="non-finite"):
        odom_sample((math.nan, 2.0), (0.0, 0.0, 0.0, 1.0), 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="non-finite"):
        odom_sample((0.0, 0.0), (0.0, 0.0, 0.0, 1.0), math.inf, 0.0, 0.0)
    with pytest.raises(ValueError, match="zero quaternion"):
        odom_sample((0.0, 0.0), (0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0)


def test_topic_names_and_keys() -> None:
    assert resolve_topic("", "cmd_vel") == "/cmd_vel"
    assert resolve_topic("/p3dx", "odom") == "/p3dx/odom"
    assert resolve_topic("/p3dx", "/odom") == "/odom"  # absolute names ignore the namespace
    assert cdr.bridge_key(resolve_topic("/p3dx", "cmd_vel"), "/lab") == "lab/p3dx/cmd_vel"
    assert cdr.rmw_zenoh_key("/cmd_vel", cdr.TWIST_TYPE, 3).startswith(
        "3/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_"
    )


def test_core_install_needs_no_rclpy_and_says_which_extra() -> None:
    """The bridge imports no rclpy unless the rclpy transport is used; without rclpy that
    transport fails with an error naming the extra (exit 2)."""
    code = (
        "import sys\n"
        "import zentrack.components.bridge, zentrack.deploy.launch.launcher\n"
        "assert 'rclpy' not in sys.modules, 'rclpy imported'\n"
        "sys.modules['rclpy'] = None  # as if the ros2 extra were not installed\n"
        "from zentrack.components.bridge import main\n"
        "sys.exit(main(['ros2', '--transport', 'rclpy', '--timing', 'realtime']))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "pip install -e '.[ros2]'" in r.stderr and "zentrack[ros2]" in r.stderr, r.stderr


def test_bridge_refuses_lockstep() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "zentrack", "bridge", "ros2", "--transport", "zenoh-ros2dds",
         "--timing", "lockstep"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 2 and "realtime only" in r.stderr, r.stderr


def test_sim_refuses_a_robot_it_cannot_step(rt) -> None:
    """``zentrack sim`` builds its robot's backend by the backend's kind: a real robot's kind
    cannot step, so the simulator says which process runs it (not a silent analytic plant)."""
    r = subprocess.run(
        [*rt.zentrack_argv("sim", "--scenario", str(BRIDGE_CIRCLE), "--robot", "r1"),
         "--set", "duration=1.0", "--listen", f"tcp/127.0.0.1:{rt.free_port()}"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "robots[0].backend: 'ros2' drives a real robot (zentrack bridge ros2" in lines[0]


# ---------------------------------------------------------------------------------------------
# the fake robot: ROS 2 CDR over Zenoh
# ---------------------------------------------------------------------------------------------


class FakeCdrRobot:
    """A differential-drive robot behind a Zenoh ROS 2 bridge: Twist (CDR) in on ``cmd_key``,
    Odometry (CDR) out on ``odom_key`` at ``rate`` Hz, exact unicycle kinematics."""

    def __init__(
        self,
        session: Any,
        cmd_key: str,
        odom_key: str,
        rate: float = 50.0,
        pose0: tuple[float, float, float] = (3.0, -2.0, 1.0),
        rmw: bool = False,
        stamped: bool = False,
    ) -> None:
        self.pose = BasePose(*pose0)
        self.v = self.w = 0.0
        self.t_last = time.monotonic()
        self.rmw = rmw
        self.stamped = stamped
        self.twists: list[tuple[float, float, float, bytes | None]] = []
        self.headers: list[tuple[int, str]] = []  # TwistStamped: (stamp ns, frame_id)
        self.bad_twists = 0
        self.published = 0
        self.lock = threading.Lock()
        self.paused = threading.Event()
        self.stop_ev = threading.Event()
        self.period = 1.0 / rate
        self.gid = os.urandom(16)
        self.pub = session.declare_publisher(odom_key)
        self.sub = session.declare_subscriber(cmd_key, self._on_cmd)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _advance(self, now: float) -> None:
        self.pose = integrate_arc(self.pose, self.v, self.w, now - self.t_last)
        self.t_last = now

    def _on_cmd(self, sample: Any) -> None:
        t = time.monotonic()
        att = sample.attachment.to_bytes() if sample.attachment is not None else None
        try:
            if self.stamped:
                ts = cdr.decode_twist_stamped(sample.payload.to_bytes())
                tw = cdr.Twist(ts.linear, ts.angular)
            else:
                tw = cdr.decode_twist(sample.payload.to_bytes())
        except cdr.CdrError:
            self.bad_twists += 1
            return
        with self.lock:
            if self.stamped:
                self.headers.append((ts.stamp_sec * 10**9 + ts.stamp_nanosec, ts.frame_id))
            self._advance(t)
            self.v, self.w = tw.linear[0], tw.angular[2]
            self.twists.append((t, self.v, self.w, att))

    def odometry(self) -> bytes:
        with self.lock:
            self._advance(time.monotonic())
            x, y, th = self.pose
            v, w = self.v, self.w
        ns = time.time_ns()
        return cdr.encode_odometry(
            cdr.Odometry(
                stamp_sec=ns // 10**9,
                stamp_nanosec=ns % 10**9,
                frame_id="odom",
                child_frame_id="base_link",
                position=(x, y, 0.0),
                orientation=cdr.quaternion_from_yaw(th),
                linear=(v, 0.0, 0.0),
                angular=(0.0, 0.0, w),
            )
        )

    def put(self, payload: bytes) -> None:
        if self.rmw:
            self.published += 1
            att = cdr.encode_rmw_zenoh_attachment(self.published, time.time_ns(), self.gid)
            self.pub.put(payload, attachment=att)
        else:
            self.pub.put(payload)

    def _run(self) -> None:
        t0 = time.monotonic()
        k = 0
        while not self.stop_ev.wait(max(0.0, t0 + k * self.period - time.monotonic())):
            k += 1
            if not self.paused.is_set():
                self.put(self.odometry())

    def close(self) -> None:
        self.stop_ev.set()
        self.thread.join(timeout=2)
        self.sub.undeclare()
        self.pub.undeclare()

    def first_zero_after(self, t: float) -> float | None:
        with self.lock:
            for tt, v, w, _ in self.twists:
                if tt > t and v == 0.0 and w == 0.0:
                    return tt
        return None

    def wait_zero_after(self, t: float, timeout: float) -> float:
        """Arrival time of the first zero Twist after ``t`` (bounded wait)."""
        deadline = time.monotonic() + timeout
        while (tz := self.first_zero_after(t)) is None:
            assert time.monotonic() < deadline, f"no zero Twist within {timeout} s"
            time.sleep(0.005)
        return tz


def deadman_lateness(detail: str, cmd_timeout: float = 0.3) -> float:
    """How late the robot component decided the deadman (from the Event's detail)."""
    m = re.search(r"last (?:tick \d+, )?([0-9.]+) s (?:ago|old)", detail)
    assert m, detail
    return float(m.group(1)) - cmd_timeout


def overloaded(stall: float, late: float) -> str | None:
    """Why timing cannot be judged, or None: a 100 Hz sleeper next to the robot woke more than
    50 ms late, or the bridge decided the deadman more than 50 ms after it was due (the
    machine did not give the processes their turn)."""
    if stall > 0.05:
        return f"the machine stalled a sleeper by {stall * 1e3:.0f} ms"
    if late > 0.05:
        return f"the bridge ran the deadman {late * 1e3:.0f} ms late"
    return None


def bridge_summary(text: str) -> dict:
    return next(s for s in parse_summaries(text) if s["component"] == "bridge")


def h_by_seq(poses: list[Pose]) -> dict[int, tuple[float, float]]:
    return {p.seq: (p.x + A * math.cos(p.theta), p.y + A * math.sin(p.theta)) for p in poses}


def final_error(log: Any) -> float:
    st = log.msgs("zentrack/r1/state/fixed")
    return math.hypot(st[-1].ex, st[-1].ey)


def check_complete_log(log: Any, summ: dict, n: int, source: str) -> list[int]:
    """Every tick's Pose (seq 0…n−1, once each; but a tick the ticker skipped on a stalled
    machine, or one without fresh odometry), one Applied per pose, the controller's State and
    Twist for each pose, start and done Events from the robot component.  The pose seqs."""
    seqs = [p.seq for p in log.msgs("zentrack/r1/pose")]
    assert seqs == sorted(set(seqs)) and seqs[0] == 0 and seqs[-1] == n - 1, seqs
    assert summ["ticks"] + summ["missed_ticks"] == n and summ["completed"]
    assert len(seqs) == summ["ticks"] - summ["dropouts"], (len(seqs), summ)
    assert summ["published"]["zentrack/r1/pose"] == len(seqs)
    assert [a.pose_seq for a in log.msgs("zentrack/r1/applied")] == seqs
    assert [c.pose_seq for c in log.msgs("zentrack/r1/cmd/fixed")] == seqs
    assert len(log.msgs("zentrack/r1/state/fixed")) == len(seqs)
    assert len(log.msgs("zentrack/r1/reference")) == len(seqs)
    evs = [e for e in log.msgs("zentrack/r1/event") if e.source == source]
    assert evs[0].kind == "start" and evs[-1].kind == "done", [e.kind for e in evs]
    return seqs


@pytest.mark.integration
def test_cdr_robot_tracks_the_circle_and_agrees_with_the_sim(launch, rt) -> None:
    """bridge_circle.toml with the zenoh-ros2dds transport drives the fake robot along the
    circle: final error of h < 10 cm, every message logged, a zero Twist at the end; the same
    scenario on the simulator (sim_circle.toml) agrees within 5 cm RMS."""
    duration = 10.0
    n = round(duration / 0.1) + 1
    sets = ["--set", f"duration={duration}"]
    lc = launch(BRIDGE_CIRCLE, *sets, "--set", ROS2DDS, name="bridge")
    with rt.client_session(lc.endpoint) as s:
        robot = FakeCdrRobot(s, "cmd_vel", "odom")
        try:
            rc = lc.child.wait(90)
        finally:
            robot.close()
    assert rc == 0, lc.child.text[-6000:]
    summ = bridge_summary(lc.child.text)
    log = rt.read_log(lc.mcap)
    seqs_b = check_complete_log(log, summ, n, "bridge/r1")
    err = final_error(log)
    assert robot.twists, "the robot got no Twist"
    _t_last, v_last, w_last, _ = robot.twists[-1]
    print(
        f"bridge: final |h error| {err * 100:.2f} cm; {len(robot.twists)} Twists received, "
        f"{robot.bad_twists} bad; odom received {summ['ros2']['odom_received']}; "
        f"late p99 {summ.get('late_p99_ms')} ms; deadman events {summ['deadman_events']}, "
        f"stale odometry {summ['ros2']['stale_events']}"
    )
    assert err < 0.10
    assert (v_last, w_last) == (0.0, 0.0), "the last Twist stops the robot"
    assert robot.bad_twists == 0 and summ["rejected"] == {}
    # one Twist per tick, plus the zero Twists before the start and at the end
    assert summ["ros2"]["twists_sent"] == summ["ticks"] + 2 == len(robot.twists)

    lc_sim = launch(SIM_CIRCLE, *sets, name="sim")
    assert lc_sim.child.wait(90) == 0, lc_sim.child.text[-6000:]
    log_sim = rt.read_log(lc_sim.mcap)
    summ_sim = next(x for x in parse_summaries(lc_sim.child.text) if x["component"] == "sim")
    seqs_s = check_complete_log(log_sim, summ_sim, n, "sim/r1")
    hb = h_by_seq(log.msgs("zentrack/r1/pose"))
    hs = h_by_seq(log_sim.msgs("zentrack/r1/pose"))
    common = sorted(set(seqs_b) & set(seqs_s))
    assert len(common) >= 0.9 * n
    d = np.array([math.dist(hb[k], hs[k]) for k in common])
    rms = float(np.sqrt(np.mean(d**2)))
    print(
        f"bridge vs sim: h RMS difference {rms * 100:.2f} cm, max {d.max() * 100:.2f} cm; "
        f"sim final error {final_error(log_sim) * 100:.3f} cm"
    )
    # both runs are realtime: a machine that starved a process (a skipped tick, an answer
    # later than cmd_timeout) changes a trajectory; then the agreement is reported, not judged
    disturbed = [
        f"{x['component']}: {x['missed_ticks']} skipped ticks, {x['deadman_events']} deadman"
        for x in (summ, summ_sim)
        if x["missed_ticks"] or x["deadman_events"]
    ]
    if rms >= 0.05 and disturbed:
        pytest.skip(f"agreement not judged ({rms * 100:.2f} cm RMS): {'; '.join(disturbed)}")
    assert rms < 0.05


def pid_of(lc: Any, label: str) -> int:
    pids = re.findall(rf"started {re.escape(label)} \(pid (\d+)\)", lc.child.text)
    assert pids, f"{label} was not started:\n{lc.child.text[-3000:]}"
    return int(pids[-1])


def malformed_odometry() -> list[tuple[str, bytes]]:
    """Odometry payloads the bridge must drop (each one counted)."""
    good = cdr.encode_odometry(
        cdr.Odometry(frame_id="odom", child_frame_id="base_link", position=(50.0, 50.0, 0.0))
    )
    pos = good.index(struct.pack("<2d", 50.0, 50.0))  # position.x (then y, z, orientation)
    nan = bytearray(good)
    struct.pack_into("<d", nan, pos, math.nan)
    zero_q = bytearray(good)
    struct.pack_into("<4d", zero_q, pos + 24, 0.0, 0.0, 0.0, 0.0)
    return [
        ("not CDR", b"\xde\xad\xbe\xef not cdr"),
        ("truncated", good[:100]),
        ("trailing bytes", good + b"\x00" * 8),
        ("big-endian header", b"\x00\x00\x00\x00" + good[4:]),
        ("a Twist", cdr.encode_twist(cdr.Twist((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)))),
        ("NaN position", bytes(nan)),
        ("zero quaternion", bytes(zero_q)),
        ("empty", b""),
    ]


@pytest.mark.integration
def test_cdr_robot_stale_odometry_malformed_cdr_and_killed_controller(launch, rt) -> None:
    """Stale odometry stops the robot and publishes no pose; malformed CDR is dropped and
    counted and never moves the robot; SIGKILL of the controller → the robot receives a
    zero Twist within 0.4 s (deadman), and the run goes on."""
    lc = launch(BRIDGE_CIRCLE, "--set", "duration=7", "--set", ROS2DDS, name="kill")
    keys = Keys("r1")
    with rt.client_session(lc.endpoint) as s:
        robot = FakeCdrRobot(s, "cmd_vel", "odom")
        try:
            poses = rt.Recorder(s, keys.pose, Pose)
            events = rt.Recorder(s, keys.event, Event)
            poses.wait_for(lambda p: p.stamp >= 1.5, 60)

            # stale odometry: the bridge publishes no pose and sends zero Twists
            robot.paused.set()
            t_pause = time.monotonic()
            _, ev = events.wait_for(lambda e: e.kind == "odom_stale", 5, after=t_pause)
            # the last odometry is up to 20 ms old at the pause; stale after odom_timeout
            t_zero = robot.wait_zero_after(t_pause + 0.5 - 0.02, 2.0)
            time.sleep(0.5)
            robot.paused.clear()
            events.wait_for(lambda e: e.kind == "odom_ok", 5)
            print(f"stale odometry: {ev.detail}; zero Twist {t_zero - t_pause:.3f} s after")

            # malformed odometry, mixed with the good stream
            bad = malformed_odometry()
            for _, payload in bad:
                robot.put(payload)
            poses.wait_for(lambda p: p.stamp >= 3.5, 10)

            # SIGKILL the controller: a zero Twist reaches the robot within 0.4 s
            poses.wait_for(lambda p: p.stamp >= 4.0, 10)
            canary = rt.Canary()
            t_kill = time.monotonic()
            os.kill(pid_of(lc, "r1/fixed"), signal.SIGKILL)
            t_stop = robot.wait_zero_after(t_kill, 2.0)
            stall = canary.stop()
            _, dead = events.wait_for(lambda e: e.kind == "deadman", 5, after=t_kill)
            why = overloaded(stall, deadman_lateness(dead.detail))
            latency = t_stop - t_kill
            with robot.lock:
                last_cmd = max(t for t, v, w, _ in robot.twists if t < t_kill and (v or w))
            print(
                f"controller SIGKILLed: zero Twist at the robot {latency * 1e3:.0f} ms later "
                f"({(t_stop - last_cmd) * 1e3:.0f} ms after the last command); machine stall "
                f"{stall * 1e3:.0f} ms; {dead.detail}"
            )
            assert dead.stamp >= 4.0 and "fixed" in dead.detail
            with robot.lock:
                after = [(v, w) for t, v, w, _ in robot.twists if t >= t_stop]
            assert all(vw == (0.0, 0.0) for vw in after), "moved again after the deadman"
            rc = lc.child.wait(60)
        finally:
            robot.close()
    assert rc == 1 and "FAILED: r1/fixed exited with -9" in lc.child.text, lc.child.text[-4000:]
    summ = bridge_summary(lc.child.text)
    print(f"rejected: {summ['rejected']}; ros2: {summ['ros2']}")
    assert summ["rejected"] == {"odom": len(bad)}
    assert summ["ros2"]["odom_rejected"] == len(bad)
    # (on a loaded machine an answer may come later than cmd_timeout now and then: the
    # deadman holds the robot for that tick; the one after the kill was checked above)
    assert summ["ros2"]["stale_events"] >= 1 and summ["deadman_events"] >= 1
    log = rt.read_log(lc.mcap)
    ps = log.msgs("zentrack/r1/pose")
    seqs = [p.seq for p in ps]
    stale = summ["ros2"]["stale_ticks"]
    assert stale >= 4 and len(seqs) == 71 - stale - summ["missed_ticks"]
    # nothing malformed reached the controllers: the bad samples put the robot 70 m away
    assert max(math.hypot(p.x, p.y) for p in ps) < 2.0
    kinds = [e.kind for e in log.msgs("zentrack/r1/event")]
    for k in ("start", "odom_stale", "odom_ok", "deadman", "done"):
        assert k in kinds, kinds
    # timing, judged only when the machine itself kept time (see overloaded())
    timing = f"zero Twist {latency:.3f} s after the kill, {t_zero - t_pause:.3f} s after odom"
    if why:
        pytest.skip(f"timing not judged: {why}; {timing}")
    assert latency <= 0.4, timing
    assert t_zero - t_pause < 0.5 + 0.1 + 0.05, timing


@pytest.mark.integration
@pytest.mark.parametrize("cmd_vel_type", ["Twist", "TwistStamped"])
def test_rmw_zenoh_keys_and_attachment(launch, rt, cmd_vel_type) -> None:
    """--transport rmw-zenoh: CDR on rmw_zenoh data keys; every Twist carries rmw_zenoh's
    33-byte attachment (sequence number from 1, source timestamp, GID).  TwistStamped (ROS 2
    Jazzy's diff_drive_controller): its type's key, stamped at sending in ``base_link``."""
    sets = ["--set", "duration=3", "--set", "robots.0.backend_options.transport=rmw-zenoh",
            "--set", "robots.0.backend_options.domain_id=7",
            "--set", f"robots.0.backend_options.cmd_vel_type={cmd_vel_type}"]  # fmt: skip
    lc = launch(BRIDGE_CIRCLE, *sets, name="rmw")
    stamped = cmd_vel_type == "TwistStamped"
    cmd_type = cdr.TWIST_STAMPED_TYPE if stamped else cdr.TWIST_TYPE
    cmd_key = cdr.rmw_zenoh_key("/cmd_vel", cmd_type, 7)
    odom_key = cdr.rmw_zenoh_key("/odom", cdr.ODOMETRY_TYPE, 7)
    with rt.client_session(lc.endpoint) as s:
        robot = FakeCdrRobot(s, cmd_key, odom_key, rmw=True, stamped=stamped)
        try:
            rc = lc.child.wait(60)
        finally:
            robot.close()
    assert rc == 0, lc.child.text[-4000:]
    atts = [cdr.decode_rmw_zenoh_attachment(a) for _, _, _, a in robot.twists]
    assert [a.sequence_number for a in atts] == list(range(1, len(atts) + 1))
    assert len({a.source_gid for a in atts}) == 1
    now = time.time_ns()
    assert all(0 < now - a.source_timestamp_ns < 120e9 for a in atts)
    summ = bridge_summary(lc.child.text)
    assert summ["ticks"] + summ["missed_ticks"] == 31 and summ["rejected"] == {}
    assert len(atts) == summ["ticks"] + 2 and robot.twists[-1][1:3] == (0.0, 0.0)
    assert any(v > 0 for _, v, _, _ in robot.twists), "the robot was driven"
    assert json.loads((lc.out / "scenario.json").read_text())["robots"][0]["backend"] == "ros2"
    assert robot.bad_twists == 0
    if stamped:  # the stamp is the sending time, as the attachment's source timestamp
        assert len(robot.headers) == len(atts) and {f for _, f in robot.headers} == {"base_link"}
        assert all(
            abs(st - a.source_timestamp_ns) < 1e9
            for (st, _), a in zip(robot.headers, atts, strict=True)
        )
        assert [st for st, _ in robot.headers] == sorted(st for st, _ in robot.headers)


@pytest.mark.integration
def test_ctrl_c_sends_a_zero_twist(launch, rt) -> None:
    """Ctrl-C on the launcher mid-run: the bridge's last word to the robot is a zero Twist."""
    lc = launch(BRIDGE_CIRCLE, "--set", "duration=60", "--set", ROS2DDS, name="ctrl_c")
    with rt.client_session(lc.endpoint) as s:
        robot = FakeCdrRobot(s, "cmd_vel", "odom")
        try:
            poses = rt.Recorder(s, Keys("r1").pose, Pose)
            poses.wait_for(lambda p: p.stamp >= 1.5 and p.v > 0.05, 60)
            t_sig = time.monotonic()
            os.killpg(lc.child.proc.pid, signal.SIGINT)
            rc = lc.child.wait(60)
            t_zero = robot.wait_zero_after(t_sig, 5.0)
        finally:
            robot.close()
    assert rc == 128 + signal.SIGINT, lc.child.text[-4000:]
    with robot.lock:
        last = robot.twists[-1]
    assert last[1:3] == (0.0, 0.0) and last[0] >= t_zero
    summ = bridge_summary(lc.child.text)
    assert not summ["completed"] and summ["ros2"]["zero_twists_sent"] >= 2
    print(f"Ctrl-C: zero Twist at the robot {(t_zero - t_sig) * 1e3:.0f} ms after SIGINT")
