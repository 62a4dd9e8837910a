"""One typed config per component process (ControllerConfig, TrajectoryConfig, LoggerConfig),
resolved once in ``main``: the launcher's planner gives each child its config as ONE
``--config-json JSON`` argument (no re-serialised flags, no scenario file re-read), the flags
of a standalone run resolve to the same config, and a bad config is one line, exit 2, naming
the field."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from zentrack.components import controller, logger, trajectory
from zentrack.components.kinds import config_or_args, kinds
from zentrack.config.scenario import load_scenario, scenario_to_dict
from zentrack.deploy.launch.planner import RunContext, plan

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"
ENDPOINT = "tcp/127.0.0.1:7999"
MODULES = {"controller": controller, "trajectory": trajectory, "logger": logger}
FLEET = """
name = "fleet"
robots_per_process = 2
[[robots]]
name = "r0"
trajectory = { shape = "lemniscate" }
[[robots.controllers]]
name = "c"
law = "fixed"
params = { kx = 0.3 }
[[robots]]
name = "r1"
a = 0.2
[[robots.controllers]]
name = "c"
law = "fixed"
"""


def configs(sc, run_dir: Path) -> dict[str, object]:
    """label -> the config of every trajectory, controller and logger process of the plan,
    decoded from its one argument as the child decodes it."""
    out = {}
    for s in plan(sc, "", RunContext(run_dir, ENDPOINT)):
        if s.kind not in MODULES:
            continue
        assert s.argv[:2] == (s.kind, "--config-json") and len(s.argv) == 3, s.argv
        assert "scenario.json" not in s.argv[2], "the child does not re-read the scenario"
        mod = MODULES[s.kind]
        cfg, args = config_or_args(mod.build_parser(), list(s.argv[1:]), kinds()[s.kind].config)
        assert args is None and isinstance(cfg, kinds()[s.kind].config)
        out[s.label] = cfg
    return out


def flags(*more: str) -> list[str]:
    """The transport flags the planner's children used to be given."""
    return ["--prefix", "zentrack", "--mode", "client", "--connect", ENDPOINT, *more]


def test_launched_children_get_one_config_and_flags_give_the_same(tmp_path: Path) -> None:
    """paper_circle, lockstep: each child's config equals the config its old command line
    (``--scenario scenario.json`` and the flags) resolves to standalone."""
    sc = load_scenario(DEPLOY / "paper_circle.toml")
    scen = tmp_path / "scenario.json"
    scen.write_text(json.dumps(scenario_to_dict(sc)))  # what the launcher writes
    got = configs(sc, tmp_path)
    assert sorted(got) == sorted(
        ["logger", *(f"{r.name}/trajectory" for r in sc.robots),
         *(f"{r.name}/{c.name}" for r in sc.robots for c in r.controllers)]
    )  # fmt: skip
    common = flags("--timing", "lockstep", "--log-level", "INFO")
    for r in sc.robots:
        argv = ["--scenario", str(scen), "--robot", r.name, "--name", r.name, *common]
        assert trajectory.config_of_args(trajectory.build_parser().parse_args(argv)) == (
            got[f"{r.name}/trajectory"]
        )
        for c in r.controllers:
            argv = ["--scenario", str(scen), "--robot", r.name, "--controller-name", c.name,
                    "--law", c.law, "--name", c.name, *common]  # fmt: skip
            assert controller.config_of_args(controller.build_parser().parse_args(argv)) == (
                got[f"{r.name}/{c.name}"]
            )
    # the logger records either timing mode: it takes no --timing
    argv = ["--out", str(tmp_path / "run.mcap"), "--metadata-json", str(tmp_path / "metadata.json"),
            "--name", "logger", *flags("--log-level", "INFO")]  # fmt: skip
    assert logger.config_of_args(logger.build_parser().parse_args(argv)) == got["logger"]


def test_a_process_serving_two_robots_holds_each_robots_resolved_law_and_curve(
    tmp_path: Path,
) -> None:
    """``robots_per_process = 2``: one controller config with r0's kx and r1's ``a``
    injected, one trajectory config with each robot's curve, the run's last tick and the
    lockstep lookahead."""
    path = tmp_path / "fleet.toml"
    path.write_text(FLEET)
    got = configs(load_scenario(path), tmp_path)
    ctrl = got["r0+1/c"]
    assert [(r.robot, r.law) for r in ctrl.robots] == [("r0", "fixed"), ("r1", "fixed")]
    assert ctrl.robots[0].params["kx"] == 0.3 and ctrl.robots[0].params["a"] == 0.1
    assert ctrl.robots[1].params["kx"] == 0.1 and ctrl.robots[1].params["a"] == 0.2
    assert (ctrl.name, ctrl.T, ctrl.timing) == ("c", 0.1, "lockstep")
    traj = got["r0+1/trajectory"]
    assert [(r.robot, r.name, r.params.shape) for r in traj.robots] == [
        ("r0", "r0", "lemniscate"), ("r1", "r1", "circle")
    ]  # fmt: skip
    assert all(r.last_tick == 250 and r.lookahead == 1 for r in traj.robots)
    assert ctrl.session.connect == (ENDPOINT,) and ctrl.session.mode == "client"


BAD = [
    ("controller", {"T": -1.0}, "config.T: must be > 0, got -1.0"),
    ("controller", {"timing": "fast"}, "config.timing: one of ('lockstep', 'realtime'), got 'fast'"),
    ("trajectory", {"robots": [{"robot": "r1", "name": "r1", "params": {"period": 0},
                                "last_tick": None, "lookahead": 0}]},
     "config.robots[0].params.period: must be > 0, got 0"),
    ("logger", {"queue_size": 0}, "config.queue_size: must be >= 1, got 0"),
    ("logger", {"outt": "x.mcap"}, "config.outt: unknown field"),
]  # fmt: skip


@pytest.mark.parametrize(("kind", "change", "says"), BAD)
def test_a_bad_config_is_one_line_exit_2_naming_the_field(
    kind: str, change: dict, says: str, tmp_path: Path, capsys
) -> None:
    sc = load_scenario(DEPLOY / "paper_circle.toml")
    label = {"controller": "paper/paper", "trajectory": "paper/trajectory", "logger": "logger"}
    good = json.loads(_encode(configs(sc, tmp_path)[label[kind]]))
    with pytest.raises(SystemExit) as e:
        MODULES[kind].main(["--config-json", json.dumps({**good, **change})])
    assert e.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1, err
    assert err.startswith(f"zentrack {kind}: --config-json: {says}"), err


def test_the_config_is_the_whole_command_line(tmp_path: Path, capsys) -> None:
    """A flag beside ``--config-json`` would be ignored: refused, one line, exit 2."""
    sc = load_scenario(DEPLOY / "paper_circle.toml")
    text = _encode(configs(sc, tmp_path)["paper/paper"])
    with pytest.raises(SystemExit) as e:
        controller.main(["--config-json", text, "--stale-ticks", "5"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [
        "zentrack controller: --config-json: give no other flag (the config holds them all)"
    ]


def _encode(cfg: object) -> str:
    import msgspec

    return msgspec.json.encode(cfg).decode()
