"""Plant identification from a log (analysis/identify.py, ``zentrack identify``): logs of
in-process runs (the messages the processes publish, written by the logger's writer) of plants
whose delay, gains and time constants are known."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from zentrack.analysis.align import to_result
from zentrack.analysis.identify import IdentifyError, identify
from zentrack.analysis.log import read_log
from zentrack.analysis.replay import ReplayError, closed_loop, load_plant_table, path_error
from zentrack.analysis.simlog import sim_messages
from zentrack.control.plant import PlantParams
from zentrack.deploy.identify_cmd import main as identify_main
from zentrack.deploy.identify_cmd import toml_text
from zentrack.deploy.scenario import load_scenario, scenario_to_dict
from zentrack.deploy.simulate_cmd import simulate_scenario
from zentrack.messages.logfile import McapLog
from zentrack.messages.wire import TOPIC_APPLIED, encode, parse_key

PLANT = {"model": "dynamic", "delay_ticks": 2, "gain_v": 0.8, "gain_w": 1.15}
NOISE = {"noise_xy": 0.01, "noise_theta": 0.01, "dropout": 0.05}


def scenario(plant: dict[str, Any], duration: float = 12.0) -> dict[str, Any]:
    return {
        "name": "ident",
        "duration": duration,
        "seed": 3,
        "robots": [
            {
                "name": "r1",
                "trajectory": {"shape": "lemniscate"},
                "controllers": [{"name": "mit", "law": "mit"}],
                "plant": plant,
            }
        ],
    }


def write_log(
    path: Path,
    doc: dict[str, Any],
    velocity_noise: float = 0.0,
    drop_topic: str | None = None,
) -> Path:
    """An in-process run written as the logger writes it (the launcher's metadata layout);
    ``velocity_noise``: Gaussian noise added to the logged Pose v, w (the sim's odometry twist
    is exact; a real robot's is not); ``drop_topic``: a topic left out of the log."""
    sc = load_scenario(doc)
    meta = {"scenario": json.dumps({"scenario": scenario_to_dict(sc)})}
    log = McapLog(str(path), prefix=sc.prefix, metadata=meta)
    laws = {c.name: c.law for r in sc.robots for c in r.controllers}
    rng = np.random.default_rng(11)
    for res in simulate_scenario(sc):
        if velocity_noise:
            for f in ("v", "w"):
                res.pose[f] = res.pose[f] + velocity_noise * rng.standard_normal(len(res.t))
        for ns, key, msg in sim_messages(res, sc.prefix, laws):
            if drop_topic and parse_key(key, sc.prefix).topic == drop_topic:
                continue
            assert log.write(ns, key, encode(msg))
    log.close()
    return path


def truth(plant: PlantParams) -> dict[str, float]:
    """The static gains and time constants the plant's parameters say (docs/plant.md):
    τ_v = θ1/θ4, τ_ω = θ2/θ6, K_v = gain_v/θ4, K_ω = gain_w/θ6."""
    t1, t2, _, t4, _, t6 = plant.thetas
    return {
        "gain_v": plant.gain_v / t4,
        "gain_w": plant.gain_w / t6,
        "tau_v": t1 / t4,
        "tau_w": t2 / t6,
    }


@pytest.mark.parametrize("noisy", [False, True], ids=["clean", "noisy"])
def test_dynamic_plant_delay_gains_and_time_constants_recovered(
    tmp_path: Path, noisy: bool
) -> None:
    plant = {**PLANT, **(NOISE if noisy else {})}
    doc = scenario(plant)
    path = write_log(tmp_path / "run.mcap", doc, velocity_noise=0.03 if noisy else 0.0)
    ident = identify(read_log(path))
    want = truth(load_scenario(doc).robots[0].plant)
    assert ident.delay_ticks == PLANT["delay_ticks"]
    got = ident.as_dict()
    for k, v in want.items():
        assert abs(got[k] - v) <= 0.10 * abs(v), (k, got[k], v)
    # the actuator gains themselves: within 10 % too (θ4, θ6 are near 1 for the P3-DX)
    assert abs(ident.v.gain - PLANT["gain_v"]) <= 0.1 * PLANT["gain_v"]
    assert abs(ident.w.gain - PLANT["gain_w"]) <= 0.1 * PLANT["gain_w"]
    if noisy:
        # the noise is in the residual, not in the fit
        assert ident.v.sim_residual > 0.02 and ident.w.sim_residual > 0.02
    # the identified plant re-simulates the log's commands far closer than the nominal one
    assert ident.drift["rms"] < 0.2 * ident.drift_nominal["rms"]
    # the table: a scenario's [robots.plant] and a plant table for replay, the same plant
    table = tomllib.loads(toml_text(ident, path.name))
    sc = load_scenario({**doc, "robots": [{**doc["robots"][0], "plant": table}]})
    assert sc.robots[0].plant == ident.plant() == load_plant_table(table)
    assert sc.robots[0].plant.model == "dynamic"


def test_kinematic_plant_has_no_lag(tmp_path: Path) -> None:
    plant = {"model": "kinematic", "delay_ticks": 1, "gain_v": 0.8, "gain_w": 1.15}
    path = write_log(tmp_path / "run.mcap", scenario(plant, duration=8.0))
    ident = identify(read_log(path))
    assert ident.delay_ticks == 1
    assert ident.v.tau == 0.0 and ident.w.tau == 0.0
    assert abs(ident.v.gain - 0.8) < 1e-6 and abs(ident.w.gain - 1.15) < 1e-6
    assert ident.plant() == PlantParams(
        model="kinematic", gain_v=ident.v.gain, gain_w=ident.w.gain, delay_ticks=1
    )
    assert ident.drift["rms"] < 1e-9


def test_closed_loop_with_identified_plant_beats_nominal(tmp_path: Path) -> None:
    """Re-simulated with the identified plant, the run follows the logged path closer than with
    the nominal (ideal kinematic) plant; with the true plant (the scenario's) and no noise it
    is the logged run."""
    path = write_log(tmp_path / "run.mcap", scenario(PLANT, duration=10.0))
    log = read_log(path)
    logged = to_result(log, "r1")
    ident = identify(log)
    err = {
        name: path_error(closed_loop(log, plant=p), logged)["rms"]
        for name, p in (("identified", ident.plant()), ("nominal", PlantParams()), ("true", None))
    }
    assert err["true"] < 1e-9, err
    assert err["identified"] < 0.25 * err["nominal"], err


def test_identify_command_writes_a_plant_table(tmp_path: Path, capsys: Any) -> None:
    path = write_log(tmp_path / "run.mcap", scenario(PLANT, duration=8.0))
    out = tmp_path / "plant.toml"
    assert identify_main([str(path), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "delay 2 ticks" in text and "pose drift" in text
    doc = tomllib.loads(out.read_text())
    assert doc["delay_ticks"] == 2 and doc["model"] == "dynamic"
    assert out.read_text().startswith("# plant of robot r1")


def test_bad_input_gives_a_clear_error(tmp_path: Path, capsys: Any) -> None:
    no_applied = write_log(tmp_path / "a.mcap", scenario(PLANT, 3.0), drop_topic=TOPIC_APPLIED)
    with pytest.raises(IdentifyError, match="no Applied messages"):
        identify(read_log(no_applied))
    good = write_log(tmp_path / "b.mcap", scenario(PLANT, 3.0))
    with pytest.raises(ReplayError, match="no robot 'r9' in the log"):
        identify(read_log(good), "r9")
    assert identify_main([str(no_applied)]) == 2
    assert "no Applied messages" in capsys.readouterr().err
    assert identify_main([str(tmp_path / "missing.mcap")]) == 2
    assert not math.isnan(identify(read_log(good)).v.gain)
