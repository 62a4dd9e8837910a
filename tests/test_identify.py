"""Plant identification from a log (analysis/identify.py, ``zentrack identify``): logs of
in-process runs (the messages the processes publish, written by the logger's writer) of plants
whose delay, gains and time constants are known."""

from __future__ import annotations

import json
import math
import os
import subprocess
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from zentrack.analysis.align import to_result
from zentrack.analysis.identify import IdentifyError, identify
from zentrack.analysis.log import read_log
from zentrack.analysis.replay import ReplayError, closed_loop, load_plant_table, path_error
from zentrack.analysis.simlog import sim_messages
from zentrack.config.scenario import load_scenario, scenario_to_dict
from zentrack.control.plant import PlantParams
from zentrack.deploy.experiments.simulate_cmd import simulate_scenario
from zentrack.deploy.tools.identify_cmd import main as identify_main
from zentrack.deploy.tools.identify_cmd import toml_text
from zentrack.messages.logfile import McapLog
from zentrack.messages.wire import TOPIC_APPLIED, Applied, Event, Keys, Pose, encode, parse_key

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
    # beside the table, its fit: v and ω of the identified plant against the log's, residuals
    assert (tmp_path / "plant_fit.png").read_bytes()[:4] == b"\x89PNG"
    root = ET.parse(tmp_path / "plant_fit.svg").getroot()
    svg = ["".join(e.itertext()) for e in root.iter() if e.tag.endswith("text")]
    for want in ("measured (log)", "identified model", "residual ω [rad/s]", "v [m/s]"):
        assert want in svg, (want, svg)
    assert f"written: {out}, {tmp_path / 'plant_fit.png'}, {tmp_path / 'plant_fit.svg'}" in text


def test_identify_command_writes_its_fit_under_runs_by_default(
    tmp_path: Path, monkeypatch: Any, capsys: Any
) -> None:
    path = write_log(tmp_path / "run.mcap", scenario(PLANT, duration=8.0))
    monkeypatch.chdir(tmp_path)
    assert identify_main([str(path)]) == 0
    (folder,) = (tmp_path / "runs").glob("identify-*")
    assert tomllib.loads((folder / "plant.toml").read_text())["delay_ticks"] == 2
    assert (folder / "plant_fit.png").read_bytes()[:4] == b"\x89PNG"
    assert (folder / "plant_fit.svg").is_file()
    assert f"written: {Path('runs') / folder.name / 'plant.toml'}" in capsys.readouterr().out
    # a second run never writes over the first's folder
    assert identify_main([str(path)]) == 0
    assert len(list((tmp_path / "runs").glob("identify-*/plant_fit.png"))) == 2


def test_bad_input_gives_a_clear_error(tmp_path: Path, capsys: Any) -> None:
    no_applied = write_log(tmp_path / "a.mcap", scenario(PLANT, 3.0), drop_topic=TOPIC_APPLIED)
    with pytest.raises(IdentifyError, match="no Applied messages"):
        identify(read_log(no_applied))
    good = write_log(tmp_path / "b.mcap", scenario(PLANT, 3.0))
    with pytest.raises(ReplayError, match="no robot 'r9' in the log"):
        identify(read_log(good), "r9")
    with pytest.raises(SystemExit, match="^2$"):
        identify_main([str(no_applied)])
    assert "no Applied messages" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="^2$"):
        identify_main([str(tmp_path / "missing.mcap")])
    assert not math.isnan(identify(read_log(good)).v.gain)


# ---------------------------------------------------------------------------------------------
# a robot simulated here, independently of control/plant.py: a first-order lag per axis,
# integrated finely, the command delay applied in continuous time, 20 Hz odometry
# ---------------------------------------------------------------------------------------------

LAG = {"tau_v": 0.26, "tau_w": 0.23, "gain_v": 0.8, "gain_w": 1.1}


def tracking_commands(duration: float) -> tuple[np.ndarray, np.ndarray]:
    """The applied commands of a tracking run (the lemniscate of :func:`scenario`, nominal
    plant): what a controller asks of a robot, start from rest included."""
    doc = scenario({"model": "kinematic"}, duration)
    res = simulate_scenario(load_scenario(doc))[0]
    return np.asarray(res.applied["v"], float), np.asarray(res.applied["w"], float)


def lag_robot_log(
    path: Path,
    delay: float,
    T: float = 0.1,
    odom_hz: float = 20.0,
    odom_phase: float = 0.0,
    duration: float = 12.0,
    ring: tuple[float, float] | None = None,
) -> Path:
    """The log of a robot that executes each command ``delay`` seconds after its tick (held
    for T: zero-order hold), through τ ẏ = −y + K u per axis (``ring`` = (ωn, ζ): instead an
    underdamped velocity loop ÿ = ωn²(K u − y) − 2ζωn ẏ, which the first-order model does not
    fit), integrated by Euler steps of T/1000; its odometry (pose and twist) sampled at
    ``odom_hz`` from ``odom_phase`` on; at tick k the robot reports the latest odometry sample
    at or before k·T, as the bridge does."""
    uv, uw = tracking_commands(duration)
    n = len(uv)
    dt = T / 1000.0
    steps = n * 1000
    lag = round(delay / dt)
    odom_every = round(1.0 / (odom_hz * dt))
    odom_first = round(odom_phase / dt)
    K = (LAG["gain_v"], LAG["gain_w"])
    tau = (LAG["tau_v"], LAG["tau_w"])
    x = y = th = 0.0
    vel = [0.0, 0.0]
    acc = [0.0, 0.0]
    odom = (0.0, 0.0, 0.0, 0.0, 0.0)
    poses: list[tuple[float, float, float, float, float]] = []
    for i in range(steps + 1):
        if i % 1000 == 0:
            poses.append(odom)  # tick i // 1000: the latest odometry sample
        if i >= odom_first and (i - odom_first) % odom_every == 0:
            odom = (x, y, th, vel[0], vel[1])
            if i % 1000 == 0:
                poses[-1] = odom  # a sample at the tick itself is the latest
        if i == steps:
            break
        k = (i - lag) // 1000  # the command executed now: given at tick k
        for j, u in enumerate((uv, uw)):
            cmd = K[j] * (u[k] if 0 <= k < n else (u[-1] if k >= n else 0.0))
            if ring:
                wn, zeta = ring
                acc[j] += dt * (wn * wn * (cmd - vel[j]) - 2.0 * zeta * wn * acc[j])
                vel[j] += dt * acc[j]
            else:
                vel[j] += dt / tau[j] * (cmd - vel[j])
        x += dt * vel[0] * math.cos(th)
        y += dt * vel[0] * math.sin(th)
        th += dt * vel[1]
    doc = {"name": "lag", "T": T, "robots": [{"name": "r1"}]}
    keys = Keys("r1")
    log = McapLog(str(path), prefix=keys.prefix, metadata={"scenario": json.dumps(doc)})
    ns = 1_700_000_000_000_000_000
    start = Event(stamp=0.0, seq=0, kind="start", detail="bridge", source="bridge/r1")
    assert log.write(ns, keys.event, encode(start))
    for k in range(n):
        px, py, pth, pv, pw = map(float, poses[k])
        t_ns = ns + round(k * T * 1e9)
        pose = Pose(stamp=k * T, seq=k, x=px, y=py, theta=pth, v=pv, w=pw)
        assert log.write(t_ns + 1000, keys.pose, encode(pose))
        app = Applied(
            stamp=k * T, seq=k, v=float(uv[k]), w=float(uw[k]), controller="mit",
            saturated=False, pose_seq=k,
        )  # fmt: skip
        assert log.write(t_ns + 2000, keys.applied, encode(app))
    log.close()
    return path


@pytest.mark.parametrize(
    ("delay", "odom_phase", "ticks"),
    [(0.0, 0.0, 0.0), (0.05, 0.0, 0.5), (0.1, 0.0, 1.0), (0.15, 0.0, 1.5), (0.05, 0.01, 0.9)],
    ids=["0", "half-tick", "1-tick", "1.5-ticks", "half-tick+odom-age"],
)
def test_sub_tick_delay_of_an_independently_simulated_robot(
    tmp_path: Path, delay: float, odom_phase: float, ticks: float
) -> None:
    """A first-order lag whose commands take effect ``delay`` s late (continuous time), seen
    through 20 Hz odometry: delay, time constants and gains recovered, no warning.  With the
    odometry samples 10 ms after the ticks the pose a tick reports is 40 ms old: that shows
    as delay (an output delay is an input delay for a linear plant)."""
    ident = identify(read_log(lag_robot_log(tmp_path / "lag.mcap", delay, odom_phase=odom_phase)))
    for ax in (ident.v, ident.w):
        tau, gain = LAG[f"tau_{ax.name}"], LAG[f"gain_{ax.name}"]
        assert abs(ax.tau - tau) <= 0.10 * tau, (ax.name, ax.tau, tau)
        assert abs(ax.gain - gain) <= 0.05 * gain, (ax.name, ax.gain, gain)
        assert ax.sim_residual < 1e-4
    assert abs(ident.delay - ticks) < 0.05, ident.delay
    # the plant runs whole ticks: the table's is refitted at the whole tick below or above
    assert math.floor(ticks) <= ident.delay_ticks <= math.ceil(ticks)
    if ticks != round(ticks):
        w = ident.whole
        assert w["delay_ticks"] == ident.delay_ticks and ident.plant().delay_ticks == w["delay_ticks"]
        assert max(w["sim_v"], w["sim_w"]) < 0.05  # a lag absorbs the sub-tick part, roughly
    assert ident.warnings == []
    assert math.isclose(ident.as_dict()["delay_s"], ident.delay * 0.1)
    assert any("whole ticks" in n for n in ident.notes) == (ticks != round(ticks))


def test_a_plant_the_model_does_not_fit_is_warned(tmp_path: Path, capsys: Any) -> None:
    """An underdamped velocity loop (it overshoots: no first-order lag does) is fitted as well
    as the model can, and the fit says it does not fit — in the result, the summary, the
    plant table's header and on stderr."""
    path = lag_robot_log(tmp_path / "ring.mcap", 0.05, ring=(8.0, 0.4))
    ident = identify(read_log(path))
    assert len(ident.warnings) == 2
    assert all("does not fit" in w for w in ident.warnings)
    out = tmp_path / "plant.toml"
    assert identify_main([str(path), "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert "warning: the model does not fit v" in cap.out
    assert "zentrack identify: warning: the model does not fit w" in cap.err
    assert "# warning: the model does not fit v" in out.read_text()


def test_a_negative_max_delay_is_a_usage_error(tmp_path: Path, capsys: Any) -> None:
    path = lag_robot_log(tmp_path / "lag.mcap", 0.0, duration=3.0)
    with pytest.raises(SystemExit, match="^2$"):
        identify_main([str(path), "--max-delay", "-2"])
    err = capsys.readouterr().err
    assert err == "zentrack identify: --max-delay: must be ≥ 0 ticks, got -2\n"


@pytest.mark.parametrize("json_out", [False, True], ids=["summary", "json"])
def test_output_into_a_closed_pipe_is_no_traceback(
    tmp_path: Path, json_out: bool, rt: Any
) -> None:
    """``zentrack identify LOG | head -1`` where head is gone before identify writes: the
    reader's end of the pipe is closed before the command starts (no race)."""
    path = lag_robot_log(tmp_path / "lag.mcap", 0.0, duration=3.0)
    r, w = os.pipe()
    os.close(r)
    try:
        proc = subprocess.run(
            rt.zentrack_argv("identify", str(path), *(["--json"] if json_out else [])),
            stdout=w,
            stderr=subprocess.PIPE,
            text=True,
            timeout=60,
            cwd=tmp_path,  # its default figure folder: runs/ there
        )
    finally:
        os.close(w)
    assert "Traceback" not in proc.stderr and "BrokenPipeError" not in proc.stderr, proc.stderr
