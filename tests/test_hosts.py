"""Runs across hosts: two network namespaces joined by a veth pair stand for the robot's
computer and a workstation; one ``zentrack launch --host NAME`` in each, each with its own
router dialling the other's (Zenoh router-to-router), every component a client of its local
router.  Needs root (skips with the reason otherwise); the namespaces are removed at the end.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import re
import signal
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from zentrack.config.scenario import ScenarioError, load_scenario
from zentrack.messages.wire import alive_all

pytestmark = pytest.mark.integration

SCENARIO = Path(__file__).resolve().parents[1] / "deploy" / "two_hosts.toml"


@dataclass
class HostRun:
    host: str
    child: Any
    out: Path
    port: int

    def result(self) -> dict[str, Any]:
        return json.loads((self.out / "result.json").read_text())


@pytest.fixture
def across(procs, rt, tmp_path):
    """``across(hosts, host, scenario, *flags)`` starts ``zentrack launch --host`` inside the
    host's namespace; afterwards nothing of either run may be left."""
    runs: list[HostRun] = []

    def start(hosts: Any, host: str, scenario: Path, *flags: str) -> HostRun:
        port = rt.free_port()
        out = tmp_path / host
        argv = rt.zentrack_argv(
            "launch", str(scenario), "--host", host, "--out", str(out), "--port", str(port)
        )
        child = procs.start(hosts.argv(host, [*argv, *flags]), cwd=tmp_path, log=out / "launch.log")
        run = HostRun(host, child, out, port)
        runs.append(run)
        return run

    try:
        yield start
    finally:
        left = []
        for r in runs:
            if r.child.proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(r.child.proc.pid, signal.SIGTERM)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    r.child.proc.wait(timeout=40)
            # by port only inside the hosts' namespaces: a run of another test on this host's
            # loopback may hold the same port number (it was killed here once, in CI)
            left += rt.pids_with(str(r.out)) + rt.pids_with(f"127.0.0.1:{r.port}", same_netns=False)
        for pid in left:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        assert not left, f"processes left behind: {left}"


def test_scenario_hosts_are_checked() -> None:
    with pytest.raises(ScenarioError, match=r"hosts\.robot: expected a table"):
        load_scenario(SCENARIO, ["hosts.robot=false"])
    doc = tomllib.loads(SCENARIO.read_text())
    del doc["hosts"]["robot"]
    with pytest.raises(ScenarioError, match=r"robots\[0\]\.host: 'robot' is not a host"):
        load_scenario(doc)
    with pytest.raises(ScenarioError, match=r"robots\[0\]\.controllers\[0\]\.host: 'lab'"):
        load_scenario(SCENARIO, ["robots.0.controllers.0.host=lab"])
    with pytest.raises(ScenarioError, match=r"hosts\.ws\.listen\[0\]: a Zenoh endpoint"):
        load_scenario(SCENARIO, ['hosts.ws.listen=["10.231.0.2"]'])
    with pytest.raises(
        ScenarioError, match=r"robots\[0\]\.host: 'robot' is not a host.*no \[hosts\]"
    ):
        load_scenario(
            Path(__file__).resolve().parents[1] / "deploy" / "sim_circle.toml",
            ["robots.0.host=robot"],
        )
    sc = load_scenario(SCENARIO)
    from zentrack.config.scenario import home, router_connect

    assert home(sc, sc.robots[0].host) == "robot"
    assert home(sc, sc.robots[0].controllers[0].host) == "ws"  # default_host
    assert home(sc, sc.robots[0].controllers[1].host) == "robot"
    assert router_connect(sc, "robot") == ()  # listed first: the workstation dials it
    assert router_connect(sc, "ws") == ("tcp/10.231.0.1:7447",)


@pytest.mark.parametrize("flags", [(), ("--host", "lab")])
def test_launch_needs_a_known_host(procs, rt, tmp_path, flags) -> None:
    child = procs.start(
        rt.zentrack_argv("launch", str(SCENARIO), "--out", str(tmp_path / "x"), *flags)
    )
    assert child.wait(60) == 2
    assert "--host" in child.text and ("say which one" in child.text or "not a host" in child.text)


def test_two_hosts_lockstep_equals_simulate_with_hot_swap(across, rt) -> None:
    """The robot and one controller on the robot host; the trajectory, the other controller
    and the logger on the workstation: the log equals the in-process run to 1e-9, the hot swap
    at t = 10 s included, and each host ran exactly its own components."""
    sc = load_scenario(SCENARIO)
    with rt.two_hosts("l") as hosts:
        robot = across(hosts, "robot", SCENARIO)  # either may start first
        ws = across(hosts, "ws", SCENARIO)
        assert ws.child.wait(180) == 0, ws.child.text[-6000:]
        assert robot.child.wait(60) == 0, robot.child.text[-6000:]
    log = rt.read_log(ws.out / "run.mcap")
    got = rt.check_robot(log, sc, "r1")
    assert len(got["x"]) == 201
    applied = log.msgs("zentrack/r1/applied")
    assert {a.controller for a in applied} == {"mit", "fl"}, "the switch crossed hosts"
    for run, mine in (
        (robot, {"router", "r1/sim", "r1/fl"}),
        (ws, {"router", "logger", "r1/trajectory", "r1/mit"}),
    ):
        res = run.result()
        assert res["status"] == "finished" and res["rc"] == 0 and res["failures"] == []
        assert res["robots_done"] == ["r1"]
        local = {c["label"] for c in res["children"] if not c["remote"]}
        assert local == mine, (run.host, local)
        assert all(c["rc"] == 0 for c in res["children"] if not c["remote"]), res
    assert not (robot.out / "run.mcap").exists(), "one logger, on the workstation"


@dataclass(frozen=True)
class Tick:
    t: float  # probe's monotonic receive time
    k: int
    source: str
    cmd_seq: int | None
    v: float
    w: float


def probe_ticks(lines: list[str]) -> list[Tick]:
    out = []
    for line in lines:
        if line.startswith("A "):
            _, t, k, src, cs, v, w = line.split()
            out.append(
                Tick(float(t), int(k), src, None if cs == "-" else int(cs), float(v), float(w))
            )
    return out


def summary_of(run: HostRun, label: str) -> dict[str, Any]:
    rows = json.loads((run.out / "summaries.json").read_text())
    return next(r for r in rows if r["label"] == label)


def start_realtime(across, procs, hosts, *flags: str) -> tuple[HostRun, HostRun, Any]:
    """Both hosts' launchers in realtime, and a probe beside the robot (on its host's router),
    started before the robot so it sees every tick."""
    robot = across(hosts, "robot", SCENARIO, *flags)
    robot.child.wait_line(lambda s: "router ready on" in s, 60)
    probe = procs.start(
        hosts.argv(
            "robot",
            [
                sys.executable,
                str(Path(__file__).with_name("hostprobe.py")),
                f"tcp/127.0.0.1:{robot.port}",
                "zentrack",
                "r1",
            ],
        )
    )
    probe.wait_line(lambda s: s.startswith("READY"), 30)
    ws = across(hosts, "ws", SCENARIO, *flags)
    return robot, ws, probe


def at_tick(k: int):
    return lambda s: s.startswith("A ") and int(s.split()[2]) >= k


def finish(robot: HostRun, ws: HostRun, probe: Any) -> list[Tick]:
    assert ws.child.wait(120) == 0, ws.child.text[-6000:]
    assert robot.child.wait(60) == 0, robot.child.text[-6000:]
    probe.proc.send_signal(signal.SIGINT)
    probe.wait(20)
    return probe_ticks(probe.lines)


def outage(
    ticks: list[Tick],
    t_lost: float,
    t_back: float,
    T: float,
    bound: float,
    tracking: tuple[str, ...] = ("mit", "fl"),
) -> tuple[float, float]:
    """(zero twist after t_lost, tracking again after t_back), with what must hold between:
    tracking (a controller of ``tracking`` applied) before, nothing but zero during, no applied
    command older than the bound."""
    before = [a for a in ticks if a.t < t_lost]
    assert before and before[-1].source in tracking, "tracking before the fault"
    zero = next(a for a in ticks if a.t >= t_lost and a.source == "deadman")
    during = [a for a in ticks if zero.t <= a.t < t_back]
    assert all((a.v, a.w) == (0.0, 0.0) and a.source == "deadman" for a in during)
    # (a router may be back before the deadman acted: tracking again means after the zero)
    back = max(t_back, zero.t)
    resumed = next(a for a in ticks if a.t >= back and a.source in tracking)
    worst = max(a.k - a.cmd_seq for a in ticks if a.cmd_seq is not None)
    assert worst * T <= bound + 1e-9, f"a command {worst} ticks old was applied"
    return zero.t - t_lost, resumed.t - t_back


def test_partition_of_two_seconds_stops_the_robot_and_heals(across, procs, rt) -> None:
    """Realtime across two hosts; the link is taken down for 2 s mid-run.  On the robot host
    (a probe beside the robot, one clock): a zero twist within 0.4 s of the cut, nothing but
    zero until the heal, tracking again within 1 s of it; no applied command is older than
    the deadman's bound (cmd_seq); the backlog the heal releases is refused as stale; and the
    workstation's log holds every message the robot published (TCP kept them, inside the
    lease)."""
    sc = load_scenario(SCENARIO, ["timing=realtime", "duration=16"])
    T, bound = sc.T, sc.robots[0].safety.cmd_timeout
    flags = ("--set", "timing=realtime", "--set", "duration=16")
    with rt.two_hosts("p") as hosts:
        robot, ws, probe = start_realtime(across, procs, hosts, *flags)
        probe.wait_line(at_tick(40), 120)  # 4 s of run time
        canary = rt.Canary()  # how late the machine itself wakes a sleeper
        hosts.link(False)
        t_cut = time.monotonic()
        probe.wait_line(at_tick(probe_ticks(probe.lines)[-1].k + round(2.0 / T)), 30)
        hosts.link(True)
        t_heal = time.monotonic()
        ticks = finish(robot, ws, probe)
        stall = canary.stop()  # a machine stall is added to the bounds
    stop_s, resume_s = outage(ticks, t_cut, t_heal, T, bound)
    print(
        f"partition 2 s: zero twist {stop_s:.3f} s after the cut, tracking {resume_s:.3f} s after the heal"
    )
    assert stop_s <= 0.4 + stall, f"zero twist {stop_s:.3f} s after the cut (stall {stall:.3f})"
    assert resume_s <= 1.0 + stall, f"tracking resumed {resume_s:.3f} s after the heal"
    sim = summary_of(robot, "r1/sim")
    assert sim["stale_cmds"] >= 1, "the backlog released at the heal was refused as stale"
    assert sim["completed"] and sim["deadman_events"] >= 1
    log = rt.read_log(ws.out / "run.mcap")
    for key, n in sim["published"].items():  # the event key also carries others' Events
        got = [m for m in log.msgs(key) if not key.endswith("/event") or m.source == "sim/r1"]
        assert len(got) == n, f"{key}: {len(got)} logged of {n} published"
    assert len(ticks) == sim["published"]["zentrack/r1/applied"], "the probe saw every tick"
    # both sides logged it: the robot its deadman, the workstation the silence and its end
    events = log.msgs("zentrack/r1/event")
    assert any(e.kind == "deadman" and e.source == "sim/r1" for e in events)
    ws_side = [e.kind for e in events if e.source == "launcher/launcher"]
    assert "robot_silent" in ws_side and "robot_heard" in ws_side[ws_side.index("robot_silent") :]


def kill_router(run: HostRun, rt: Any, procs: Any, hosts: Any) -> tuple[Any, float, float, float]:
    """SIGKILL a host's router; (a canary started just before, the kill time, the time the
    new router's loopback port accepted a connection — where its clients reconnect —, the
    time its launcher's new router printed its ready line)."""
    router = next(c for c in run.result()["children"] if c["kind"] == "router")
    watch = procs.start(hosts.argv(run.host, rt.netlab.listen_watch_argv(sys.executable, run.port)))
    watch.wait_line(lambda s: s.startswith("READY"), 30)
    canary = rt.Canary()
    os.kill(router["pid"], signal.SIGKILL)
    t_kill = time.monotonic()
    ready = "[router] ZENTRACK_READY"
    run.child.wait_line(  # the second router's line (the first one's is still queued)
        lambda s: s.startswith(ready) and sum(x.startswith(ready) for x in run.child.lines) > 1,
        30,
    )
    t_up = time.monotonic()
    t_listen = float(watch.wait_line(lambda s: s.startswith("UP "), 30).split()[1])
    return canary, t_kill, t_listen, t_up


#: tracking again after a restarted router listens (components/common.py CONNECT_RETRY: the
#: clients and the other router find it ≤ 0.2 s after it listens, then the next pose and its
#: answer, ≤ 2 periods); with a restart_delay of 1.5 s, the stated bound of 1 s
RESUME_BOUND = {0.1: 0.5, 1.5: 1.0}


def test_workstation_router_killed_and_restarted(across, procs, rt) -> None:
    """SIGKILL of the workstation's router mid-run: its launcher restarts it on the same
    endpoints, the workstation's clients and the robot host's router reconnect by themselves.
    The robot: zero twist within 0.4 s of the kill, tracking within 0.5 s of the new router's
    listening socket (the canary's worst stall added: the margin of a loaded machine)."""
    sc = load_scenario(SCENARIO, ["timing=realtime", "duration=14"])
    T, bound = sc.T, sc.robots[0].safety.cmd_timeout
    flags = ("--set", "timing=realtime", "--set", "duration=14")
    with rt.two_hosts("k") as hosts:
        robot, ws, probe = start_realtime(across, procs, hosts, *flags)
        probe.wait_line(at_tick(40), 120)
        canary, t_kill, t_listen, t_up = kill_router(ws, rt, procs, hosts)
        ticks = finish(robot, ws, probe)
        stall = canary.stop()  # a machine stall is added to the bounds
    stop_s, resume_s = outage(ticks, t_kill, t_listen, T, bound)
    print(
        f"workstation router killed: zero twist {stop_s:.3f} s after the kill, listening "
        f"{t_listen - t_kill:.3f} s after it (ready line {t_up - t_kill:.3f} s), tracking "
        f"{resume_s:.3f} s after it listened (stall {stall:.3f} s)"
    )
    assert stop_s <= 0.4 + stall, f"zero twist {stop_s:.3f} s after the kill (stall {stall:.3f})"
    limit = RESUME_BOUND[0.1]
    assert resume_s <= limit + stall, f"tracking {resume_s:.3f} s after the router listened"
    res = ws.result()
    assert [c["restarts"] for c in res["children"] if c["kind"] == "router"] == [1]
    assert res["rc"] == 0 and res["failures"] == []
    assert summary_of(robot, "r1/sim")["completed"]


def start_relay(procs, rt, hosts, tmp_path: Path) -> tuple[list[str], Path]:
    """A relay in the workstation's namespace toward the robot host's router; the scenario
    flags that make the workstation's router dial it (the robot's dials nobody)."""
    port = rt.free_port()
    ctl = tmp_path / "relay.sock"
    relay = procs.start(hosts.argv("ws", rt.netlab.relay_argv(sys.executable, port, ctl)))
    relay.wait_line(lambda s: s.startswith("READY"), 30)
    return rt.netlab.relay_flags(port), ctl


def test_delay_and_jitter_through_a_relay(across, procs, rt, tmp_path) -> None:
    """50 ms ± 20 ms added each way between the routers: the loop runs (the selected
    controller's commands are applied on most ticks, one period late), late answers are
    counted, and no command older than the deadman's bound is ever applied."""
    sc = load_scenario(SCENARIO, ["timing=realtime", "duration=12"])
    T, bound = sc.T, sc.robots[0].safety.cmd_timeout
    with rt.two_hosts("d") as hosts:
        relay_flags, ctl = start_relay(procs, rt, hosts, tmp_path)
        assert rt.netlab.relay_command(ctl, "delay 50 20")["delay_ms"] == 50.0
        flags = ("--set", "timing=realtime", "--set", "duration=12", *relay_flags)
        robot, ws, probe = start_realtime(across, procs, hosts, *flags)
        ticks = finish(robot, ws, probe)
        stats = rt.netlab.relay_command(ctl, "stats")
    assert stats["forwarded"] > 0 and stats["chunks"] > 100, "traffic went through the relay"
    steady = [a for a in ticks if a.k >= round(1.0 / T)]
    tracked = [a for a in steady if a.source in ("mit", "fl")]
    ages = [a.k - a.cmd_seq for a in tracked if a.cmd_seq is not None]
    sim = summary_of(robot, "r1/sim")
    print(
        f"delay 50 ± 20 ms each way: {len(tracked)}/{len(steady)} ticks tracked, command age "
        f"{min(ages)}–{max(ages)} ticks, late answers {sim['late_answers']}, stale refused "
        f"{sim['stale_cmds']}, deadman events {sim['deadman_events']}"
    )
    assert len(tracked) >= 0.8 * len(steady), "the loop runs"
    assert max(ages) * T <= bound + 1e-9, "no command older than the bound was applied"
    # a round trip of 100 ± 40 ms plus the work is mostly more than a period: one tick late
    assert sum(ages) / len(ages) >= 0.5, "the delay was in the loop"
    assert sim["late_answers"] >= 1 and sim["completed"]
    # the round trip, measured on the robot's clock alone: pose out -> the workstation's answer in
    rtt = sim["answer_rtt_ms"]["mit"]
    print(f"round trip to the workstation's controller: p50 {rtt['p50']} ms, p99 {rtt['p99']} ms")
    assert 2 * (50 - 20) <= rtt["p50"] <= 2 * (50 + 20) + 50, rtt


def test_ten_second_partition_counts_exactly_what_the_record_misses(across, procs, rt) -> None:
    """A 10 s partition outlasts Zenoh's lease (10 s): the routers' session closes, what the
    robot published meanwhile never reaches the workstation.  The record says exactly how
    much per key: for every key the robot published on, logged + the logger's seq gaps =
    the robot's published count.  The robot stops at the cut, and tracks again once the
    routers have reconnected (retry every ≤ 1 s)."""
    sc = load_scenario(SCENARIO, ["timing=realtime", "duration=20"])
    T, bound = sc.T, sc.robots[0].safety.cmd_timeout
    flags = ("--set", "timing=realtime", "--set", "duration=20")
    with rt.two_hosts("t") as hosts:
        robot, ws, probe = start_realtime(across, procs, hosts, *flags)
        probe.wait_line(at_tick(40), 120)
        canary = rt.Canary()  # how late the machine itself wakes a sleeper
        hosts.link(False)
        t_cut = time.monotonic()
        probe.wait_line(at_tick(probe_ticks(probe.lines)[-1].k + round(10.0 / T)), 60)
        hosts.link(True)
        t_heal = time.monotonic()
        ticks = finish(robot, ws, probe)
        stall = canary.stop()  # a machine stall is added to the bounds
    stop_s, resume_s = outage(ticks, t_cut, t_heal, T, bound)
    sim = summary_of(robot, "r1/sim")
    gaps = summary_of(ws, "logger")["seq_gaps"]
    log = rt.read_log(ws.out / "run.mcap")
    rows = []
    for key, n in sim["published"].items():
        got = [m for m in log.msgs(key) if not key.endswith("/event") or m.source == "sim/r1"]
        rows.append(
            f"{key.rsplit('/', 1)[1]} {len(got)} logged + {gaps.get(key, 0)} counted missing = {n}"
        )
        assert len(got) + gaps.get(key, 0) == n, rows[-1]
    assert gaps.get("zentrack/r1/pose", 0) > 0, "the partition outlasted the lease"
    print(
        f"partition {t_heal - t_cut:.1f} s: zero twist {stop_s:.3f} s after the cut, tracking "
        f"{resume_s:.3f} s after the heal; " + "; ".join(rows)
    )
    assert stop_s <= 0.4 + stall


def test_ten_second_partition_over_the_last_ticks_loses_nothing(across, procs, rt) -> None:
    """A 10 s partition from tick 150 of 160: the robot ends during it, and its last
    messages (poses, Applied, its done) never reach the workstation live.  The robot host
    keeps its record and holds it until the workstation's logger has taken it (after the
    heal), so the record holds every message the robot host published: nothing lost, nothing
    counted missing; both launchers end well.  Measured: the cut to the workstation's exit."""
    flags = ("--set", "timing=realtime", "--set", "duration=16")
    with rt.two_hosts("e") as hosts:
        robot, ws, probe = start_realtime(across, procs, hosts, *flags)
        probe.wait_line(at_tick(150), 120)
        hosts.link(False)
        t_cut = time.monotonic()
        # the partition outlasts the lease: the workstation sees the robot host's token go
        ws.child.wait_line(lambda s: "host robot is gone" in s, 60)
        hosts.link(True)
        t_heal = time.monotonic()
        try:
            assert ws.child.wait(120) == 0, ws.child.text[-6000:]
            t_end = time.monotonic()
            assert robot.child.wait(60) == 0, robot.child.text[-6000:]
        finally:  # a failed run leaves neither the probe nor the robot host behind
            for c in (probe, robot.child):
                if c.proc.poll() is None:
                    c.proc.send_signal(signal.SIGINT)
                    c.wait(60)
    logger = summary_of(ws, "logger")
    log = rt.read_log(ws.out / "run.mcap")
    rows = []
    for label, source in (("r1/sim", "sim/r1"), ("r1/fl", "controller/fl")):
        for key, n in summary_of(robot, label)["published"].items():
            got = [m for m in log.msgs(key) if not key.endswith("/event") or m.source == source]
            gaps = logger["seq_gaps"].get(key, 0)
            rows.append(f"{key.split('/', 2)[2]} {len(got)} logged ({gaps} missing) of {n}")
            if not key.endswith("/event"):
                assert gaps == 0, rows[-1]
            assert len(got) == n, rows[-1]
    recovered = logger["recovered"]
    assert recovered.get("zentrack/r1/pose", 0) > 0, "the tail came through the hand-over"
    print(
        f"partition from tick 150 of 160, {t_heal - t_cut:.1f} s: the workstation exited "
        f"{t_end - t_cut:.1f} s after the cut; recovered {recovered}; " + "; ".join(rows)
    )
    assert any(e.kind == "done" and e.source == "sim/r1" for e in log.msgs("zentrack/r1/event"))
    for run in (robot, ws):
        res = run.result()
        assert res["status"] == "finished" and res["failures"] == [], (run.host, res)


def test_partition_over_the_end_that_never_heals_ends_both_hosts_naming_the_loss(
    across, procs, rt
) -> None:
    """The link goes at tick 150 of 160 and never comes back.  The workstation's launcher
    ends within the stated bound (the lease, 10 s, + PEER_LOST + its stop), exit 1, with one
    line naming the host it lost and the robot not done; the robot host holds its record
    RECORD_HOLD, then writes it to its run folder's record.mcap and exits 1 naming the host it
    lost.  Between the two files every message the robot published is there."""
    from zentrack.deploy.launch.launcher import PEER_LOST

    flags = ("--set", "timing=realtime", "--set", "duration=16")
    with rt.two_hosts("n") as hosts:
        robot, ws, probe = start_realtime(across, procs, hosts, *flags)
        probe.wait_line(at_tick(150), 120)
        hosts.link(False)
        t_cut = time.monotonic()
        assert ws.child.wait(120) == 1, ws.child.text[-6000:]
        t_ws = time.monotonic() - t_cut
        assert robot.child.wait(120) == 1, robot.child.text[-6000:]
        t_robot = time.monotonic() - t_cut
        probe.proc.send_signal(signal.SIGINT)
        probe.wait(20)
    bound = 10.0 + PEER_LOST + 10.0  # the lease, the wait for the host, the stop
    (ws_line,) = ws.result()["failures"]
    (robot_line,) = robot.result()["failures"]
    print(f"never healed: workstation exit 1 {t_ws:.1f} s after the cut: {ws_line}")
    print(f"robot host exit 1 {t_robot:.1f} s after the cut: {robot_line}")
    assert t_ws <= bound, f"the workstation ended {t_ws:.1f} s after the cut (bound {bound})"
    assert ws_line.startswith("lost host robot") and "r1" in ws_line, ws_line
    assert robot_line.startswith("lost host ws") and "record.mcap" in robot_line, robot_line
    assert f"failure: {ws_line}" in ws.child.text and f"failure: {robot_line}" in robot.child.text
    log, kept = rt.read_log(ws.out / "run.mcap"), rt.read_log(robot.out / "record.mcap")
    rows = []
    for key, n in summary_of(robot, "r1/sim")["published"].items():
        seqs = {
            m.seq
            for lg in (log, kept)
            for m in lg.msgs(key)
            if not key.endswith("/event") or m.source == "sim/r1"
        }
        rows.append(f"{key.split('/', 2)[2]}: {len(seqs)} of {n}")
        assert seqs == set(range(n)), rows[-1]
    print("run.mcap + record.mcap: " + ", ".join(rows))


def test_stalled_link_held_then_released(across, procs, rt, tmp_path) -> None:
    """The relay holds every byte for 2 s, then releases them all at once (a stalled Wi-Fi
    link): the robot stops within 0.4 s of the stall, refuses the released backlog as stale,
    tracks again within 1 s of the release, and nothing is lost."""
    sc = load_scenario(SCENARIO, ["timing=realtime", "duration=12"])
    T, bound = sc.T, sc.robots[0].safety.cmd_timeout
    with rt.two_hosts("s") as hosts:
        relay_flags, ctl = start_relay(procs, rt, hosts, tmp_path)
        flags = ("--set", "timing=realtime", "--set", "duration=12", *relay_flags)
        robot, ws, probe = start_realtime(across, procs, hosts, *flags)
        probe.wait_line(at_tick(40), 120)
        canary = rt.Canary()
        assert rt.netlab.relay_command(ctl, "stall")["stalled"]
        t_stall = time.monotonic()
        probe.wait_line(at_tick(probe_ticks(probe.lines)[-1].k + round(2.0 / T)), 30)
        assert not rt.netlab.relay_command(ctl, "release")["stalled"]
        t_release = time.monotonic()
        ticks = finish(robot, ws, probe)
        stall = canary.stop()  # a machine stall is added to the bounds
    stop_s, resume_s = outage(ticks, t_stall, t_release, T, bound)
    sim = summary_of(robot, "r1/sim")
    print(
        f"stall 2 s: zero twist {stop_s:.3f} s after the stall, tracking {resume_s:.3f} s after "
        f"the release, {sim['stale_cmds']} stale commands refused"
    )
    assert stop_s <= 0.4 + stall and resume_s <= 1.0 + stall, stall
    assert sim["stale_cmds"] >= 1, "the released backlog was refused as stale"
    log = rt.read_log(ws.out / "run.mcap")
    for key, n in sim["published"].items():
        got = [m for m in log.msgs(key) if not key.endswith("/event") or m.source == "sim/r1"]
        assert len(got) == n, f"{key}: {len(got)} logged of {n} published"


@pytest.mark.parametrize("restart_delay", sorted(RESUME_BOUND))
def test_robot_host_router_killed_and_restarted(across, procs, rt, restart_delay) -> None:
    """SIGKILL of the robot host's router: the robot's own launcher restarts it after
    ``restart_delay``, the robot's session and the workstation's router reconnect; the robot,
    cut from its controllers, applies the deadman (its summary), never a stale command, and
    tracks again within RESUME_BOUND of the new router's listening socket (seen by the probe,
    which reconnects to it every 10 ms; the canary's worst stall added)."""
    sets = ["timing=realtime", "duration=14", f"supervision.restart_delay={restart_delay}"]
    sc = load_scenario(SCENARIO, sets)
    T, bound = sc.T, sc.robots[0].safety.cmd_timeout
    flags = tuple(f for s in sets for f in ("--set", s))
    with rt.two_hosts("r") as hosts:
        robot, ws, probe = start_realtime(across, procs, hosts, *flags)
        probe.wait_line(at_tick(40), 120)
        canary, t_kill, t_listen, t_up = kill_router(robot, rt, procs, hosts)
        ticks = finish(robot, ws, probe)
        stall = canary.stop()  # a machine stall is added to the bounds
    after = [a for a in ticks if a.t >= t_listen]
    resumed = next(a for a in after if a.source in ("mit", "fl"))
    worst = max(a.k - a.cmd_seq for a in ticks if a.cmd_seq is not None)
    sim = summary_of(robot, "r1/sim")
    print(
        f"robot host router killed (restart_delay {restart_delay} s): listening "
        f"{t_listen - t_kill:.3f} s after the kill (ready line {t_up - t_kill:.3f} s), tracking "
        f"{resumed.t - t_listen:.3f} s after it listened (stall {stall:.3f} s); deadman events "
        f"{sim['deadman_events']}"
    )
    assert resumed.t - t_listen <= RESUME_BOUND[restart_delay] + stall
    assert worst * T <= bound + 1e-9
    # the outage's deadman: the probe saw none of it (it was cut off too), so the robot's
    # count is compared with the deadman episodes the probe saw before the kill
    seen = [a.source == "deadman" for a in ticks if a.t < t_kill]
    episodes = sum(1 for i, d in enumerate(seen) if d and (i == 0 or not seen[i - 1]))
    assert sim["completed"] and sim["deadman_events"] >= episodes + 1
    res = robot.result()
    assert [c["restarts"] for c in res["children"] if c["kind"] == "router"] == [1]
    # what the probe could not see, the robot's own log says: each deadman acted when its
    # last command's pose was at most cmd_timeout + one period old
    ages = [float(m) for m in re.findall(r"deadman: .*, ([0-9.]+) s old\)", robot.child.text)]
    print(f"robot host's deadman acted at command ages {ages} s")
    assert ages and max(ages) <= bound + T


def one_host_variant(path: Path) -> str:
    """The scenario's text without its placement: the same run on one host."""
    out, skip = [], False
    for line in SCENARIO.read_text().splitlines():
        if line.startswith("["):
            skip = line.startswith("[hosts.")
        if skip or line.startswith(("host =", "default_host =")):
            continue
        out.append(line)
    path.write_text("\n".join(out) + "\n")
    return path


def iae(mcap: Path) -> float:
    from zentrack.analysis.align import to_result
    from zentrack.analysis.log import read_log
    from zentrack.analysis.metrics import result_row

    return float(result_row(to_result(read_log(mcap), "r1"))["iae"])


def test_realtime_across_hosts_tracks_like_one_host(across, launch, rt, tmp_path) -> None:
    """The same realtime run (the hot swap at 10 s included) on one host and across two:
    IAE within 10 %."""
    flags = ("--set", "timing=realtime", "--set", "duration=12")
    one = launch(one_host_variant(tmp_path / "one_host.toml"), *flags, name="one")
    assert one.child.wait(120) == 0, one.child.text[-4000:]
    with rt.two_hosts("i") as hosts:
        robot = across(hosts, "robot", SCENARIO, *flags)
        ws = across(hosts, "ws", SCENARIO, *flags)
        assert ws.child.wait(120) == 0, ws.child.text[-4000:]
        assert robot.child.wait(60) == 0, robot.child.text[-4000:]
    a, b = iae(one.mcap), iae(ws.out / "run.mcap")
    print(f"realtime IAE: one host {a:.4f}, two hosts {b:.4f} ({(b - a) / a:+.1%})")
    assert abs(b - a) <= 0.10 * a


def test_pose_watch_reports_silence_and_its_end() -> None:
    from zentrack.deploy.launch.operator import PoseWatch

    w = PoseWatch(silent_after=0.5)
    assert w.on_pose("r1", 10.0, 4.0, 40) is None
    assert w.check(10.4) == []
    ((robot, kind, detail, stamp),) = w.check(10.6)
    assert (robot, kind, stamp) == ("r1", "robot_silent", 4.0) and "last tick 40" in detail
    assert w.check(11.0) == [], "one Event per silence"
    kind, detail, stamp = w.on_pose("r1", 12.5, 6.0, 60)
    assert (kind, stamp) == ("robot_heard", 6.0) and "19 ticks" in detail and "2.50 s" in detail
    w.done("r1")
    assert w.check(20.0) == [] and w.on_pose("r1", 20.0, 7.0, 70) is None, "ended: not a lost link"


TLS_SETS = (
    "--set",
    'hosts.robot.listen=["tls/10.231.0.1:7447"]',
    "--set",
    'hosts.ws.listen=["tls/10.231.0.2:7447"]',
)

#: a session made from a JSON spec {"endpoint", "ca"?, "user"?, "password"?, "config"?};
#: prints OPENED (after a put) or REFUSED
INTRUDER = """
import json, sys, zenoh
spec = json.loads(sys.argv[1])
conf = zenoh.Config.from_file(spec["config"]) if "config" in spec else zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", json.dumps([spec["endpoint"]]))
conf.insert_json5("scouting/multicast/enabled", "false")
if "ca" in spec:
    conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(spec["ca"]))
if "user" in spec:
    conf.insert_json5("transport/auth/usrpwd/user", json.dumps(spec["user"]))
    conf.insert_json5("transport/auth/usrpwd/password", json.dumps(spec["password"]))
try:
    s = zenoh.open(conf)
except Exception as e:
    print("REFUSED", type(e).__name__, flush=True)
else:
    s.put("zentrack/r1/cmd/mit", b"intruder")
    print("OPENED", flush=True)
    s.close()
"""


def make_site(rt, procs, tmp_path: Path) -> Path:
    site = tmp_path / "site"
    child = procs.start(
        rt.zentrack_argv("site", "init", str(site), "--scenario", str(SCENARIO), *TLS_SETS)
    )
    assert child.wait(60) == 0, child.text
    return site


def test_secure_two_hosts_lockstep_equals_simulate(across, procs, rt, tmp_path) -> None:
    """--secure across hosts: the routers link over mutual TLS (certificates of the site's
    CA, zentrack site init) and a shared router secret; each host's components are clients of
    their own router with per-run credentials and its ACL; the run still equals simulate."""
    site = make_site(rt, procs, tmp_path)
    flags = ("--secure", "--site", str(site), *TLS_SETS)
    with rt.two_hosts("c") as hosts:
        robot = across(hosts, "robot", SCENARIO, *flags)
        ws = across(hosts, "ws", SCENARIO, *flags)
        assert ws.child.wait(180) == 0, ws.child.text[-6000:]
        assert robot.child.wait(60) == 0, robot.child.text[-6000:]
    sc = load_scenario(SCENARIO)
    rt.check_robot(rt.read_log(ws.out / "run.mcap"), sc, "r1")
    secret = (site / "router.secret").read_text().strip().partition(":")[2].encode()
    keys = [k.read_text().splitlines()[1].encode() for k in (site / "hosts").glob("*.key")]
    for run in (robot, ws):
        assert not (run.out / "security").exists(), "the run's credentials are gone"
        for f in run.out.rglob("*"):  # logs, summaries, result, metadata, the MCAP
            if f.is_file():
                data = f.read_bytes()
                assert secret not in data and not any(k in data for k in keys), f
        for text in (run.child.text,):
            assert secret.decode() not in text


def test_secure_two_hosts_refuse_unauthenticated_sessions(across, procs, rt, tmp_path) -> None:
    """During a secure realtime run across hosts, in either namespace, a session without
    credentials cannot connect: not to its host's router on loopback (no user), not to a
    router's TLS endpoint (no certificate of the site's CA, even with the CA to trust); the
    robot tracks on, and none of the intruders' bytes reached the log."""
    site = make_site(rt, procs, tmp_path)
    flags = ("--set", "timing=realtime", "--set", "duration=10", "--secure", "--site", str(site))
    with rt.two_hosts("u") as hosts:
        robot = across(hosts, "robot", SCENARIO, *flags, *TLS_SETS)
        ws = across(hosts, "ws", SCENARIO, *flags, *TLS_SETS)
        ws.child.wait_line(lambda s: "go:" in s, 120)
        ca = str(site / "ca.pem")
        user, _, password = (site / "router.secret").read_text().strip().partition(":")
        secret = {"user": user, "password": password}
        pids = rt.pids_with(str(robot.out)) + rt.pids_with(str(ws.out))
        assert len(pids) >= 6  # two launchers, two routers, the components
        for pid in pids:  # no secret on a command line or in an environment
            for part in ("cmdline", "environ"):
                with contextlib.suppress(OSError):
                    assert password.encode() not in Path(f"/proc/{pid}/{part}").read_bytes()
        attempts = {
            "robot loopback": ("robot", {"endpoint": f"tcp/127.0.0.1:{robot.port}"}),
            "robot tls, from the robot host": (
                "robot",
                {"endpoint": "tls/10.231.0.1:7447", "ca": ca},
            ),
            "ws loopback": ("ws", {"endpoint": f"tcp/127.0.0.1:{ws.port}"}),
            "ws tls, from the ws host": ("ws", {"endpoint": "tls/10.231.0.2:7447", "ca": ca}),
            "robot tls, from the ws host": ("ws", {"endpoint": "tls/10.231.0.1:7447", "ca": ca}),
            # the routers' own password, but no certificate: mutual TLS alone refuses it
            "robot tls, the routers' password, no certificate": (
                "ws",
                {"endpoint": "tls/10.231.0.1:7447", "ca": ca, **secret},
            ),
        }
        said = {}
        for what, (host, spec) in attempts.items():
            c = procs.start(hosts.argv(host, [sys.executable, "-c", INTRUDER, json.dumps(spec)]))
            assert c.wait(60) == 0, c.text
            said[what] = c.text.strip().splitlines()[-1]
        # the control: the same code with a credential of the run connects
        logger_conf = ws.out / "security" / "clients" / "logger.json5"
        spec = {"endpoint": f"tcp/127.0.0.1:{ws.port}", "config": str(logger_conf)}
        c = procs.start(hosts.argv("ws", [sys.executable, "-c", INTRUDER, json.dumps(spec)]))
        assert c.wait(60) == 0 and c.text.strip().endswith("OPENED"), c.text
        assert ws.child.wait(120) == 0, ws.child.text[-6000:]
        assert robot.child.wait(60) == 0, robot.child.text[-6000:]
    print("intruders:", said)
    assert all(v.startswith("REFUSED") for v in said.values()), said
    log = rt.read_log(ws.out / "run.mcap")
    cmds = log.msgs("zentrack/r1/cmd/mit")
    assert cmds and all(not isinstance(m, bytes) for m in cmds)
    applied = log.msgs("zentrack/r1/applied")
    tracked = [a for a in applied if a.pose_seq >= 10 and a.controller in ("mit", "fl")]
    assert len(tracked) >= 0.9 * len([a for a in applied if a.pose_seq >= 10])


def test_mid_run_start_on_the_robot_host(across, rt) -> None:
    """A controller placed on the robot host with ``start_at``: the robot host's launcher
    (not the operator's) starts it when the robot's pose stamp passes it, and the operator's
    switch to it at 5 s takes effect."""
    flags = (
        "--set", "timing=realtime", "--set", "duration=8",
        "--set", "robots.0.controllers.1.start_at=3.0", "--set", "robots.0.switches.0.t=5.0",
    )  # fmt: skip
    with rt.two_hosts("m") as hosts:
        robot = across(hosts, "robot", SCENARIO, *flags)
        ws = across(hosts, "ws", SCENARIO, *flags)
        assert ws.child.wait(120) == 0, ws.child.text[-6000:]
        assert robot.child.wait(60) == 0, robot.child.text[-6000:]
    assert "mid-run start of r1/fl" in robot.child.text
    log = rt.read_log(ws.out / "run.mcap")
    fl = log.msgs("zentrack/r1/cmd/fl")
    assert fl and min(c.pose_seq for c in fl) >= 30, "fl answered only after its start"
    applied = log.msgs("zentrack/r1/applied")
    assert {a.controller for a in applied if a.pose_seq >= 55} == {"fl"}


def test_trajectory_lookahead_feeds_a_robot_side_controller_across_a_slow_link(
    across, procs, rt, tmp_path
) -> None:
    """100 ms added each way: a controller beside the robot gets its reference from the
    workstation a round trip (2 periods) late — it starves at the deadman's bound without a
    lookahead (bench hosts: 51 % deadman ticks).  With ``trajectory_lookahead = 3`` the
    references arrive before their poses: every tick of ``fl`` (on the robot host, selected
    from 2 s) answers its own pose at once and nothing is ever stale."""
    with rt.two_hosts("a") as hosts:
        relay_flags, ctl = start_relay(procs, rt, hosts, tmp_path)
        assert rt.netlab.relay_command(ctl, "delay 100 0")["delay_ms"] == 100.0
        flags = (
            "--set", "timing=realtime", "--set", "duration=8",
            "--set", "robots.0.switches.0.t=2.0", "--set", "robots.0.trajectory_lookahead=3",
            *relay_flags,
        )  # fmt: skip
        robot, ws, probe = start_realtime(across, procs, hosts, *flags)
        ticks = finish(robot, ws, probe)
    late = [a for a in ticks if a.k >= 30]
    by_fl = [a for a in late if a.source == "fl"]
    print(
        f"100 ms each way, lookahead 3: {len(by_fl)}/{len(late)} ticks from fl after 3 s, "
        f"{sum(a.cmd_seq == a.k for a in by_fl)} answering their own pose"
    )
    assert len(by_fl) == len(late), [a.source for a in late if a.source != "fl"][:10]
    assert sum(a.cmd_seq == a.k for a in by_fl) >= 0.9 * len(by_fl)
    assert summary_of(robot, "r1/sim")["stale_cmds"] == 0


#: the liveliness tokens a client of ENDPOINT sees (a JSON list of key expressions)
TOKENS = """
import json, sys, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
conf.insert_json5("scouting/multicast/enabled", "false")
with zenoh.open(conf) as s:
    keys = [str(r.ok.key_expr) for q in sys.argv[2:] for r in s.liveliness().get(q) if r.ok]
print(json.dumps(keys), flush=True)
"""


def test_view_on_the_workstation_sees_the_robot_host(across, procs, rt) -> None:
    """``--view`` on the workstation's launcher, the robot on the other host: a Foxglove
    client inside the workstation's namespace (the view serves on its loopback) receives the
    robot's poses and the commands of both controllers — ``fl`` beside the robot, ``mit`` on
    the workstation — stamps stepping by T, values equal to the log's; the view published
    nothing and declared no token."""
    pytest.importorskip("websockets.sync.client")
    T = load_scenario(SCENARIO).T
    # 7 s: the scenario's switch at 10 s would never happen (a scenario error): none
    flags = ("--set", "timing=realtime", "--set", "duration=7", "--set", "robots.0.switches=[]")
    topics = {  # Foxglove topic -> the run's key
        "/r1/pose": "zentrack/r1/pose",
        "/r1/reference": "zentrack/r1/reference",
        "/r1/cmd/mit": "zentrack/r1/cmd/mit",
        "/r1/cmd/fl": "zentrack/r1/cmd/fl",
        "/r1/gains/mit": "zentrack/r1/state/mit",
        "/r1/gains/fl": "zentrack/r1/state/fl",
    }
    port = rt.free_port()  # any port: the namespace has its own
    client = [sys.executable, rt.foxglove.__file__]
    with rt.two_hosts("v") as hosts:
        robot = across(hosts, "robot", SCENARIO, *flags)
        ws = across(hosts, "ws", SCENARIO, *flags, "--view", str(port))
        url = rt.foxglove.view_url(ws.child, 120)
        assert url == f"ws://127.0.0.1:{port}"
        fox = procs.start(hosts.argv("ws", [*client, url, *topics]))
        fox.wait_line(lambda s: '"op": "message"' in s and '"/r1/pose"' in s, 60)
        probe = procs.start(  # while the view is up: the tokens, seen from either host
            hosts.argv(
                "robot",
                [sys.executable, "-c", TOKENS, f"tcp/127.0.0.1:{robot.port}",
                 alive_all("zentrack"), "zentrack/@run/alive/**"],
            )
        )  # fmt: skip
        assert probe.wait(60) == 0, probe.text
        assert ws.child.wait(120) == 0, ws.child.text[-6000:]
        assert robot.child.wait(60) == 0, robot.child.text[-6000:]
        assert fox.wait(30) == 0, fox.text[-4000:]  # the view closed the connection
    events = [json.loads(s) for s in fox.lines if s.startswith("{")]
    assert events[0]["op"] == "serverInfo" and events[-1]["op"] == "closed"
    advertised = {e["topic"]: e for e in events if e["op"] == "advertise"}
    assert set(topics) <= set(advertised), sorted(advertised)
    for t in topics:
        assert (advertised[t]["encoding"], advertised[t]["schemaName"]) == (
            "json",
            "zentrack.view." + {"pose": "Pose", "reference": "Reference", "cmd": "Twist",
                                "gains": "ControllerState"}[t.split("/")[2]],
        )  # fmt: skip
    got: dict[str, list[dict[str, Any]]] = {t: [] for t in topics}
    for e in events:
        if e["op"] == "message":
            got[e["topic"]].append(e["msg"])
    log = rt.read_log(ws.out / "run.mcap")
    print(
        "view on the workstation: "
        + ", ".join(f"{t} {len(m)} of {len(log.msgs(topics[t]))} logged" for t, m in got.items())
    )
    for topic, key in topics.items():
        msgs = got[topic]
        assert len(msgs) >= 15 and all(m["robot"] == "r1" for m in msgs), (topic, len(msgs))
        steps = [round((b["stamp"] - a["stamp"]) / T, 6) for a, b in itertools.pairwise(msgs)]
        assert all(s >= 1 and s == int(s) for s in steps), (topic, steps)
        logged = {m.seq: m for m in log.msgs(key)}
        for m in msgs:
            assert {k: v for k, v in m.items() if k != "robot"} == logged[m["seq"]].to_dict()
    # the placement: the poses and fl's commands were published on the robot host only
    for run, mine, theirs in ((robot, "r1/sim", "r1/mit"), (ws, "r1/mit", "r1/sim")):
        local = {c["label"] for c in run.result()["children"] if not c["remote"]}
        assert mine in local and theirs not in local, (run.host, local)
    assert "view" in {c["label"] for c in ws.result()["children"] if not c["remote"]}
    assert summary_of(robot, "r1/sim")["published"]["zentrack/r1/pose"] >= 60
    assert summary_of(robot, "r1/fl")["published"]["zentrack/r1/cmd/fl"] >= 15

    # read-only: no token, no publisher, nothing in the log from the view
    tokens = json.loads(probe.lines[-1])
    assert any("/launcher/" in t for t in tokens) and not [t for t in tokens if "view" in t]
    rows = [r for run in (robot, ws) for r in json.loads((run.out / "summaries.json").read_text())]
    (view,) = [r for r in rows if r.get("component") == "view"]
    assert view["published"] == {} and view["rc"] == 0 and view["rejected"] == {}
    assert view["robots"] == ["r1"] and view["received"].get("zentrack/r1/pose", 0) >= 15
    logger = next(r for r in rows if r.get("component") == "logger")
    for k, n in logger["channels"].items():  # every message recorded comes from a publisher
        if not k.endswith("/event"):  # the launchers' Events too (they print no summary)
            assert n == sum((r.get("published") or {}).get(k, 0) for r in rows), k
    sources = {e.source for e in log.msgs("zentrack/r1/event")}
    assert not [s for s in sources if s.startswith("view")], sources
    drain = logger["drain"]
    assert not [t for t in drain["remaining"] + drain["no_done"] if "/view" in t], drain


class _Query:
    """What :meth:`LoggerNode.take_record` uses of a Zenoh query: its payload and reply."""

    def __init__(self, payload: bytes) -> None:
        self.key_expr = "zentrack/@run/record"
        self.payload = type("Z", (), {"to_bytes": lambda _self: payload})()
        self.replies: list[bytes] = []

    def reply(self, key: str, payload: bytes) -> None:
        self.replies.append(payload)


def test_logger_merges_only_what_its_record_misses_after_the_last_recorded(
    tmp_path, capsys, rt
) -> None:
    """The logger recorded poses 0–4 and 7 (5 and 6 lost mid-run) and the sim's Event 0; a
    host hands over poses 0–9 and Events 0–1 of the sim and 0 of a launcher: only poses 8, 9
    and the sim's Event 1 are written (the launcher's Event is new for its source), 5–6 stay
    counted in seq_gaps; a malformed record and one after the close get no reply."""
    import logging
    import threading

    from zentrack.components.logger import LoggerNode, build_parser, config_of_args, pack_record
    from zentrack.messages.logfile import McapLog
    from zentrack.messages.wire import Event, Keys, Pose, encode

    keys = Keys("r1")
    out = tmp_path / "run.mcap"
    args = build_parser().parse_args(["--out", str(out)])
    mlog = McapLog(str(out), prefix="zentrack")
    import msgspec

    cfg = msgspec.structs.replace(config_of_args(args), drain_ignore=())
    node = LoggerNode(cfg, "k", mlog, threading.Event(), logging.getLogger("t"))

    def pose(k: int) -> bytes:
        return encode(Pose(stamp=0.1 * k, seq=k, x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0))

    def event(k: int, source: str) -> bytes:
        return encode(Event(stamp=0.0, seq=k, kind="start", detail="", source=source))

    for k in (0, 1, 2, 3, 4, 7):
        mlog.write(k, keys.pose, pose(k))
    mlog.write(8, keys.event, event(0, "sim/r1"))
    bad = _Query(b"\x01\x02")
    node.take_record(bad)
    record = [(keys.pose, pose(k)) for k in range(10)]
    record += [(keys.event, event(0, "sim/r1")), (keys.event, event(1, "sim/r1"))]
    record += [(keys.event, event(0, "launcher/robot"))]
    good = _Query(pack_record("robot", record))
    node.take_record(good)
    assert bad.replies == [] and good.replies == [b"taken 13"]
    node.summary()
    late = _Query(pack_record("robot", record))
    node.take_record(late)
    assert late.replies == [], "the file is finished: the host keeps its record"
    line = next(s for s in capsys.readouterr().out.splitlines() if "ZENTRACK_SUMMARY" in s)
    summary = json.loads(line.split("ZENTRACK_SUMMARY ", 1)[1])
    assert summary["recovered"] == {keys.pose: 2, keys.event: 2}
    assert summary["seq_gaps"] == {keys.pose: 2}
    log = rt.read_log(out)
    assert [m.seq for m in log.msgs(keys.pose)] == [0, 1, 2, 3, 4, 7, 8, 9]
    assert sorted((m.source, m.seq) for m in log.msgs(keys.event)) == [
        ("launcher/robot", 0), ("sim/r1", 0), ("sim/r1", 1),
    ]  # fmt: skip
