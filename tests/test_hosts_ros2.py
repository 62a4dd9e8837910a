"""The second recipe of docs/deployment.md, run: ``deploy/bridge_two_hosts.toml`` across the
two network namespaces of tests/netlab.py.  In the robot host's namespace: a ROS 2 robot node
written with rclpy (tests/test_bridge_ros2.py's FakeRosRobot: /cmd_vel in, /odom out) and
that host's ``zentrack launch --host robot`` (its router and the ROS 2 bridge, rclpy
transport); in the workstation's: ``zentrack launch --host ws`` (router, trajectory,
controller, logger).  The link faults are the simulator recipe's (tests/test_hosts.py), with
its bounds.

DDS stays inside the robot host's namespace: only the robot node and the bridge speak it (the
workstation's processes never import rclpy), with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
(Fast DDS binds loopback only) and a ROS_DOMAIN_ID of this test's own; and the namespace's
only other interface is the veth to the workstation's namespace, which reaches nothing
outside this machine.

This file is also the robot node's driver, run inside the namespace
(``python tests/test_hosts_ros2.py robot --out FILE``: prints READY once the node is up,
writes every Twist it received, with its monotonic receive time, to FILE on SIGINT/SIGTERM).
Needs root (the namespaces) and the ros2 extra; skipped otherwise.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from zentrack.config.scenario import load_scenario

pytestmark = [pytest.mark.ros2, pytest.mark.integration]

SCENARIO = Path(__file__).resolve().parents[1] / "deploy" / "bridge_two_hosts.toml"
READY = "READY"


def _module(name: str, file: str) -> Any:
    """A test module of tests/ by path (``--import-mode=importlib``: no package to import)."""
    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name(file))
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # its dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


#: the two-host helpers (the ``across`` fixture, the probe's ticks, the outage's checks) and
#: the rclpy robot node, reused as they are
hosts_tests = _module("zentrack_test_hosts", "test_hosts.py")
across = hosts_tests.across


# ---------------------------------------------------------------------------------------------
# the robot node's driver (inside the robot host's namespace)
# ---------------------------------------------------------------------------------------------


def robot_node(out: Path) -> int:
    bridge_tests = _module("zentrack_test_bridge_ros2", "test_bridge_ros2.py")
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    node = bridge_tests.FakeRosRobot(bridge_tests.ODOM_RATE, bridge_tests.POSE0, stamped=False)
    print(READY, flush=True)
    try:
        while not stop.wait(0.2):
            pass
    finally:
        node.close()
        with node.lock:
            twists = list(node.twists)
        out.write_text(json.dumps({"twists": twists, "odom_published": node.odom_published}))
    return 0


# ---------------------------------------------------------------------------------------------
# the test (outside)
# ---------------------------------------------------------------------------------------------


def ros_env(monkeypatch: pytest.MonkeyPatch) -> None:
    """Skip without rclpy; else the environment every process of the test inherits: this
    test's own ROS domain, discovery on loopback only, no other ROS_/RMW_ setting."""
    pytest.importorskip(
        "rclpy", reason="rclpy is not installed: the optional ros2 extra (pip install -e "
        "'.[test,ros2]')",
    )  # fmt: skip
    pytest.importorskip("nav_msgs.msg", reason="nav_msgs (ros2 extra) is not installed")
    for k in list(os.environ):
        if k.startswith(("ROS_", "RMW_")):
            monkeypatch.delenv(k)
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(101 + os.getpid() % 100))  # not test_bridge_ros2's


def host_sets(rt: Any, *more: str) -> tuple[list[str], tuple[str, ...]]:
    """The recipe's scenario on the namespaces' addresses (its own are examples), realtime:
    the overrides and the launch flags that give them."""
    sets = [f'hosts.{h}.listen=["tcp/{a}:7447"]' for h, a in rt.netlab.ADDRESSES.items()]
    sets += list(more)
    return sets, tuple(f for s in sets for f in ("--set", s))


def start_node(procs: Any, hosts: Any, out: Path) -> Any:
    node = procs.start(hosts.argv("robot", [sys.executable, __file__, "robot", "--out", str(out)]))
    node.wait_line(lambda s: s.startswith(READY), 60)
    return node


def start_realtime(across: Any, procs: Any, hosts: Any, flags: tuple[str, ...]) -> Any:
    """The robot host's launcher, a probe on its router (before the bridge starts: it sees
    every tick), then the workstation's launcher."""
    robot = across(hosts, "robot", SCENARIO, *flags)
    robot.child.wait_line(lambda s: "router ready on" in s, 60)
    probe = procs.start(
        hosts.argv(
            "robot",
            [sys.executable, str(Path(__file__).with_name("hostprobe.py")),
             f"tcp/127.0.0.1:{robot.port}", "zentrack", "r1"],
        )
    )  # fmt: skip
    probe.wait_line(lambda s: s.startswith("READY"), 30)
    ws = across(hosts, "ws", SCENARIO, *flags)
    return robot, ws, probe


def test_bridge_onboard_partition_of_two_seconds(across, procs, rt, tmp_path, monkeypatch) -> None:
    """The ROS 2 bridge beside an rclpy robot on the robot host, the controller on the
    workstation; the link is taken down for 2 s mid-run.  The simulator recipe's bounds: a zero
    twist within 0.4 s of the cut and nothing but zero until the heal — in the bridge's
    Applied (the probe) and on /cmd_vel (the robot node's own record) —, tracking again within
    1 s of the heal, no applied command older than the deadman's bound, the released backlog
    refused as stale, and every message the bridge published in the workstation's log."""
    ros_env(monkeypatch)
    sets, flags = host_sets(rt, "duration=16")
    sc = load_scenario(SCENARIO, sets)
    T, bound = sc.T, sc.robots[0].safety.cmd_timeout
    tracking = tuple(c.name for c in sc.robots[0].controllers)
    node_out = tmp_path / "node.json"
    with rt.two_hosts("b") as hosts:
        node = start_node(procs, hosts, node_out)
        robot, ws, probe = start_realtime(across, procs, hosts, flags)
        probe.wait_line(hosts_tests.at_tick(40), 120)  # 4 s of run time
        canary = rt.Canary()  # how late the machine itself wakes a sleeper
        hosts.link(False)
        t_cut = time.monotonic()
        last = hosts_tests.probe_ticks(probe.lines)[-1].k
        probe.wait_line(hosts_tests.at_tick(last + round(2.0 / T)), 30)
        hosts.link(True)
        t_heal = time.monotonic()
        ticks = hosts_tests.finish(robot, ws, probe)
        stall = canary.stop()  # a machine stall is added to the bounds
        node.proc.send_signal(signal.SIGINT)
        assert node.wait(30) == 0, node.text[-3000:]
    stop_s, resume_s = hosts_tests.outage(ticks, t_cut, t_heal, T, bound, tracking)
    twists = [tuple(t) for t in json.loads(node_out.read_text())["twists"]]
    zero = next(t for t, v, w in twists if t >= t_cut and (v, w) == (0.0, 0.0))
    assert all((v, w) == (0.0, 0.0) for t, v, w in twists if zero <= t < t_heal)
    moved = next(t for t, v, w in twists if t >= t_heal and (v, w) != (0.0, 0.0))
    print(
        f"bridge onboard, partition 2 s: zero twist {stop_s:.3f} s after the cut (on /cmd_vel "
        f"{zero - t_cut:.3f} s), tracking {resume_s:.3f} s after the heal (/cmd_vel moving "
        f"{moved - t_heal:.3f} s); stall {stall:.3f} s"
    )
    assert stop_s <= 0.4 + stall and zero - t_cut <= 0.4 + stall, (stop_s, zero - t_cut, stall)
    assert resume_s <= 1.0 + stall, f"tracking resumed {resume_s:.3f} s after the heal"
    bridge = hosts_tests.summary_of(robot, "r1/bridge")
    assert bridge["completed"] and bridge["deadman_events"] >= 1 and bridge["rejected"] == {}
    assert bridge["stale_cmds"] >= 1, "the backlog released at the heal was refused as stale"
    assert bridge["ros2"]["transport"] == "rclpy"
    log = rt.read_log(ws.out / "run.mcap")
    for key, n in bridge["published"].items():  # the event key also carries others' Events
        got = [m for m in log.msgs(key) if not key.endswith("/event") or m.source == "bridge/r1"]
        assert len(got) == n, f"{key}: {len(got)} logged of {n} published"
    assert len(ticks) == bridge["published"]["zentrack/r1/applied"], "the probe saw every tick"
    for run, mine in (
        (robot, {"router", "r1/bridge"}),
        (ws, {"router", "logger", "r1/trajectory", "r1/fixed"}),
    ):
        res = run.result()
        assert res["rc"] == 0 and res["failures"] == [], (run.host, res)
        assert {c["label"] for c in res["children"] if not c["remote"]} == mine, run.host


def test_bridge_onboard_router_killed_and_restarted(
    across, procs, rt, tmp_path, monkeypatch
) -> None:
    """SIGKILL of the robot host's router under the bridge: its launcher restarts it, the
    bridge's session and the workstation's router reconnect; the bridge applies its deadman
    (a zero Twist on /cmd_vel), never a stale command, and tracks again within 0.5 s of the
    new router's listening socket (tests/test_hosts.py's bound; the canary's stall added)."""
    ros_env(monkeypatch)
    sets, flags = host_sets(rt, "duration=14")
    sc = load_scenario(SCENARIO, sets)
    T, bound = sc.T, sc.robots[0].safety.cmd_timeout
    tracking = tuple(c.name for c in sc.robots[0].controllers)
    node_out = tmp_path / "node.json"
    with rt.two_hosts("q") as hosts:
        node = start_node(procs, hosts, node_out)
        robot, ws, probe = start_realtime(across, procs, hosts, flags)
        probe.wait_line(hosts_tests.at_tick(40), 120)
        canary, t_kill, t_listen, t_up = hosts_tests.kill_router(robot, rt, procs, hosts)
        ticks = hosts_tests.finish(robot, ws, probe)
        stall = canary.stop()
        node.proc.send_signal(signal.SIGINT)
        assert node.wait(30) == 0, node.text[-3000:]
    resumed = next(a for a in ticks if a.t >= t_listen and a.source in tracking)
    worst = max(a.k - a.cmd_seq for a in ticks if a.cmd_seq is not None)
    twists = [tuple(t) for t in json.loads(node_out.read_text())["twists"]]
    zero = next(t for t, v, w in twists if t >= t_kill and (v, w) == (0.0, 0.0))
    bridge = hosts_tests.summary_of(robot, "r1/bridge")
    print(
        f"bridge onboard, robot host router killed: listening {t_listen - t_kill:.3f} s after "
        f"the kill (ready line {t_up - t_kill:.3f} s), zero Twist on /cmd_vel "
        f"{zero - t_kill:.3f} s after the kill, tracking {resumed.t - t_listen:.3f} s after "
        f"the router listened (stall {stall:.3f} s)"
    )
    assert resumed.t - t_listen <= hosts_tests.RESUME_BOUND[0.1] + stall
    assert zero - t_kill <= 0.4 + stall and worst * T <= bound + 1e-9
    assert bridge["completed"] and bridge["deadman_events"] >= 1
    res = robot.result()
    assert [c["restarts"] for c in res["children"] if c["kind"] == "router"] == [1]


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("cmd", choices=["robot"])
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    sys.exit(robot_node(a.out))
