"""Runtime, lockstep: launched runs equal the in-process simulation, run after run.

Real processes (router, logger, trajectory, controllers, sims) on loopback Zenoh; the log is
read back from MCAP and compared with ``control.simulate`` for the same scenario.
"""

from __future__ import annotations

import collections
import itertools
import json
import signal

import numpy as np
import pytest

from zentrack.components.common import parse_summaries
from zentrack.config.scenario import load_scenario
from zentrack.control.simulate import n_ticks
from zentrack.deploy.experiments.simulate_cmd import simulate_one
from zentrack.messages.wire import Applied, Event, Pose

pytestmark = pytest.mark.integration

POSE_FIELDS = ("x", "y", "theta", "v", "w")


def finished(lc, timeout: float = 120.0) -> None:
    rc = lc.child.wait(timeout)
    assert rc == 0, lc.child.text[-6000:]


def test_launched_circle_equals_simulate_on_both_link_kinds(launch, rt) -> None:
    """Twice, with peer links (lockstep's default) and through the router: each run equals
    ``zentrack simulate``, and the two are the same bit for bit."""
    scenario = rt.DEPLOY / "paper_circle.toml"
    sc = load_scenario(scenario)
    assert sc.timing == "lockstep"
    runs = []
    for i, links in enumerate(("peer", "router")):
        lc = launch(scenario, "--links", links, name=f"circle{i}")
        finished(lc)
        for f in ("scenario.toml", "scenario.json", "metadata.json", "launch.log"):
            assert (lc.out / f).is_file(), f
        text = (lc.out / "launch.log").read_text()
        assert "[fixed/sim]" in text and "[logger]" in text, "prefixed child output"
        log = rt.read_log(lc.mcap)
        runs.append({r.name: rt.check_robot(log, sc, r.name) for r in sc.robots})
        sims = [s for s in parse_summaries(lc.child.text) if s["component"] == "sim"]
        assert len(sims) == 3 and all(s["completed"] and s["timeouts"] == 0 for s in sims)
        for r in sc.robots:
            kinds = [e.kind for e in log.msgs(f"zentrack/{r.name}/event")]
            assert "done" in kinds
        assert not lc.leftovers()
    for name in runs[0]:
        for f in POSE_FIELDS:
            assert np.array_equal(runs[0][name][f], runs[1][name][f]), "runs differ"


@pytest.mark.parametrize("links", ["peer", "router"])
@pytest.mark.parametrize("name", ["paper_lemniscate", "paper_lissajous"])
def test_the_other_paper_scenarios_equal_simulate(launch, rt, name, links) -> None:
    """Every paper scenario through processes, on either link kind, equals ``zentrack
    simulate`` (the circle: above), the printed law's blow-up on the Lissajous path included."""
    scenario = rt.DEPLOY / f"{name}.toml"
    sc = load_scenario(scenario)
    lc = launch(scenario, "--links", links, name=f"{name}-{links}")
    finished(lc)
    log = rt.read_log(lc.mcap)
    for r in sc.robots:
        rt.check_robot(log, sc, r.name)


@pytest.mark.parametrize("accel", [False, True], ids=["no_accel", "accel"])
def test_plant_realism_and_pose_dropouts_equal_simulate(launch, rt, accel) -> None:
    """Dynamic model, slip, delay, odometry noise and pose drop-outs (nothing published, the
    last command held): still equal to the in-process run — and so with the acceleration
    limits (a Pioneer's defaults: ``safety.accel = {}``), their flags and counts included."""
    overrides = [
        "duration=10",
        "defaults.plant.model=dynamic",
        "defaults.plant.slip=0.1",
        "defaults.plant.delay_ticks=2",
        "defaults.plant.noise_xy=0.01",
        "defaults.plant.dropout=0.1",
        "seed=7",
    ]
    if accel:
        overrides.append("defaults.safety.accel={}")
    scenario = rt.DEPLOY / "paper_circle.toml"
    sc = load_scenario(scenario, overrides)
    lc = launch(scenario, *[a for o in overrides for a in ("--set", o)])
    finished(lc)
    log = rt.read_log(lc.mcap)
    sims = {s["robot"]: s for s in parse_summaries(lc.child.text) if s["component"] == "sim"}
    for r in sc.robots:
        rt.check_robot(log, sc, r.name)
        assert len(log.msgs(f"zentrack/{r.name}/pose")) < n_ticks(sc.duration, sc.T)
        assert (r.safety.accel is not None) == accel
        if accel:
            res = simulate_one(sc, r)
            assert res.applied["sat_dv"].any() or res.applied["sat_dw"].any(), "limits acted"
            got = (sims[r.name]["sat_dv"], sims[r.name]["sat_dw"])
            assert got == (res.supervisor.sat_dv, res.supervisor.sat_dw)
        else:
            assert "sat_dv" not in sims[r.name]


THREE_BY_THREE = """
name = "three_by_three"
duration = 10.0
timing = "lockstep"

[defaults]
selected = "fixed"
[[defaults.controllers]]
name = "fixed"
law = "fixed"
params = {{ kx = 1.0, ky = 1.0 }}
[[defaults.controllers]]
name = "mit"
law = "mit"
[[defaults.controllers]]
name = "fl"
law = "fl"

[[robots]]
name = "r1"
trajectory = {{ shape = "circle" }}
{sw1}
[[robots]]
name = "r2"
trajectory = {{ shape = "lemniscate" }}
start = {{ offset_x = -1.0, offset_y = 0.5 }}
{sw2}
[[robots]]
name = "r3"
trajectory = {{ shape = "lissajous", cx = 3.0 }}
{sw3}
"""


def switch_table(times: list[float], order: list[str]) -> str:
    cyc = itertools.cycle(order)
    return "".join(f'[[robots.switches]]\nt = {t:.1f}\ncontroller = "{next(cyc)}"\n' for t in times)


@pytest.mark.parametrize("per_process", [1, 3])
def test_three_robots_three_controllers_hot_swap(launch, rt, tmp_path, per_process) -> None:
    """3 robots × 3 controllers at once, 20 switches each: per robot, equal to the in-process
    run (so no cross-talk), every tick exactly one Applied from the controller selected.  With
    ``robots_per_process = 3`` the same run on one sim, one trajectory and one process per
    controller name, each serving the three robots (their keys, tokens and summaries apart)."""
    times = [round(0.4 * i, 1) for i in range(1, 21)]  # 0.4 … 8.0 s
    text = THREE_BY_THREE.format(
        sw1=switch_table(times, ["mit", "fl", "fixed"]),
        sw2=switch_table(times, ["fl", "mit", "fixed"]),
        sw3=switch_table([t + 0.1 for t in times], ["mit", "fixed"]),
    )
    path = rt.write_scenario(tmp_path / "three_by_three.toml", text)
    sc = load_scenario(path)
    lc = launch(path, "--set", f"robots_per_process={per_process}")
    finished(lc)
    result = json.loads((lc.out / "result.json").read_text())
    kinds = collections.Counter(c["kind"] for c in result["children"])
    expected = (
        {"sim": 3, "trajectory": 3, "controller": 9}
        if per_process == 1
        else {
            "sim": 1,
            "trajectory": 1,
            "controller": 3,
        }
    )
    assert {k: kinds[k] for k in expected} == expected, kinds
    assert sorted(result["robots_done"]) == ["r1", "r2", "r3"]
    if per_process == 3:  # a group's log lines name it as its label does, not by every robot
        lines = (lc.out / "launch.log").read_text().splitlines()
        assert any("r1+2/sim: " in ln for ln in lines), lines[:20]
        assert not any("r1,r2" in ln for ln in lines)
    summaries = parse_summaries(lc.child.text)
    sims = [s for s in summaries if s["component"] == "sim"]
    assert sorted(s["robot"] for s in sims) == ["r1", "r2", "r3"]
    assert all(s["completed"] and s["timeouts"] == 0 and s["switches"] == 20 for s in sims)
    ctrls = [(s["robot"], s["name"]) for s in summaries if s["component"] == "controller"]
    assert sorted(ctrls) == sorted(
        (r, c) for r in ("r1", "r2", "r3") for c in ("fixed", "mit", "fl")
    )
    log = rt.read_log(lc.mcap)
    for r in sc.robots:
        rt.check_robot(log, sc, r.name)
        applied = log.msgs(f"zentrack/{r.name}/applied")
        assert all(a.controller == a.selected for a in applied)
        events = log.msgs(f"zentrack/{r.name}/event")
        switches = [e for e in events if isinstance(e, Event) and e.kind == "switch"]
        assert len(switches) == 20, [e.detail for e in switches]
        assert [round(e.stamp, 6) for e in switches] == [round(s.t, 6) for s in r.switches]
        # nothing of another robot's components on this robot's keys
        assert {e.source for e in events} <= {
            f"sim/{r.name}",
            f"trajectory/{r.name}",
            "controller/fixed",
            "controller/mit",
            "controller/fl",
        }
        for c in ("fixed", "mit", "fl"):
            cmds = log.msgs(f"zentrack/{r.name}/cmd/{c}")
            assert [m.pose_seq for m in cmds] == list(range(len(applied)))
            assert all(m.controller == c for m in cmds)
    topics = {t.split("/")[1] for t in log.topics}
    assert topics == {"r1", "r2", "r3"}


def test_router_prints_ready_and_stops_on_sigterm(procs, rt) -> None:
    ep = f"tcp/127.0.0.1:{rt.free_port()}"
    r = procs.start(rt.zentrack_argv("router", "--listen", ep))
    line = r.wait_line(lambda s: s.startswith("ZENTRACK_READY"), 20)
    assert ep in line
    # a client can connect through it
    with rt.client_session(ep) as s:
        assert s.info.routers_zid()
    r.proc.send_signal(signal.SIGTERM)
    assert r.wait(10) == 0
    assert [s["component"] for s in parse_summaries(r.text)] == ["router"]


def test_components_by_hand_from_flags(procs, rt) -> None:
    """Each component is its own ``zentrack <component>``: started by hand from flags only (no
    scenario file), they run a lockstep robot equal to the in-process run of the same setup."""
    from zentrack.messages.wire import Keys, run_alive

    ep = f"tcp/127.0.0.1:{rt.free_port()}"
    router = procs.start(rt.zentrack_argv("router", "--listen", ep))
    router.wait_line(lambda s: s.startswith("ZENTRACK_READY"), 20)
    common = ["--robot", "rb", "--connect", ep]
    keys = Keys("rb")
    traj = procs.start(
        rt.zentrack_argv("trajectory", *common, "--shape", "lemniscate", "--period", "20")
    )
    ctrl = procs.start(
        rt.zentrack_argv(
            "controller",
            *common,
            "--law",
            "fixed",
            "--controller-name",
            "k2",
            "--param",
            "kx=2.0",
            "--param",
            "ky=2.0",
        )
    )
    sim = procs.start(
        rt.zentrack_argv(
            "sim",
            *common,
            "--timing",
            "lockstep",
            "--selected",
            "k2",
            "--set",
            "duration=3",
            "--set",
            "robots.0.trajectory.shape=lemniscate",
            "--set",
            "robots.0.trajectory.period=20",
            "--wait-for",
            keys.alive("trajectory", "rb"),
            "--wait-for",
            keys.alive_controller("k2"),
            "--wait-for",
            run_alive("zentrack", "observer", "test"),
        )
    )
    with rt.client_session(ep) as s:
        poses = rt.Recorder(s, keys.pose, Pose)
        applied = rt.Recorder(s, keys.applied, Applied)
        events = rt.Recorder(s, keys.event, Event)
        token = s.liveliness().declare_token(run_alive("zentrack", "observer", "test"))
        events.wait_for(lambda e: e.kind == "done" and e.source == "sim/rb", 60)
        assert sim.wait(20) == 0, sim.text
        token.undeclare()
        got = [p for _, p in poses.snapshot()]
        srcs = [a.controller for _, a in applied.snapshot()]
    for c in (traj, ctrl):
        c.proc.send_signal(signal.SIGINT)
        assert c.wait(10) == 0, c.text
    sc = load_scenario(
        {
            "name": "by_hand",
            "duration": 3.0,
            "robots": [
                {
                    "name": "rb",
                    "selected": "k2",
                    "trajectory": {"shape": "lemniscate", "period": 20.0},
                    "controllers": [
                        {"name": "k2", "law": "fixed", "params": {"kx": 2.0, "ky": 2.0}}
                    ],
                }
            ],
        }
    )
    res = simulate_one(sc, sc.robot("rb"))
    assert [p.seq for p in got] == list(range(len(res.t)))
    for f in POSE_FIELDS:
        assert np.max(np.abs(np.array([getattr(p, f) for p in got]) - res.pose[f])) <= 1e-9
    assert srcs == ["k2"] * len(res.t)
    for c in (traj, ctrl, sim):
        (summary,) = parse_summaries(c.text)
        assert summary["rejected"] == {}
