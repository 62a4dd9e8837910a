"""Replay and what-if from a log (analysis/replay.py, ``zentrack replay``): the log of a
launched lockstep run replays through each controller's law to the logged commands; a changed
parameter shows where it differs; controllers restarted or started before the log began."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest

from zentrack.analysis.identify import identify
from zentrack.analysis.log import read_log
from zentrack.analysis.replay import ReplayError, closed_loop, open_loop
from zentrack.analysis.replay_report import figure, report
from zentrack.analysis.simlog import sim_messages
from zentrack.config.scenario import load_scenario, scenario_to_dict
from zentrack.control.laws import Controller, PoseIn, RefIn
from zentrack.control.spec import law_params
from zentrack.deploy.experiments.simulate_cmd import simulate_scenario
from zentrack.deploy.tools.replay_cmd import main as replay_main
from zentrack.messages.logfile import McapLog
from zentrack.messages.wire import TOPIC_CMD, TOPIC_STATE, encode, parse_key

TOL = 1e-9

SCENARIO = """
name = "replay"
duration = 6.0
timing = "lockstep"
seed = 5

[[robots]]
name = "r1"
selected = "mit"
trajectory = { shape = "lemniscate" }
plant = { model = "dynamic", delay_ticks = 1, noise_xy = 0.005, dropout = 0.08 }
[[robots.controllers]]
name = "mit"
law = "mit"
[[robots.controllers]]
name = "fl"
law = "fl"
[[robots.switches]]
t = 3.0
controller = "fl"
"""


@pytest.mark.integration
def test_launched_lockstep_log_replays_each_controller_exactly(launch, rt, tmp_path) -> None:
    path = rt.write_scenario(tmp_path / "replay.toml", SCENARIO)
    lc = launch(path)
    rc = lc.child.wait(120)
    assert rc == 0, lc.child.text[-4000:]
    log = read_log(lc.mcap)
    poses = log.robots["r1"].pose
    assert poses is not None
    for c in ("mit", "fl"):
        s = open_loop(log, "r1", controller=c).summary()
        assert s["law"] == s["logged_law"] == c
        assert s["reproduced"], s
        assert s["max_dv"] <= TOL and s["max_dw"] <= TOL
        assert s["compared"] == len(log.robots["r1"].cmd[c].msgs)  # every logged command
        assert s["dropouts"] == s["ticks"] - len(poses.msgs) > 0  # drop-out ticks skipped
    # a changed parameter: the same first ticks (kx0 unchanged), then a difference, found
    changed = open_loop(log, "r1", "mit", {"gamma": 0.5}, controller="mit")
    s = changed.summary()
    assert not s["reproduced"] and s["max_dv"] + s["max_dw"] > 1e-6
    first = s["first_diff_tick"]
    assert first is not None and first > 0
    bad = (np.abs(changed.dv) > TOL) | (np.abs(changed.dw) > TOL)
    assert not bad[changed.ticks < first].any() and bad[changed.ticks == first].all()
    # the plant of the launched run, identified from its log (delay 1, the P3-DX dynamics)
    ident = identify(log, "r1")
    want = load_scenario(path).robot("r1").plant
    t1, t2, _, t4, _, t6 = want.thetas
    assert ident.delay_ticks == want.delay_ticks == 1
    for got, true in ((ident.v.tau, t1 / t4), (ident.w.tau, t2 / t6), (ident.w.gain, 1 / t6)):
        assert abs(got - true) <= 0.1 * true, (got, true)
    # the command: a field log as a regression test, and the report with a closed loop
    assert replay_main([str(lc.mcap), "--controller", "fl", "--check", "--no-figures"]) == 0
    argv = [str(lc.mcap), "--controller", "fl", "--param", "zeta=0.5", "--check", "--no-figures"]
    assert replay_main(argv) == 1
    out = tmp_path / "replay"
    argv = [str(lc.mcap), "--controller", "mit", "--closed-loop", "--out", str(out), "--json"]
    assert replay_main(argv) == 0
    data = json.loads((out / "replay.json").read_text())
    assert [r["run"] for r in data["rows"]] == ["logged", "open loop", "closed loop"]
    assert (out / "replay.md").read_text().startswith("# Replay of")
    assert (out / "replay.png").exists() and (out / "replay.svg").exists()  # by default


# ---------------------------------------------------------------------------------------------
# in-process logs: controllers restarted, or started before the log began
# ---------------------------------------------------------------------------------------------

DOC: dict[str, Any] = {
    "name": "restart",
    "duration": 6.0,
    "robots": [
        {
            "name": "r1",
            "trajectory": {"shape": "circle"},
            "controllers": [{"name": "mit", "law": "mit"}, {"name": "fl", "law": "fl"}],
        }
    ],
}


def write(path: Path, res: Any, sc: Any, keep: Any = None, edit: Any = None) -> Path:
    meta = {"scenario": json.dumps({"scenario": scenario_to_dict(sc)})}
    log = McapLog(str(path), prefix=sc.prefix, metadata=meta)
    laws = {c.name: c.law for r in sc.robots for c in r.controllers}
    for ns, key, msg in sim_messages(res, sc.prefix, laws):
        if keep is not None and not keep(key, msg):
            continue
        if edit is not None:
            msg = edit(key, msg)
        assert log.write(ns, key, encode(msg))
    log.close()
    return path


def _is_mit(key: str, prefix: str) -> bool:
    pk = parse_key(key, prefix)
    return pk.topic in (TOPIC_CMD, TOPIC_STATE) and pk.controller == "mit"


def test_controller_restarted_mid_run_starts_from_its_initial_state(tmp_path: Path) -> None:
    """A controller process restarted at tick 30 (its Twist seq counts from 0 again) answers
    from the law's initial state: the replay restarts it there and reproduces every command."""
    sc = load_scenario(DOC)
    res = simulate_scenario(sc)[0]
    robot = sc.robots[0]
    spec = robot.controllers[0]
    fresh = Controller.create("mit", law_params(robot, spec, sc.T))
    k0 = 30
    for k in range(k0, len(res.t)):  # what the new process commands from tick 30 on
        pose = PoseIn(*(float(res.pose[f][k]) for f in ("x", "y", "theta", "v", "w")))
        ref = RefIn(*(float(res.ref[f][k]) for f in RefIn._fields))
        out = fresh.step(pose, ref)
        for f in ("v", "w", "ex", "ey", "kx", "ky"):
            res.cmd["mit"][f][k] = getattr(out, f)
        for f, val in out.extra.items():
            res.extra["mit"][f][k] = val
    path = write(
        tmp_path / "restart.mcap",
        res,
        sc,
        edit=lambda key, m: (
            msgspec.structs.replace(m, seq=m.seq - k0)
            if _is_mit(key, sc.prefix) and m.pose_seq >= k0
            else m
        ),
    )
    log = read_log(path)
    ol = open_loop(log, controller="mit")
    s = ol.summary()
    assert s["reproduced"] and s["max_dv"] <= TOL, s
    assert [(x["tick"], x["from"]) for x in s["starts"]] == [
        (0, "initial state"),
        (k0, "initial state"),
    ]
    # without the restart (one controller throughout: the in-process run) it would differ
    cont = simulate_scenario(sc)[0].cmd["mit"]["v"][k0:]
    assert np.max(np.abs(cont - ol.replay["v"][k0:])) > 1e-6


def test_controller_whose_start_the_log_misses_is_seeded_from_its_logged_state(
    tmp_path: Path,
) -> None:
    """The log holds the mit controller only from tick 20 (seq 20: it started before): the
    replay seeds the law's state from the logged ControllerState and reproduces it; a fresh
    start there would not."""
    sc = load_scenario(DOC)
    res = simulate_scenario(sc)[0]
    path = write(
        tmp_path / "late.mcap",
        res,
        sc,
        keep=lambda key, m: not (_is_mit(key, sc.prefix) and m.pose_seq < 20),
    )
    log = read_log(path)
    ol = open_loop(log, controller="mit")
    s = ol.summary()
    assert s["reproduced"] and s["max_dv"] <= TOL and s["max_dw"] <= TOL, s
    assert s["starts"] == [{"tick": 20, "t": 2.0, "from": "logged state", "twist_seq": 20}]
    assert s["compared"] == len(res.t) - 20
    fresh = open_loop(log, controller="mit", seed=False).summary()
    assert fresh["starts"][0]["from"] == "initial state" and not fresh["reproduced"]


def test_closed_loop_with_the_scenario_plant_is_the_logged_run(tmp_path: Path) -> None:
    sc = load_scenario(DOC)
    res = simulate_scenario(sc)[0]
    log = read_log(write(tmp_path / "run.mcap", res, sc))
    cl = closed_loop(log, controller="mit")
    rep = report(log, open_loop(log, controller="mit"), cl, sc.robots[0].plant)
    assert rep.data["closed_loop"]["path_error"]["max"] < 1e-9
    assert figure(rep, tmp_path / "replay.png").stat().st_size > 0
    rows = {r["run"]: r for r in rep.data["rows"]}
    assert math.isclose(rows["closed loop"]["iae"], rows["logged"]["iae"], rel_tol=1e-9)
    # with fl alone (the log selected mit throughout) the re-simulated run is another run
    other = closed_loop(log, law="fl", controller="fl")
    assert np.max(np.abs(other.pose["x"] - cl.pose["x"])) > 1e-3


def test_replay_writes_its_report_and_figure_under_runs_by_default(
    tmp_path: Path, monkeypatch: Any, capsys: Any
) -> None:
    sc = load_scenario(DOC)
    path = write(tmp_path / "run.mcap", simulate_scenario(sc)[0], sc)
    monkeypatch.chdir(tmp_path)
    assert replay_main([str(path), "--controller", "mit"]) == 0
    (folder,) = (tmp_path / "runs").glob("replay-*")
    for name in ("replay.md", "replay.json", "replay.png", "replay.svg"):
        assert (folder / name).is_file(), name
    assert f"written: {Path('runs') / folder.name / 'replay.md'}" in capsys.readouterr().out


def test_bad_input_is_a_clear_error(tmp_path: Path, capsys: Any) -> None:
    sc = load_scenario(DOC)
    path = write(tmp_path / "run.mcap", simulate_scenario(sc)[0], sc)
    log = read_log(path)
    with pytest.raises(ReplayError, match="no robot 'r9' in the log"):
        open_loop(log, "r9")
    with pytest.raises(ReplayError, match="no commands of controller 'pid'"):
        open_loop(log, controller="pid")
    with pytest.raises(ReplayError, match="unknown control law"):
        open_loop(log, law="nope", controller="mit")
    with pytest.raises(SystemExit, match="^2$"):
        replay_main([str(path), "--robot", "r9"])
    assert "no robot 'r9'" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="^2$"):
        replay_main([str(path), "--controller", "mit", "--param", "bogus=1"])
    assert "bogus" in capsys.readouterr().err
