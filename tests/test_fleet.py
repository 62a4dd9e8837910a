"""Processes serving several robots (``--robot r1,r2``, scenario ``robots_per_process``): the
pure parts — names, routing keys, the launcher's grouping.  The same run through real
processes is ``test_runtime_lockstep.py::test_three_robots_three_controllers_hot_swap``."""

from __future__ import annotations

from pathlib import Path

import pytest

from zentrack.components.node import robot_names
from zentrack.components.robot_process import decode_config
from zentrack.components.sim import expected_selects
from zentrack.config.scenario import load_scenario
from zentrack.deploy.launch.children import Children
from zentrack.messages.wire import WireError, every_robot, robot_of


def test_robot_names():
    assert robot_names("r1") == ["r1"]
    assert robot_names("r1,r2, r3") == ["r1", "r2", "r3"]
    with pytest.raises(ValueError, match="more than once"):
        robot_names("r1,r2,r1")
    with pytest.raises(WireError):
        robot_names("r1,,r2")
    with pytest.raises(WireError):
        robot_names("r1,a/b")


def test_every_robot_and_robot_of():
    assert every_robot("zt", "pose") == "zt/*/pose"
    assert every_robot("a/b", "cmd", "*") == "a/b/*/cmd/*"
    assert every_robot("zt", "cmd", "fixed") == "zt/*/cmd/fixed"
    with pytest.raises(WireError):
        every_robot("zt", "event")
    with pytest.raises(WireError):
        every_robot("zt", "cmd", "a/b")
    assert robot_of("a/b/r7/cmd/fixed", "a/b") == "r7"
    assert robot_of("zt/r1/pose", "zt") == "r1"
    assert robot_of("other/r1/pose", "zt") == ""
    assert robot_of("zt", "zt") == ""


def test_expected_selects():
    assert expected_selects([], "r1") == 0
    assert expected_selects(["3"], "r1") == 3
    assert expected_selects(["r1=2", "r2=5"], "r2") == 5
    assert expected_selects(["r1=2"], "r2") == 0
    with pytest.raises(ValueError, match="--expect-selects"):
        expected_selects(["r1=x"], "r1")


SCENARIO = """
name = "groups"
robots_per_process = {k}
[defaults]
selected = "fixed"
[[defaults.controllers]]
name = "fixed"
law = "fixed"
{robots}
[[robots]]
name = "late"
[[robots.controllers]]
name = "fixed"
law = "fixed"
[[robots.controllers]]
name = "mit"
law = "mit"
start_at = 2.0
"""


def launcher_for(tmp_path: Path, k: int, n: int) -> Children:
    robots = "".join(f'[[robots]]\nname = "r{i}"\n' for i in range(n))
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO.format(k=k, robots=robots))
    return Children(load_scenario(path), tmp_path, "tcp/127.0.0.1:7447")


@pytest.mark.parametrize(
    "k, n, sizes", [(1, 4, [1, 1, 1, 1, 1]), (2, 4, [2, 2, 1]), (3, 4, [3, 2])]
)
def test_launcher_groups_robots(tmp_path, k, n, sizes):
    """Consecutive robots in groups of at most k; a controller starting mid-run stays alone;
    each child waits for every token of its robots."""
    la = launcher_for(tmp_path, k, n)
    assert [len(g) for g in la.robot_groups()] == sizes
    _, workers, robots = la.build()
    assert [len(c.robots) for c in robots] == sizes
    assert sorted(r for c in robots for r in c.robots) == sorted(
        [*(f"r{i}" for i in range(n)), "late"]
    )
    for c in robots:
        assert len(c.tokens) == len(c.robots)
        cfg = decode_config(c.argv[c.argv.index("--config-json") + 1])  # its one argument
        assert ",".join(cfg.robots) == ",".join(c.robots)
        waits = set(cfg.wait_for)
        for w in workers:
            if set(w.robots) & set(c.robots) and w.start_at is None:
                assert set(w.tokens) <= waits, (c.label, w.label)
    mid = [w for w in workers if w.start_at is not None]
    assert [(w.robots, w.start_at) for w in mid] == [(("late",), 2.0)]
