"""Runtime with a MuJoCo robot: the launched lockstep run equals ``zentrack simulate`` bit for
bit (and itself, run after run); wheel odometry and the ground truth are both logged and
``zentrack analyze`` reports their difference; realtime tracks like lockstep, with the deadman
and the limits acting as on ``sim``.  Real processes on loopback Zenoh, the log read back."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import time

import numpy as np
import pytest

from zentrack.components.common import parse_summaries
from zentrack.config.scenario import load_scenario
from zentrack.deploy.experiments.simulate_cmd import simulate_one
from zentrack.messages.wire import ControllerState, Event, Keys, Pose

pytestmark = pytest.mark.integration

POSE_FIELDS = ("x", "y", "theta", "v", "w")


def finished(lc, timeout: float = 120.0) -> None:
    rc = lc.child.wait(timeout)
    assert rc == 0, lc.child.text[-6000:]


def test_mujoco_lockstep_equals_simulate_bit_for_bit_twice(launch, rt) -> None:
    scenario = rt.DEPLOY / "mujoco_circle.toml"
    flags = ["--set", "duration=10"]
    sc = load_scenario(scenario, ["duration=10"])
    runs = []
    for i in range(2):
        lc = launch(scenario, "--lockstep", *flags, name=f"mj{i}")
        finished(lc)
        log = rt.read_log(lc.mcap)
        runs.append({r.name: rt.check_robot(log, sc, r.name, tol=0.0) for r in sc.robots})
        sims = [s for s in parse_summaries(lc.child.text) if s["component"] == "sim"]
        assert len(sims) == 3 and all(s["completed"] and s["timeouts"] == 0 for s in sims)
        for s in sims:  # the plant's counters, as in process
            plant = simulate_one(sc, sc.robot(s["robot"])).plant
            assert {k: s.get(k) for k in plant} == plant
        assert not log.msgs("zentrack/fixed/truth"), "the pose is the truth: no truth key"
        assert not lc.leftovers()
    for name in runs[0]:
        for f in POSE_FIELDS:
            assert np.array_equal(runs[0][name][f], runs[1][name][f]), "runs differ"


def test_mujoco_wheel_odometry_on_ice_with_a_torque_limit(launch, rt, tmp_path) -> None:
    """The pose is wheel odometry, the truth goes on its own key; on the ice patch they part;
    the torque limit's ticks are counted (summary) and logged (Events); analyze says both."""
    scenario = rt.DEPLOY / "mujoco_circle.toml"
    overrides = [
        "duration=10",
        'defaults.backend_options.odometry="wheels"',
        "defaults.backend_options.friction=[{x=[-3,0],y=[-3,0],mu=0.05}]",
        "defaults.backend_options.torque_limit=0.3",
    ]
    sc = load_scenario(scenario, overrides)
    lc = launch(scenario, "--lockstep", *[a for o in overrides for a in ("--set", o)])
    finished(lc)
    log = rt.read_log(lc.mcap)
    sims = {s["robot"]: s for s in parse_summaries(lc.child.text) if s["component"] == "sim"}
    limited = 0
    for r in sc.robots:
        rt.check_robot(log, sc, r.name, tol=0.0)
        res = simulate_one(sc, r)
        truth = log.msgs(f"zentrack/{r.name}/truth")
        assert all(isinstance(t, Pose) for t in truth)
        assert [t.seq for t in truth] == list(range(len(res.t)))
        for f in POSE_FIELDS:
            assert np.array_equal([getattr(t, f) for t in truth], res.truth[f])
        n = res.plant["torque_limited_ticks"]
        assert sims[r.name]["torque_limited_ticks"] == n
        kinds = [e.kind for e in log.msgs(f"zentrack/{r.name}/event")]
        assert ("torque_limit" in kinds) == (n > 0)
        limited += n
    assert limited > 0, "the torque limit acted (the paper law's hard turns)"
    out = subprocess.run(
        rt.zentrack_argv("analyze", str(lc.mcap), "--json", "--no-figures"),
        capture_output=True, text=True, timeout=120, check=True,
    )
    rows = {row["robot"]: row for row in json.loads(out.stdout)}
    fixed = rows["fixed"]
    print({k: fixed[k] for k in ("iae", "iae_truth", "odom_err_max", "odom_err_final")})
    assert fixed["odom_err_max"] > 0.3 and math.isfinite(fixed["iae_truth"])
    assert fixed["iae_truth"] != fixed["iae"]
    text = subprocess.run(
        rt.zentrack_argv("analyze", str(lc.mcap), "--no-figures"),
        capture_output=True, text=True, timeout=120, check=True,
    ).stdout
    assert "odometry (the published pose) against ground truth" in text


REALTIME = """
name = "mj_realtime"
duration = 10.0
timing = "realtime"

[[robots]]
name = "r1"
backend = "mujoco"
selected = "fixed"
trajectory = {{ shape = "circle" }}
[[robots.controllers]]
name = "fixed"
law = "fixed"
{restart}
"""


def iae(ex, ey, T, upto):
    e = np.hypot(np.asarray(ex[:upto]), np.asarray(ey[:upto]))
    return float(np.trapezoid(e, dx=T))


def test_mujoco_realtime_tracks_like_lockstep_deadman_and_limits(launch, rt, tmp_path) -> None:
    """Realtime on the ticker's clock: IAE over the first 8 s within 10 % of the lockstep
    run's; the ω limit clips as in lockstep; killing the controller at 8 s brings the deadman
    (the base stops: zero command, the wheels brake)."""
    path = rt.write_scenario(tmp_path / "mj_rt.toml", REALTIME.format(restart=""))
    sc = load_scenario(path)
    ls = load_scenario(path, ["timing=lockstep"])
    ref = simulate_one(ls, ls.robot("r1"))
    lc = launch(path)
    keys = Keys("r1")
    with rt.client_session(lc.endpoint) as s:
        poses = rt.Recorder(s, keys.pose, Pose)
        events = rt.Recorder(s, keys.event, Event)
        poses.wait_for(lambda p: p.stamp >= 8.0, 60)
        pid = int(re.findall(r"started r1/fixed \(pid (\d+)\)", lc.child.text)[-1])
        t_kill = time.monotonic()
        os.kill(pid, signal.SIGKILL)
        events.wait_for(lambda e: e.kind == "deadman", 10, after=t_kill)
        _, still = poses.wait_for(
            lambda p: abs(p.v) < 0.01 and abs(p.w) < 0.01, 5, after=t_kill
        )
    lc.child.wait(60)
    log = rt.read_log(lc.mcap)
    states = [m for m in log.msgs("zentrack/r1/state/fixed") if isinstance(m, ControllerState)]
    upto = 80
    got = iae([m.ex for m in states], [m.ey for m in states], sc.T, upto)
    want = iae(ref.cmd["fixed"]["ex"], ref.cmd["fixed"]["ey"], sc.T, upto)
    print(f"IAE over 8 s: realtime {got:.3f}, lockstep {want:.3f}; stopped at t = {still.stamp:.1f}")
    assert abs(got - want) <= 0.10 * want
    applied = log.msgs("zentrack/r1/applied")
    assert sum(a.sat_w for a in applied[:upto]) == pytest.approx(int(ref.applied["sat_w"][:upto].sum()), abs=3)
    assert any(a.controller == "deadman" for a in applied)
    assert 8.0 <= still.stamp <= 9.0, "the base stopped within a second of the kill"
    assert not lc.leftovers()


