"""``identify`` and ``replay --closed-loop`` on logs of a MuJoCo robot (issue 26): the plant
identified from a nominal MuJoCo log re-simulates the MuJoCo path within the figure
docs/physics.md states; ``--plant scenario`` re-runs the physics itself; with wheel odometry
the fit is on the measured pose and both distances (measured, ground truth) are reported; a
tipped-over robot is refused with the reason.  In-process runs (``zentrack simulate``: bit for
bit the lockstep run, tests/test_runtime_mujoco.py) written by the logger's writer, and one
launched lockstep run through the commands."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import pytest

from zentrack.analysis.align import to_result
from zentrack.analysis.identify import IdentifyError, identify
from zentrack.analysis.log import read_log
from zentrack.analysis.replay import closed_loop, open_loop, path_error
from zentrack.analysis.replay_report import report
from zentrack.analysis.simlog import sim_messages
from zentrack.config.scenario import load_scenario, scenario_to_dict
from zentrack.control.plant import PlantParams
from zentrack.deploy.experiments.simulate_cmd import simulate_scenario
from zentrack.deploy.tools.identify_cmd import main as identify_main
from zentrack.deploy.tools.replay_cmd import main as replay_main
from zentrack.messages.logfile import McapLog
from zentrack.messages.wire import encode

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"
SCENARIO = DEPLOY / "mujoco_circle.toml"

#: the stated bounds (docs/physics.md "identify and replay"): the identified plant's closed
#: loop against the MuJoCo path over the 25 s circle, RMS [m] (measured 0.0084 and 0.037)
BOUND = {"fixed": 0.01, "fl": 0.05}


def write_log(path: Path, overrides: tuple[str, ...] = ()) -> Path:
    """The MuJoCo circle run in process, written as the logger writes it."""
    sc = load_scenario(SCENARIO, list(overrides))
    meta = {"scenario": json.dumps({"scenario": scenario_to_dict(sc)})}
    log = McapLog(str(path), prefix=sc.prefix, metadata=meta)
    laws = {c.name: c.law for r in sc.robots for c in r.controllers}
    for res in simulate_scenario(sc):
        for ns, key, msg in sim_messages(res, sc.prefix, laws):
            assert log.write(ns, key, encode(msg))
    log.close()
    return path


@pytest.fixture(scope="module")
def nominal(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_log(tmp_path_factory.mktemp("mj") / "run.mcap")


@pytest.mark.parametrize("robot", sorted(BOUND))
def test_identified_plant_replays_the_mujoco_path_within_the_stated_rms(
    nominal: Path, robot: str
) -> None:
    log = read_log(nominal)
    ident = identify(log, robot)
    assert ident.plant().model == "dynamic"
    cl = closed_loop(log, robot, plant=ident.plant())
    logged = to_result(log, robot)
    assert float(cl.t[-1]) >= 24.9  # over the 25 s
    pe = path_error(cl, logged)
    assert pe["rms"] <= BOUND[robot], pe
    # better than the ideal kinematic plant's closed loop
    assert pe["rms"] < path_error(closed_loop(log, robot, plant=PlantParams()), logged)["rms"]
    assert not ident.drift_truth  # the pose is the truth: nothing else to compare


def test_replay_plant_scenario_reruns_the_physics(nominal: Path, capsys: Any) -> None:
    """``--plant scenario`` on a MuJoCo log is the MuJoCo robot again (not the analytic
    plant table the scenario leaves at its default), so it follows the logged path."""
    assert replay_main([str(nominal), "--robot", "fl", "--closed-loop", "--json", "--no-figures"]) == 0
    c = json.loads(capsys.readouterr().out)["closed_loop"]
    assert c["plant_source"] == "scenario (mujoco)"
    # from the first logged pose (settled again on its wheels): 4e-5 m measured
    assert c["path_error"]["rms"] < 1e-3, c
    assert "path_error_truth" not in c


def test_wheel_odometry_log_fits_the_measured_pose_and_reports_the_truth(
    tmp_path: Path, capsys: Any
) -> None:
    path = write_log(tmp_path / "run.mcap", ('defaults.backend_options.odometry="wheels"',))
    log = read_log(path)
    assert log.robots["fl"].truth is not None and log.robots["fl"].truth.msgs
    ident = identify(log, "fl")
    assert any("measured pose the controller saw" in n for n in ident.notes)
    # odometry drifts from the truth (soft contacts creep): the truth is further away
    assert ident.drift_truth["rms"] > ident.drift["rms"] > 0.0
    ol = open_loop(log, "fl")
    cl = closed_loop(log, "fl", plant=ident.plant())
    c = report(log, ol, cl, ident.plant(), "identified").data["closed_loop"]
    assert c["path_error_truth"]["rms"] > c["path_error"]["rms"]
    assert c["path_error"] == path_error(cl, to_result(log, "fl"))
    assert identify_main([str(path), "--robot", "fl", "--no-figures"]) == 0
    assert "against the logged ground truth" in capsys.readouterr().out
    assert replay_main(
        [str(path), "--robot", "fl", "--closed-loop", "--plant", "identified", "--no-figures"]
    ) == 0
    assert "from the logged ground truth (the truth key)" in capsys.readouterr().out


def test_a_robot_that_tipped_over_is_refused(nominal: Path, capsys: Any) -> None:
    """The printed MIT law on the MuJoCo P3-DX flips the chassis over its axle at t ≈ 3 s:
    it then drives backwards under forward commands — no plant to fit, and said so."""
    with pytest.raises(IdentifyError, match="static gain .* ≤ 0"):
        identify(read_log(nominal), "paper")
    with pytest.raises(SystemExit, match="^2$"):
        identify_main([str(nominal), "--robot", "paper"])
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tipped over" in err[0]


@pytest.mark.integration
def test_identify_and_replay_a_launched_mujoco_run(launch: Any, rt: Any, nominal: Path) -> None:
    """``zentrack identify`` / ``replay`` on the log of ``launch --lockstep``: the same fit as
    the in-process log's (bit for bit), and the stated bound through the command."""
    lc = launch(SCENARIO, "--lockstep")
    assert lc.child.wait(120) == 0, lc.child.text[-4000:]
    run = str(lc.mcap)

    def cmd(*args: str) -> dict[str, Any]:
        out = subprocess.run(
            rt.zentrack_argv(*args, "--json", "--no-figures"),
            capture_output=True,
            text=True,
            check=True,
        )
        return json.loads(out.stdout)

    got = cmd("identify", run, "--robot", "fl")
    want = identify(read_log(nominal), "fl").as_dict()
    for k in ("delay", "gain_v", "gain_w", "tau_v", "tau_w", "plant"):
        assert got[k] == want[k], k
    rep = cmd("replay", run, "--robot", "fl", "--closed-loop", "--plant", "identified")
    assert rep["closed_loop"]["path_error"]["rms"] <= BOUND["fl"]
