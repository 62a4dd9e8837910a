"""``secure = true`` in a scenario behaves exactly as ``zentrack launch --secure``.

The flag is the scenario's field (``deploy/launch/cli.py``'s ``prepare`` adds ``secure=true`` to the
overrides), so both are checked by one set of rules and run by one launcher path:

- with ``robots_per_process = 2`` both are accepted (the launcher gives each robot of a secure
  run its own processes: one identity per robot) and give the same scenario;
- across ``[hosts]`` both ask for the site folder (``--site``), with the same message;
- launched, a lockstep run with ``secure = true`` and ``robots_per_process = 2`` in the file
  finishes like the flag's: every robot alone in its processes, one identity each.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from zentrack.config.scenario import ScenarioError
from zentrack.deploy.launch.children import Children
from zentrack.deploy.launch.cli import build_parser, prepare

FLEET = """
name = "secure_fleet"
duration = 3.0
timing = "lockstep"
robots_per_process = 2
{secure}

[defaults]
trajectory = {{ shape = "circle" }}
controllers = [{{ name = "a", law = "fixed", params = {{ kx = 1.0, ky = 1.0 }} }}]

[[robots]]
name = "r1"

[[robots]]
name = "r2"
"""
ACROSS_HOSTS = """
name = "secure_hosts"
{secure}
default_host = "ws"

[hosts.robot]
listen = ["tls/10.231.0.1:7447"]

[hosts.ws]
listen = ["tls/10.231.0.2:7447"]

[[robots]]
name = "r1"
host = "robot"
trajectory = { shape = "circle" }
[[robots.controllers]]
name = "a"
law = "fixed"
"""


def _prepared(tmp: Path, text: str, *flags: str) -> Any:
    path = tmp / "s.toml"
    path.write_text(text)
    return prepare(build_parser().parse_args([str(path), "--out", str(tmp / "run"), *flags]))


def test_file_and_flag_are_one_path(tmp_path: Path) -> None:
    by_file, _ = _prepared(tmp_path, FLEET.format(secure="secure = true"))
    by_flag, _ = _prepared(tmp_path, FLEET.format(secure=""), "--secure")
    assert by_file == by_flag and by_file.secure
    assert by_file.robots_per_process == 2
    # a plain run groups the two robots; a secure one (a plan) gives each its own processes
    plain, _ = _prepared(tmp_path, FLEET.format(secure=""))
    assert [len(g) for g in Children(plain, tmp_path, "tcp/127.0.0.1:7447").robot_groups()] == [2]


def test_file_and_flag_ask_for_the_site_alike(tmp_path: Path) -> None:
    messages = []
    for text, flags in (
        (ACROSS_HOSTS.replace("{secure}", "secure = true"), ("--host", "ws")),
        (ACROSS_HOSTS.replace("{secure}", ""), ("--host", "ws", "--secure")),
    ):
        with pytest.raises(ScenarioError) as e:
            _prepared(tmp_path, text, *flags)
        messages.append(str(e.value))
    assert messages[0] == messages[1] and messages[0].startswith("--site:"), messages


@pytest.mark.integration
def test_secure_true_with_robots_per_process_runs(launch, rt, tmp_path) -> None:
    path = rt.write_scenario(tmp_path / "fleet.toml", FLEET.format(secure="secure = true"))
    lc = launch(path)
    rc = lc.child.wait(120)
    assert rc == 0, lc.child.text[-5000:]
    text = lc.child.text
    assert "secure run:" in text, text[-3000:]
    for r in ("r1", "r2"):  # alone in its processes: one identity per robot
        assert f"started {r}/sim (pid" in text and f"started {r}/a (pid" in text, text[-3000:]
    log = rt.read_log(lc.mcap)
    assert log.msgs("zentrack/r1/applied") and log.msgs("zentrack/r2/applied")
    assert not (lc.out / "security").exists()
