"""Supervision like ros2 launch's respawn and systemd's restart limits, plus a watchdog.

Pure (deploy/launch/policy.py, made-up times): the restart backoff doubles within the window, caps,
forgets restarts older than the window, gives up at the burst; the hung-component rule fires
once, only when outputs stop while inputs go on, and not for an idle or just-armed component.

Through processes (a realtime launched run, SIGSTOP and SIGKILL from the test): a frozen
controller (its token stays alive) is found hung, its stacks are asked for, it is killed and
restarted, and its commands come back — and so again when the restarted one freezes (every
start re-arms the watchdog); a frozen trajectory is hung, its controller (no reference to
answer) is idle, not hung; a controller killed again and again is restarted after
growing delays (each at least its backoff: a lower bound, which no load can break); the crash
after ``restart_burst`` restarts in the window is final, reported failed.
"""

from __future__ import annotations

import json
import os
import re
import signal
import time
from typing import Any

import pytest

from zentrack.config.scenario import Supervision
from zentrack.deploy.launch.policy import Heartbeats, RestartPolicy
from zentrack.messages.wire import Keys, Twist

# -- pure --------------------------------------------------------------------------------------


def test_backoff_doubles_caps_forgets_and_gives_up() -> None:
    p = RestartPolicy(delay=0.5, delay_max=3.0, burst=4, interval=60.0)
    assert p.next_delay([], 0.0) == 0.5
    assert p.next_delay([1.0], 2.0) == 1.0
    assert p.next_delay([1.0, 3.0], 5.0) == 2.0
    assert p.next_delay([1.0, 3.0, 6.0], 9.0) == 3.0  # 4.0, capped
    assert p.next_delay([1.0, 3.0, 6.0, 10.0], 12.0) is None  # the 4th in the window: final
    # restarts older than the window are forgotten: back to the first delay
    assert p.next_delay([1.0, 3.0, 6.0, 10.0], 75.0) == 0.5
    assert p.next_delay([1.0, 3.0, 6.0, 10.0], 63.5) == 2.0  # 6.0 and 10.0 still count


def test_policy_from_the_scenario_defaults() -> None:
    sup = Supervision()
    p = RestartPolicy.of(sup)
    assert (p.delay, p.delay_max, p.burst, p.interval) == (
        sup.restart_delay,
        sup.restart_delay_max,
        sup.restart_burst,
        sup.restart_interval,
    )


def beats_of() -> Heartbeats:
    b = Heartbeats(hung_after=1.0)
    b.watch("r1/a", outputs=["r1/cmd/a"], needs=[("r1/pose", "r1/reference")])
    b.watch("r1/trajectory", outputs=["r1/reference"], needs=[("r1/pose",)])
    b.watch("r1/sim", outputs=["r1/pose"])
    return b


def tick(b: Heartbeats, t: float, *keys: str) -> list[str]:
    for k in keys:
        b.beat(k, t)
    return b.check(t)


def test_hung_only_when_outputs_stop_while_inputs_go_on() -> None:
    b = beats_of()
    b.arm("r1/a", 0.0)
    b.arm("r1/sim", 0.0)
    t = 0.0
    while t < 3.0:  # both answer every tick
        assert tick(b, t, "r1/pose", "r1/reference", "r1/cmd/a") == []
        t += 0.1
    while t < 5.0:  # the controller stops answering, poses and references go on
        hung = tick(b, t, "r1/pose", "r1/reference")
        if hung:
            break
        t += 0.1
    assert hung == ["r1/a"] and 3.9 < t < 4.1, (hung, t)
    assert tick(b, t + 0.1, "r1/pose", "r1/reference") == [], "reported once"
    assert 1.0 < b.silent_for("r1/a", t + 0.1) < 1.3
    b.arm("r1/a", t + 0.2)  # restarted
    assert b.check(t + 0.3) == [], "a just-restarted component gets hung_after to answer"


def test_idle_is_not_hung_and_a_silent_robot_is() -> None:
    b = beats_of()
    b.arm("r1/a", 0.0)
    b.arm("r1/sim", 0.0)
    for i in range(10):
        b.beat("r1/pose", i * 0.1)
        b.beat("r1/cmd/a", i * 0.1)
    # the robot stops publishing: it is hung; the controller has nothing to answer
    assert b.check(2.5) == ["r1/sim"]
    b.disarm("r1/sim")  # e.g. it exited
    assert b.check(10.0) == []


def test_a_frozen_trajectory_hangs_the_trajectory_only() -> None:
    """Poses go on, references stop: the controller has nothing to answer (idle); only the
    trajectory is hung."""
    b = beats_of()
    for label in ("r1/a", "r1/trajectory", "r1/sim"):
        b.arm(label, 0.0)
    t, found = 0.0, []
    while t < 2.0:
        assert tick(b, t, "r1/pose", "r1/reference", "r1/cmd/a") == []
        t += 0.1
    while t < 6.0:  # the trajectory froze
        found += tick(b, t, "r1/pose")
        t += 0.1
    assert found == ["r1/trajectory"], found
    # a pose and a reference of one robot are one group: another robot's reference does not
    # make a controller serving both answerable for the first
    b2 = Heartbeats(hung_after=1.0)
    b2.watch("a", ["r1/cmd/a", "r2/cmd/a"], [("r1/pose", "r1/reference"), ("r2/pose", "r2/ref")])
    b2.arm("a", 0.0)
    assert [h for i in range(40) for h in tick(b2, i * 0.1, "r1/pose", "r2/ref")] == []
    assert tick(b2, 4.1, "r2/pose", "r2/ref") == ["a"]
    with pytest.raises(TypeError, match="key groups"):
        b2.watch("x", ["r1/cmd/x"], ["r1/pose"])


def test_never_answered_after_arming_is_hung() -> None:
    b = beats_of()
    b.arm("r1/a", 5.0)
    b.beat("r1/cmd/a", 4.0)  # before arming: does not count
    for i in range(20):
        b.beat("r1/pose", 5.0 + i * 0.1)
        b.beat("r1/reference", 5.0 + i * 0.1)
    assert b.check(5.5) == []
    assert b.check(6.5) == ["r1/a"]


def test_bad_supervision_names_the_field(tmp_path) -> None:
    from zentrack.config.scenario import ScenarioError, load_scenario

    path = tmp_path / "s.toml"
    path.write_text(SCENARIO.format(hung_after=0.0))
    with pytest.raises(ScenarioError, match="supervision.restart_delay"):
        load_scenario(path, ["supervision.restart_delay=9", "supervision.restart_delay_max=1"])
    with pytest.raises(ScenarioError, match="supervision.restart_burst"):
        load_scenario(path, ["supervision.restart_burst=0"])


# -- through processes -------------------------------------------------------------------------

SCENARIO = """
name = "supervision"
duration = 300.0
timing = "realtime"

[supervision]
restart_delay = 0.4
restart_delay_max = 1.2
restart_burst = 3
restart_interval = 120.0
hung_after = {hung_after}

[[robots]]
name = "r1"
selected = "a"
trajectory = {{ shape = "circle" }}
trajectory_restart = true
[[robots.controllers]]
name = "a"
law = "fixed"
params = {{ kx = 1.0, ky = 1.0 }}
restart = true
"""
K = Keys("r1")
LABEL = "r1/a"


TRAJ = "r1/trajectory"


def pids_of(text: str, label: str = LABEL) -> list[int]:
    return [int(p) for p in re.findall(rf"started {re.escape(label)} \(pid (\d+)\)", text)]


def freeze_until_restarted(lc: Any, cmds: Any, label: str, n: int) -> None:
    """SIGSTOP the newest ``label``; wait until it is found hung, killed, restarted (the
    ``n``-th restart) and the controller's commands come back."""
    pid = pids_of(lc.child.text, label)[-1]
    t_stop = time.monotonic()
    os.kill(pid, signal.SIGSTOP)  # frozen: its session and token stay
    line = lc.child.wait_line(lambda x: f"{label} is hung (nothing on" in x, 60)
    print(f"{label}: SIGSTOP -> hung after {time.monotonic() - t_stop:.2f} s: {line.strip()}")
    lc.child.wait_line(lambda x: f"{label} exited with -9; restarting ({n}/3)" in x, 30)
    lc.child.wait_line(lambda x: f"started {label} (pid" in x, 30)
    assert pids_of(lc.child.text, label)[-1] != pid
    t_restart = max(t for t, _ in cmds.snapshot())
    cmds.wait_for(lambda c: True, 60, after=t_restart)  # answered again


def start_run(launch: Any, rt: Any, tmp_path: Any, hung_after: float) -> tuple[Any, Any, Any]:
    path = rt.write_scenario(tmp_path / "sup.toml", SCENARIO.format(hung_after=hung_after))
    lc = launch(path)
    cm = rt.client_session(lc.endpoint)
    s = cm.__enter__()
    cmds = rt.Recorder(s, K.cmd("a"), Twist)
    cmds.wait_for(lambda c: c.stamp >= 1.0, 90)  # the controller answers
    return lc, cm, cmds


def end_run(lc: Any, cm: Any) -> dict[str, Any]:
    cm.__exit__(None, None, None)
    os.killpg(lc.child.proc.pid, signal.SIGTERM)
    lc.child.wait(90)
    return json.loads((lc.out / "result.json").read_text())


@pytest.mark.integration
def test_a_frozen_controller_is_found_hung_killed_and_restarted(launch, rt, tmp_path) -> None:
    """... and the restarted one is watched again: frozen in turn, it is found hung too."""
    lc, cm, cmds = start_run(launch, rt, tmp_path, hung_after=2.0)
    try:
        freeze_until_restarted(lc, cmds, LABEL, 1)
        freeze_until_restarted(lc, cmds, LABEL, 2)  # the restarted controller, re-armed
    finally:
        res = end_run(lc, cm)
    [ctl] = [c for c in res["children"] if c["label"] == LABEL]
    assert ctl["restarts"] == 2 and not ctl["failed"], ctl
    (exit_at, start_at), _ = ctl["restart_log"]
    print(f"restart after the kill: waited {start_at - exit_at:.3f} s (delay 0.4 s)")
    assert start_at - exit_at >= 0.4, "the first restart waited its delay"
    log = rt.read_log(lc.mcap)
    kinds = [(e.kind, e.source) for e in log.msgs(K.event)]
    assert kinds.count(("hung", "launcher/launcher")) == 2, kinds
    assert ("restarted", "launcher/launcher") in kinds


@pytest.mark.integration
def test_a_frozen_trajectory_is_hung_and_its_idle_controller_is_not(launch, rt, tmp_path) -> None:
    """SIGSTOP the trajectory: poses go on, references stop.  The trajectory is found hung,
    killed and restarted — twice (re-armed after its restart); the controller, which has no
    reference to answer, is idle: never declared hung, never restarted."""
    lc, cm, cmds = start_run(launch, rt, tmp_path, hung_after=2.0)
    try:
        freeze_until_restarted(lc, cmds, TRAJ, 1)
        freeze_until_restarted(lc, cmds, TRAJ, 2)
    finally:
        res = end_run(lc, cm)
    assert f"{LABEL} is hung" not in lc.child.text
    assert len(pids_of(lc.child.text, LABEL)) == 1, "the controller was never restarted"
    by_label = {c["label"]: c for c in res["children"]}
    assert by_label[TRAJ]["restarts"] == 2 and by_label[LABEL]["restarts"] == 0, by_label


@pytest.mark.integration
def test_restarts_back_off_until_the_burst_is_used_up(launch, rt, tmp_path) -> None:
    lc, cm, cmds = start_run(launch, rt, tmp_path, hung_after=0.0)
    try:
        for n in (1, 2, 3, 4):
            pid = pids_of(lc.child.text)[-1]
            os.kill(pid, signal.SIGKILL)
            if n <= 3:
                lc.child.wait_line(lambda x, n=n: f"restarting ({n}/3)" in x, 30)
                lc.child.wait_line(lambda x: f"started {LABEL} (pid" in x, 30)
                t = max(t for t, _ in cmds.snapshot())
                cmds.wait_for(lambda c: True, 60, after=t)  # answering again
        lc.child.wait_line(lambda x: "not restarted again (3 restarts in the last 120 s)" in x, 30)
    finally:
        res = end_run(lc, cm)
    [ctl] = [c for c in res["children"] if c["label"] == LABEL]
    waits = [b - a for a, b in ctl["restart_log"]]
    print(f"restart waits {[round(w, 3) for w in waits]} s (backoff 0.4, 0.8, 1.2)")
    # 0.4, doubled, then capped at 1.2
    assert len(waits) == 3 and waits[0] >= 0.4 and waits[1] >= 0.8 and waits[2] >= 1.2, waits
    assert ctl["failed"] and "not restarted again" in ctl["failed"], ctl
    assert any("not restarted again" in f for f in res["failures"]), res["failures"]
