"""Runtime, realtime: the 10 Hz schedule, hot swap by key, the deadman, restarts, Ctrl-C.

Real processes on loopback Zenoh.  The test observes the run through its own client session
of the launcher's router (``--port``) and reads the MCAP log back afterwards.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import re
import signal
import subprocess
import time

import msgpack
import numpy as np
import pytest

from zentrack.components.common import parse_summaries
from zentrack.components.node import LivenessWatch
from zentrack.config.scenario import load_scenario
from zentrack.control.simulate import n_ticks
from zentrack.messages.wire import (
    Applied,
    ControllerState,
    Event,
    Keys,
    Pose,
    Select,
    encode,
)

pytestmark = pytest.mark.integration

HOTSWAP = """
name = "rt_hotswap"
duration = 5.0
timing = "realtime"

[[robots]]
name = "r1"
selected = "fixed"
trajectory = {{ shape = "circle" }}
[[robots.controllers]]
name = "fixed"
law = "fixed"
params = {{ kx = 1.0, ky = 1.0 }}
[[robots.controllers]]
name = "mit"
law = "mit"
[[robots.controllers]]
name = "fl"
law = "fl"
{switches}
"""


def pid_of(lc, label: str) -> int:
    """The pid of the latest start of a child, from the launcher's output."""
    pids = re.findall(rf"started {re.escape(label)} \(pid (\d+)\)", lc.child.text)
    assert pids, f"{label} was not started:\n{lc.child.text[-3000:]}"
    return int(pids[-1])


def select(rt, lc, robot: str, controller: str, timeout: float = 30) -> subprocess.CompletedProcess:
    argv = rt.zentrack_argv(
        "select", robot, controller, "--connect", lc.endpoint, "--mode", "client", "--timeout", "5"
    )
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout)


def test_realtime_period_hot_swap_and_malformed_input(launch, rt, tmp_path) -> None:
    """5 s at 10 Hz: every tick published once, every pose answered by the selected
    controller, 20 switches by key at their ticks, malformed input dropped.

    The period's jitter is a performance figure, not a contract: it is measured by
    ``python -m bench loop`` (docs/performance.md) and only printed here."""
    times = [round(0.2 * i, 1) for i in range(1, 21)]  # 0.2 … 4.0 s
    cyc = itertools.cycle(["mit", "fl", "fixed"])
    sw = "".join(f'[[robots.switches]]\nt = {t}\ncontroller = "{next(cyc)}"\n' for t in times)
    path = rt.write_scenario(tmp_path / "rt_hotswap.toml", HOTSWAP.format(switches=sw))
    sc = load_scenario(path)
    n = n_ticks(sc.duration, sc.T)
    lc = launch(path)
    keys = Keys("r1")
    with rt.client_session(lc.endpoint) as s:
        poses = rt.Recorder(s, keys.pose, Pose)
        events = rt.Recorder(s, keys.event, Event)
        poses.wait_for(lambda p: p.seq == 0, 60)
        canary = rt.Canary()
        poses.wait_for(lambda p: p.stamp >= 1.0, 60)
        # malformed input: not msgpack; a non-finite twist on the selected key; a Select
        # without its field; a Select naming a controller that is not running
        s.put(keys.cmd("mit"), b"\xc1\xc1 not msgpack")
        for c in ("fixed", "mit", "fl"):
            bad = {
                "stamp": 1.0,
                "seq": 0,
                "v": float("nan"),
                "w": 0.0,
                "controller": c,
                "pose_seq": 10,
            }
            s.put(keys.cmd(c), msgpack.packb(bad))
        s.put(keys.select, msgpack.packb({"stamp": 1.0, "seq": 0}))
        s.put(keys.select, encode(Select(stamp=0.0, seq=1, controller="ghost")))
        events.wait_for(lambda e: e.kind == "select_refused" and "ghost" in e.detail, 10)
    assert lc.child.wait(60) == 0, lc.child.text[-6000:]
    machine_stall = canary.stop()

    log = rt.read_log(lc.mcap)
    pose_times = np.array(log.times("zentrack/r1/pose"), dtype=np.int64)
    pose_msgs = log.msgs("zentrack/r1/pose")
    seqs = [p.seq for p in pose_msgs]
    assert seqs == sorted(set(seqs)) and set(seqs) <= set(range(n)) and seqs[-1] == n - 1
    dt = np.diff(pose_times) / 1e9
    jitter = np.abs(dt - sc.T)
    p99 = float(np.percentile(jitter, 99))
    print(
        f"pose period: mean {dt.mean() * 1e3:.2f} ms, p99 |dt - T| {p99 * 1e3:.2f} ms, "
        f"max {jitter.max() * 1e3:.2f} ms"
    )
    # timing-dependent checks are collected: on a machine that stalled every process (the
    # canary saw it) they cannot be judged; everything else is asserted strictly
    timing: list[str] = []
    if len(seqs) < n:  # the drift-free ticker skips a tick it is a whole period late for
        timing.append(f"ticks skipped: {sorted(set(range(n)) - set(seqs))}")

    applied = log.msgs("zentrack/r1/applied")
    assert all(isinstance(a, Applied) for a in applied)
    assert [a.pose_seq for a in applied] == seqs, "exactly one Applied per tick"
    # from the selected controller, or (only if its commands went stale) the deadman's zero
    assert all(a.controller in (a.selected, "deadman") for a in applied)
    dead = [a.pose_seq for a in applied if a.controller == "deadman"]
    assert all(a.v == 0.0 and a.w == 0.0 for a in applied if a.controller == "deadman")
    if dead:
        timing.append(f"deadman (commands older than 0.3 s) at ticks {dead}")
    assert all(math.isfinite(a.v) and math.isfinite(a.w) for a in applied)
    # every pose answered: each applied command is the selected controller's answer to it
    cmds = {
        c: {m.pose_seq: m for m in log.msgs(f"zentrack/r1/cmd/{c}")} for c in ("fixed", "mit", "fl")
    }
    lim = sc.robot("r1").safety.limits
    unanswered = []
    for a in applied:
        if a.controller == "deadman":
            continue
        m = cmds[a.selected][a.pose_seq]
        v = max(-lim.v_max, min(lim.v_max, m.v))
        w = max(-lim.w_max, min(lim.w_max, m.w))
        if abs(a.v - v) > 1e-12 or abs(a.w - w) > 1e-12:
            unanswered.append(a.pose_seq)
    if unanswered:
        timing.append(f"poses not answered before the next tick: {unanswered}")

    evs = [e for e in log.msgs("zentrack/r1/event") if isinstance(e, Event)]
    switches = [e for e in evs if e.kind == "switch"]
    assert len(switches) == 20, [e.detail for e in switches]
    for e, (t, c) in zip(
        switches, [(s.t, s.controller) for s in sc.robot("r1").switches], strict=True
    ):
        assert e.detail.endswith(f"-> {c}")
        assert e.stamp >= t - 1e-9, "never before its time"
        if e.stamp > t + 1e-9:
            timing.append(f"switch to {c} due at {t} s happened at {e.stamp:.1f} s")
    selected_at = {a.pose_seq: a.selected for a in applied}
    for e in switches:
        assert selected_at[round(e.stamp / sc.T)] == e.detail.split("-> ")[1]
    assert any(e.kind == "select_refused" and "ghost" in e.detail for e in evs)
    assert [e.kind for e in evs].count("done") >= 1

    sim = next(s for s in parse_summaries(lc.child.text) if s["component"] == "sim")
    assert sim["rejected"].get("zentrack/r1/cmd/mit", 0) >= 2
    assert sim["rejected"].get("zentrack/r1/cmd/fixed", 0) >= 1
    assert sim["rejected"].get("zentrack/r1/select", 0) >= 1
    assert sim["switches"] == 20
    if timing and machine_stall > 0.005:  # the tolerance itself
        pytest.skip(
            f"timing not judged: the machine itself stalled a sleeper by "
            f"{machine_stall * 1e3:.0f} ms during the run; " + "; ".join(timing)
        )
    assert not timing, "; ".join(timing)


DEADMAN = """
name = "rt_deadman"
duration = 12.0
timing = "realtime"

[[robots]]
name = "r1"
selected = "a"
trajectory = { shape = "circle" }
[[robots.controllers]]
name = "a"
law = "fixed"
params = { kx = 1.0, ky = 1.0 }
[[robots.controllers]]
name = "b"
law = "mit"
restart = true
[[robots.controllers]]
name = "late"
law = "fl"
start_at = 1.0
"""


def test_kill_selected_controller_deadman_restart_reselect(launch, procs, rt, tmp_path) -> None:
    """SIGKILL of the selected controller: the robot stops within 0.4 s (deadman, logged);
    starting it again and selecting it resumes tracking; a controller started mid-run can be
    selected; selecting a missing one is refused; a crashed ``restart = true`` controller is
    restarted by the launcher; the run goes on and the launcher reports the failure."""
    path = rt.write_scenario(tmp_path / "rt_deadman.toml", DEADMAN)
    lc = launch(path)
    keys = Keys("r1")
    ka, kb = keys.alive_controller("a"), keys.alive_controller("b")
    with rt.client_session(lc.endpoint) as s:
        poses = rt.Recorder(s, keys.pose, Pose)
        applied = rt.Recorder(s, keys.applied, Applied)
        events = rt.Recorder(s, keys.event, Event)
        states = rt.Recorder(s, keys.state("a"), ControllerState)
        alive = LivenessWatch(s, keys.alive_controllers)

        # a crashed controller with restart = true comes back by itself
        poses.wait_for(lambda p: p.stamp >= 1.0, 60)
        os.kill(pid_of(lc, "r1/b"), signal.SIGKILL)
        lc.child.wait_line(lambda x: "r1/b exited with -9; restarting (1/3)" in x, 10)

        # SIGKILL the selected one: the deadman stops the robot
        poses.wait_for(lambda p: p.stamp >= 2.5 and p.v != 0.0, 30)
        canary = rt.Canary()
        pid = pid_of(lc, "r1/a")
        t_kill = time.monotonic()
        os.kill(pid, signal.SIGKILL)
        t_seen, p_zero = poses.wait_for(lambda p: p.v == 0.0 and p.w == 0.0, 5, after=t_kill)
        stall = canary.stop()
        events.wait_for(lambda e: e.kind == "deadman", 5, after=t_kill)
        # When did the robot stop?  The sim integrates each tick's command over the tick, so
        # the pose stops changing at tick s* (pose s* == pose s*+1) and the zero-velocity
        # pose s*+1 is published one period later.  Wall time of tick k: t0 + k·T, with t0
        # from the earliest pose arrivals (arrival = due + lateness + delivery).
        seen = poses.snapshot()
        t0 = min(t - p.stamp for t, p in seen)
        by_seq = {p.seq: p for _, p in seen}
        k_stop = p_zero.seq - 1
        assert (by_seq[k_stop].x, by_seq[k_stop].y) == (p_zero.x, p_zero.y)
        assert by_seq[k_stop - 1].x != by_seq[k_stop].x, "still moving the tick before"
        stop_latency = t0 + by_seq[k_stop].stamp - t_kill
        print(
            f"robot stopped {stop_latency * 1e3:.0f} ms after SIGKILL (tick {k_stop}); "
            f"zero-velocity pose seen {(t_seen - t_kill) * 1e3:.0f} ms after it; "
            f"machine stall {stall * 1e3:.0f} ms"
        )
        assert stop_latency <= 0.4 or stall > 0.02, f"stopped after {stop_latency:.3f} s"
        assert stop_latency <= 0.4 + stall
        assert t_seen - t_kill <= 0.4 + 0.1 + stall

        # selecting a controller that is not running is refused, nothing changes
        res = select(rt, lc, "r1", "ghost")
        assert res.returncode == 2 and "not running" in res.stderr, res.stderr

        # start it again (as an operator would, same command line) and select it again
        assert not alive.wait_absent([ka], 10)
        argv = re.findall(r"started r1/a \(pid \d+\): zentrack (.*)", lc.child.text)[-1].split()
        mine = procs.start(rt.zentrack_argv(*argv))
        assert not alive.wait_present([ka, kb], 30)
        t_alive = time.monotonic()
        res = select(rt, lc, "r1", "a")
        assert res.returncode == 0, res.stderr
        t_res, first = applied.wait_for(lambda a: a.controller == "a", 10, after=t_alive)
        _, st0 = states.wait_for(lambda m: True, 10, after=t_res)
        _, st1 = states.wait_for(lambda m: m.stamp >= st0.stamp + 2.5, 10)
        rho0, rho1 = math.hypot(st0.ex, st0.ey), math.hypot(st1.ex, st1.ey)
        print(
            f"tracking resumed at t = {first.stamp:.1f} s: error {rho0:.3f} m -> "
            f"{rho1:.3f} m 2.5 s later"
        )
        # stopped, the error would grow by the reference's 0.25 m/s; tracking shrinks it (at a
        # rate the ω limit bounds when the heading is far off after the stop)
        assert rho1 < 0.8 * rho0

        # a controller started mid-run can be selected
        res = select(rt, lc, "r1", "late")
        assert res.returncode == 0 and "switched" in res.stdout, (res.stdout, res.stderr)
        applied.wait_for(lambda a: a.controller == "late", 5, after=time.monotonic() - 1.0)
        events.wait_for(lambda e: e.kind == "done" and e.source == "sim/r1", 30)
        alive.undeclare()
    mine.proc.send_signal(signal.SIGINT)
    assert mine.wait(10) == 0
    rc = lc.child.wait(60)
    assert rc == 1, "the killed controller is a failure of the run"
    assert "FAILED: r1/a exited with -9" in lc.child.text

    log = rt.read_log(lc.mcap)
    evs = log.msgs("zentrack/r1/event")
    dead = [e for e in evs if e.kind == "deadman"]
    assert dead and "'a'" in dead[0].detail
    assert any(e.kind == "deadman_clear" for e in evs)
    assert any(e.kind == "switch" and e.detail == "a -> late" for e in evs)
    srcs = [a.controller for a in log.msgs("zentrack/r1/applied")]
    assert "deadman" in srcs and srcs[-1] == "late"
    # one Applied per tick, throughout (a tick the ticker skipped has neither)
    seqs = [p.seq for p in log.msgs("zentrack/r1/pose")]
    assert [a.pose_seq for a in log.msgs("zentrack/r1/applied")] == seqs
    sim = next(s for s in parse_summaries(lc.child.text) if s["component"] == "sim")
    assert len(seqs) + sim["missed_ticks"] == 121


CTRL_C = """
name = "rt_ctrl_c"
duration = 120.0
timing = "realtime"

[defaults]
trajectory = { shape = "circle" }
[[defaults.controllers]]
name = "fixed"
law = "fixed"
[[defaults.controllers]]
name = "fl"
law = "fl"

[[robots]]
name = "r1"
[[robots]]
name = "r2"
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupting_launch_leaves_nothing_behind(launch, rt, tmp_path, sig) -> None:
    """Ctrl-C (SIGINT to the launcher's process group) or SIGTERM: every child stops, no
    process is left, the log is finished and readable, the exit status is 128 + signal."""
    path = rt.write_scenario(tmp_path / "rt_ctrl_c.toml", CTRL_C)
    lc = launch(path)
    with rt.client_session(lc.endpoint) as s:
        for r in ("r1", "r2"):
            rec = rt.Recorder(s, Keys(r).pose, Pose)
            rec.wait_for(lambda p: p.stamp >= 0.5, 60)
    pids = [pid_of(lc, label) for label in ("router", "logger", "r1/sim", "r2/fl")]
    t0 = time.monotonic()
    os.killpg(lc.child.proc.pid, sig)
    rc = lc.child.wait(60)
    print(f"launcher exited {rc} {time.monotonic() - t0:.2f} s after {sig.name}")
    assert rc == 128 + sig, lc.child.text[-4000:]
    assert not lc.leftovers()
    for p in pids:  # reaped by the launcher: gone, not zombies
        assert not os.path.exists(f"/proc/{p}"), f"pid {p} still there"
    text = (lc.out / "launch.log").read_text()
    assert f"{sig.name}: stopping every process" in text
    assert "swept" not in text, "a child needed the final sweep"
    log = rt.read_log(lc.mcap)
    assert log.metadata.get("zentrack.logger"), "logger finished the file"
    for r in ("r1", "r2"):
        assert len(log.msgs(f"zentrack/{r}/pose")) >= 6
        kinds = [e.kind for e in log.msgs(f"zentrack/{r}/event")]
        assert "stopped" in kinds and "done" in kinds, kinds
    summaries = json.loads((lc.out / "summaries.json").read_text())
    assert {s["component"] for s in summaries} >= {
        "router",
        "logger",
        "sim",
        "controller",
        "trajectory",
    }


LATE_SWITCH = """
duration = 5.0
timing = "realtime"

[[robots]]
name = "r1"
selected = "a"
trajectory = { shape = "circle" }
switches = [{ t = 1.0, controller = "late" }]
[[robots.controllers]]
name = "a"
law = "fixed"
[[robots.controllers]]
name = "late"
law = "fl"
start_at = 1.0
"""


def test_a_switch_to_a_controller_started_mid_run_waits_for_it(launch, rt, tmp_path) -> None:
    """A scheduled switch at the very tick its controller is started (``start_at``): the
    process cannot be up then, so the operator holds the switch until its token is seen (and
    says so) — the robot never refuses it and ends on that controller."""
    path = rt.write_scenario(tmp_path / "late_switch.toml", LATE_SWITCH)
    lc = launch(path)
    assert lc.child.wait(60) == 0, lc.child.text[-6000:]
    log = rt.read_log(lc.mcap)
    events = log.msgs("zentrack/r1/event")
    assert not [e for e in events if e.kind == "select_refused"], events
    assert [e.detail for e in events if e.kind == "switch"] == ["a -> late"]
    applied = log.msgs("zentrack/r1/applied")
    assert applied[-1].controller == "late"
    assert "r1: switch to late at 1 s waits for late to be up" in lc.child.text
