"""The robot process's one typed config (components/robot_process.py): ``zentrack sim`` and
``zentrack bridge KIND`` resolve flags (or the launcher's one ``--config-json`` argument) into
a :class:`RobotProcessConfig` once in ``main``; nothing below sees a Namespace."""

from __future__ import annotations

import subprocess
import sys

import pytest

from zentrack.components.common import SessionConfig
from zentrack.components.robot_process import (
    RobotProcessConfig,
    add_robot_args,
    config_from_args,
    config_json,
    decode_config,
    robots_of,
    scenario_of,
    standalone_scenario,
)
from zentrack.options import Parser


def _parse(argv: list[str]) -> RobotProcessConfig:
    ap = Parser(prog="zentrack sim")
    add_robot_args(ap, several=True)
    return config_from_args(ap, ap.parse_args(argv), "sim")


def test_flags_resolve_into_one_config_and_its_json_is_the_same_config() -> None:
    cfg = _parse(["--robot", "a,b", "--connect", "tcp/127.0.0.1:7447", "--prefix", "zt",
                  "--expect-selects", "b=2", "--wait-for", "zt/a/alive/trajectory/a",
                  "--timing", "lockstep", "--log-level", "DEBUG"])  # fmt: skip
    assert cfg.robots == ("a", "b") and cfg.expect_selects == {"b": 2}
    assert cfg.session == SessionConfig(
        prefix="zt", connect=("tcp/127.0.0.1:7447",), log_level="DEBUG"
    )
    assert cfg.wait_for == ("zt/a/alive/trajectory/a",) and cfg.timing == "lockstep"
    assert decode_config(config_json(cfg)) == cfg
    assert _parse(["--config-json", config_json(cfg)]) == cfg


def test_every_field_is_described() -> None:
    import msgspec

    schema = msgspec.json.schema(RobotProcessConfig)
    defs = schema["$defs"]
    for name in ("RobotProcessConfig", "SessionConfig"):
        props = defs[name]["properties"]
        missing = [f for f, p in props.items() if not p.get("description")]
        assert not missing, (name, missing)


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--config-json", "{}"], "`session`"),  # a required field missing: named
        (["--config-json", '{"session": {}, "robots": ["a"], "timing": "fast"}'], "$.timing"),
        (["--config-json", '{"session": {}, "robots": ["a"]}', "--robot", "b"], "--robot"),
        (["--config-json", '{"session": {}, "robots": ["a"], "component": "bridge"}'], "bridge"),
        (["--expect-selects", "a=x"], "--expect-selects"),
    ],
)
def test_a_bad_config_is_one_line_naming_the_field(argv: list[str], says: str) -> None:
    r = subprocess.run([sys.executable, "-m", "zentrack", "sim", *argv],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and says in lines[0], r.stderr


def test_the_standalone_robot_is_a_typed_scenario_and_set_overrides_it() -> None:
    """No scenario file: the standalone scenario is built typed (one fixed-law controller);
    ``--set`` still applies to it."""
    sc = standalone_scenario(("r1",), "k2")
    (r,) = sc.robots
    assert (r.name, r.selected, [(c.name, c.law) for c in r.controllers]) == (
        "r1", "k2", [("k2", "fixed")])  # fmt: skip
    cfg = RobotProcessConfig(session=SessionConfig(), robots=("r1",), overrides=("duration=3",))
    assert scenario_of(cfg).duration == 3.0
    (robot,) = robots_of(cfg, None)
    assert robot.n == 31 and robot.keys.robot == "r1"  # ticks 0..30 over 3 s


def test_the_bridge_is_not_the_sims_module() -> None:
    """One robot process: the bridge's entry point runs it without importing components/sim.py."""
    code = (
        "import sys\n"
        "import zentrack.components.bridge\n"
        "assert 'zentrack.components.sim' not in sys.modules, 'sim imported'\n"
        "assert 'zentrack.components.robot_process' in sys.modules\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
