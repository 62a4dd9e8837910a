"""Typed scenarios: loading, overrides, errors that name the field, and `zentrack simulate`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from zentrack.config.scenario import ScenarioError, load_scenario, peer_links, scenario_to_dict
from zentrack.deploy.experiments.simulate_cmd import result_metrics, simulate_scenario

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"
SCENARIOS = sorted(DEPLOY.glob("*.toml"))


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_shipped_scenarios_load(path):
    sc = load_scenario(path)
    assert sc.robots and all(r.controllers for r in sc.robots)


def test_paper_scenarios_follow_the_spec():
    for shape, period in (("circle", 25.0), ("lemniscate", 40.0), ("lissajous", 90.0)):
        sc = load_scenario(DEPLOY / f"paper_{shape}.toml")
        assert [r.controllers[0].law for r in sc.robots] == ["fixed", "paper", "fl"]
        for r in sc.robots:
            assert r.trajectory.shape == shape and r.trajectory.period == period
            assert (r.start.offset_x, r.start.offset_y, r.start.theta) == (-2.0, -1.0, 0.0)
        assert sc.duration == 25.0 and sc.T == 0.1


def test_overrides():
    sc = load_scenario(
        DEPLOY / "paper_circle.toml",
        [
            "duration=5",
            "timing=realtime",
            "robots.0.trajectory.period=30",
            "robots.paper.controllers.0.params.gamma_x=0.5",
            "seed=7",
        ],
    )
    assert sc.duration == 5.0 and sc.timing == "realtime" and sc.seed == 7
    assert sc.robots[0].trajectory.period == 30.0
    assert sc.robot("paper").controllers[0].params == {"gamma_x": 0.5}


def test_override_of_the_shape_takes_that_shapes_defaults():
    sc = load_scenario(DEPLOY / "paper_circle.toml", ["defaults.trajectory.shape=lissajous"])
    assert sc.robots[0].trajectory.shape == "lissajous" and sc.robots[0].trajectory.period == 90.0


@pytest.mark.parametrize(
    "override, field",
    [
        ("robots.0.trajectory.bogus=1", "robots[0].trajectory.bogus"),
        ("duration=abc", "duration"),
        ("duration=-1", "duration"),
        ("timing=fast", "timing"),
        ("robots.0.controllers.0.law=pid", "robots[0].controllers[0]"),
        ("robots.0.controllers.0.params.kz=1", "robots[0].controllers[0].params"),
        ("robots.1.controllers.0.params.kx=true", "robots[1].controllers[0].params"),
        ("robots.0.name=a/b", "robots[0].name"),
        ("robots.0.selected=ghost", "robots[0].selected"),
        ("robots.0.safety.limits.v_max=0", "robots[0].safety.limits"),
        ("robots.0.start.theta=true", "robots[0].start.theta"),
        ("prefix=a//b", "prefix"),
        ("colour=red", "colour"),
        ("robots_per_process=0", "robots_per_process"),
        ("robots_per_process=2.5", "robots_per_process"),
    ],
)
def test_bad_fields_are_named(override, field):
    with pytest.raises(ScenarioError) as e:
        load_scenario(DEPLOY / "paper_circle.toml", override.split(" "))
    assert str(e.value).startswith(field), str(e.value)


@pytest.mark.parametrize(
    "override, message",
    [
        ("duration=abc", "duration: expected a number, got 'abc'"),
        ("duration=-1", "duration: must be > 0, got -1"),
        ("duration=inf", "duration: must be finite, got inf"),
        ("timing=fast", "timing: one of ('lockstep', 'realtime'), got 'fast'"),
        ("robots_per_process=2.5", "robots_per_process: expected an integer, got 2.5"),
        ("robots.0.start.theta=true", "robots[0].start.theta: expected a number, got True"),
        ("robots.0.trajectory=3", "robots[0].trajectory: expected a table, got 3"),
        ("robots.0.plant.theta=[1, 2, 'x']", "robots[0].plant.theta[2]: expected a number"),
        ("robots.0.trajectory_lookahead=-1", "robots[0].trajectory_lookahead: must be >= 0"),
        ("robots.0.trajectory_burst=0", "robots[0].trajectory_burst: must be >= 1"),
        (
            "robots.0.trajectory_burst=256",
            "robots[0].trajectory_burst: lookahead + burst: must be <= 256",
        ),
        (
            "robots.0.trajectory_lookahead=250",
            "robots[0].trajectory_lookahead: lookahead + burst: must be <= 256",
        ),
        ("robots.0.safety.cmd_timeout=0", "robots[0].safety.cmd_timeout: must be > 0, got 0"),
        ("robots.0.safety.limits.v_max=0", "robots[0].safety.limits.v_max: must be > 0, got 0"),
        ("robots.0.safety.limits.mode=round", "robots[0].safety.limits.mode: one of ('clip',"),
        ("robots.0.trajectory.period=-5", "robots[0].trajectory.period: must be > 0, got -5"),
        ("robots.0.trajectory.r=nan", "robots[0].trajectory.r: must be finite, got nan"),
        ("robots.0.plant.slip=1.0", "robots[0].plant.slip: must be < 1, got 1.0"),
        ("robots.0.plant.delay_ticks=1001", "robots[0].plant.delay_ticks: must be <= 1000"),
        ("robots.0.plant.theta=[1, 2]", "robots[0].plant: plant.theta: expected 6 numbers"),
        ("robots.0.backend=ros", "robots[0].backend: one of ('mujoco', 'ros2', 'sim'), got 'ros'"),
        ("robots.0.start.x=1", "robots[0].start: start.x/start.y: give both or neither"),
        ("robots.0.controllers.0.name=1", "robots[0].controllers[0].name: expected a string"),
        ("robots.0.trajectory.bogus=1", "robots[0].trajectory.bogus: unknown field (known in"),
        ("robots.0.controllers.0.params.kz=1", "robots[0].controllers[0].params: fixed.kz:"),
        (
            "robots.0.controllers.0.params.kx='high'",
            "robots[0].controllers[0].params: fixed.kx: expected a number, got 'high'",
        ),
    ],
)
def test_messages_name_the_field_and_the_reason(override, message):
    with pytest.raises(ScenarioError) as e:
        load_scenario(DEPLOY / "paper_circle.toml", [override])
    assert str(e.value).startswith(message), str(e.value)


def test_a_missing_required_field_is_named():
    doc = {"robots": [{"name": "r", "controllers": [{"name": "c"}]}]}
    with pytest.raises(ScenarioError, match=r"^robots\[0\]\.controllers\[0\]\.law: missing"):
        load_scenario(doc)
    doc = {"robots": [{"name": "r", "controllers": [{"name": "c", "law": "fixed"}]}], "hosts": 1}
    with pytest.raises(ScenarioError, match="^hosts: expected a table, got 1"):
        load_scenario(doc)


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_the_json_round_trip_gives_the_same_scenario(path):
    """What the launcher writes (scenario_to_dict → scenario.json) loads back as is."""
    sc = load_scenario(path)
    again = load_scenario(json.loads(json.dumps(scenario_to_dict(sc))))
    assert again == sc


def test_mit_gain_ceiling_must_stay_below_the_sampling_limit():
    with pytest.raises(ScenarioError, match=r"robots\[0\]\.controllers\[0\]\.params: mit.k_max"):
        load_scenario(DEPLOY / "mit_circle.toml", ["robots.0.controllers.0.params.k_max=30"])


def test_bad_files(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("duration = [")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(p)
    with pytest.raises(ScenarioError, match="no such scenario"):
        load_scenario(tmp_path / "missing.toml")
    p.write_text("duration = 5\n")
    with pytest.raises(ScenarioError, match="robots"):
        load_scenario(p)


def test_simulate_metrics_are_computed_from_the_arrays():
    sc = load_scenario(DEPLOY / "paper_circle.toml")
    res = simulate_scenario(sc)
    rows = [result_metrics(r) for r in res]
    fixed = res[0]
    rho = np.hypot(fixed.ref["x"] - fixed.h["x"], fixed.ref["y"] - fixed.h["y"])
    assert rows[0]["final"] == rho[-1] and rows[0]["max"] == rho.max()
    assert rows[0]["iae"] == pytest.approx(np.sum((rho[1:] + rho[:-1]) / 2 * 0.1), rel=1e-12)
    assert rows[0]["sat_w"] == int(np.count_nonzero(fixed.applied["sat_w"]))


def test_simulate_cli_json():
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "zentrack",
            "simulate",
            str(DEPLOY / "paper_circle.toml"),
            "--set",
            "duration=5",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    rows = json.loads(out.stdout)
    assert [r["robot"] for r in rows] == ["fixed", "paper", "fl"]
    for r in rows:
        assert set(r) >= {
            "robot",
            "controller",
            "trajectory",
            "iae",
            "ise",
            "rms",
            "max",
            "final",
            "tv_v",
            "tv_w",
            "sat_v",
            "sat_w",
            "kx",
            "ky",
        }
        assert r["trajectory"] == "circle"


def test_simulate_cli_bad_override_fails_with_the_field():
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "zentrack",
            "simulate",
            str(DEPLOY / "paper_circle.toml"),
            "--set",
            "robots.0.trajectory.shape=spiral",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "robots[0].trajectory" in out.stderr


def test_links_peer_only_on_one_host_without_secure() -> None:
    """``links``: auto means peer links in lockstep only; a --secure run and a run across
    hosts keep every link through the routers (asking for peer there names the field)."""
    circle = DEPLOY / "paper_circle.toml"
    assert peer_links(load_scenario(circle))  # lockstep
    assert not peer_links(load_scenario(circle, ["timing=realtime"]))
    assert peer_links(load_scenario(circle, ["timing=realtime", "links=peer"]))
    assert not peer_links(load_scenario(circle, ["links=router"]))
    assert not peer_links(load_scenario(circle, ["secure=true"]))
    assert not peer_links(load_scenario(DEPLOY / "two_hosts.toml"))
    with pytest.raises(ScenarioError, match=r'^links: "peer" is for one host without --secure; a --secure run'):
        load_scenario(circle, ["secure=true", "links=peer"])
    with pytest.raises(ScenarioError, match=r'^links: "peer" .* a run across hosts'):
        load_scenario(DEPLOY / "two_hosts.toml", ["links=peer"])
    with pytest.raises(ScenarioError, match=r"^links: "):
        load_scenario(circle, ["links=mesh"])
