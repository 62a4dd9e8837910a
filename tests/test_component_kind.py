"""A new component kind in one file plus a registry entry (components/kinds.py): the heartbeat
of docs/extending.md "A new component kind", taken from the page as written, installed as a
plugin package (its ``zentrack.components`` entry point) on the ``PYTHONPATH`` of the child
processes only, planned by ``zentrack launch --plan``, and run in a real launch whose MCAP
log holds its events."""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PAGE = REPO / "docs" / "extending.md"
SCENARIO = REPO / "deploy" / "paper_circle.toml"


def example() -> tuple[str, str]:
    """The section's Python block and its entry points (the TOML block), as the page has them."""
    text = PAGE.read_text()
    section = text[text.index("## A new component kind") :]
    code = re.search(r"```python\n(.*?)```", section, re.S)
    toml = re.search(r"```toml\n(.*?)```", section, re.S)
    assert code and toml, "the section shows the file and its entry point"
    entry = toml.group(1)
    assert '[project.entry-points."zentrack.components"]' in entry
    line = next(ln for ln in entry.splitlines() if ln.startswith("heartbeat ="))
    return code.group(1), "[zentrack.components]\n" + line.replace('"', "") + "\n"


def install(site: Path) -> dict[str, str]:
    """The example as pip lays a package out in ``site``; the environment that sees it."""
    code, entry_points = example()
    (site / "zt_heartbeat").mkdir(parents=True)
    (site / "zt_heartbeat" / "__init__.py").write_text(code)
    info = site / "zt_heartbeat-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: zt-heartbeat\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text(entry_points)
    return {**os.environ, "PYTHONPATH": str(site)}


def test_the_planner_plans_an_installed_kind_from_its_entry(rt, tmp_path: Path) -> None:
    """``--plan --json``: one heartbeat process for the three robots, started as ``zentrack
    node heartbeat --config-json JSON`` with its config, ready on one token per robot; without
    the package the plan has no such process."""
    env = install(tmp_path / "site")
    argv = rt.zentrack_argv("launch", str(SCENARIO), "--plan", "--json", "--port", "7999")
    run = subprocess.run(argv, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    specs = json.loads(run.stdout)
    (hb,) = [s for s in specs if s["kind"] == "heartbeat"]
    robots = ["fixed", "paper", "fl"]
    assert hb["label"] == "heartbeat" and hb["robots"] == robots
    assert hb["tokens"] == [f"zentrack/{r}/alive/heartbeat/{r}" for r in robots]
    assert hb["argv"][:3] == ["node", "heartbeat", "--config-json"] and len(hb["argv"]) == 4
    cfg = json.loads(hb["argv"][3])
    assert cfg["robots"] == robots and cfg["every"] == 10
    assert cfg["session"]["connect"] == ["tcp/127.0.0.1:7999"]
    plain = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert plain.returncode == 0 and "heartbeat" not in plain.stdout, plain.stderr


def test_a_bad_config_of_the_kind_is_one_line_naming_the_field(rt, tmp_path: Path) -> None:
    env = install(tmp_path / "site")
    cfg = {"session": {}, "robots": ["r1"], "every": 0}
    argv = rt.zentrack_argv("node", "heartbeat", "--config-json", json.dumps(cfg))
    run = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and run.stdout == "", run.stderr
    assert run.stderr.splitlines() == [
        "zentrack node heartbeat: --config-json: config.every: must be >= 1, got 0"
    ]


@pytest.mark.integration
def test_the_heartbeat_runs_in_a_real_launch(procs, rt, tmp_path: Path) -> None:
    """A short lockstep launch of paper_circle with the package installed: the launcher
    starts the heartbeat with the trajectories and controllers and waits for its tokens, so
    it counts each robot's 21 poses: its events at 10 and 20 and its ``done`` are in the log;
    the run ends well and the heartbeat's summary is the run's."""
    env = install(tmp_path / "site")
    out = tmp_path / "run"
    argv = rt.zentrack_argv("launch", str(SCENARIO), "--set", "duration=2", "--out", str(out),
                            "--port", str(rt.free_port()))  # fmt: skip
    lc = procs.start(argv, env=env)
    assert lc.wait(120) == 0, lc.text[-4000:]
    log = rt.read_log(out / "run.mcap")
    for robot in ("fixed", "paper", "fl"):
        assert len(log.msgs(f"zentrack/{robot}/pose")) == 21
        mine = [e for e in log.msgs(f"zentrack/{robot}/event") if e.source == f"heartbeat/{robot}"]
        assert [(e.kind, e.detail) for e in mine] == [
            ("heartbeat", "10 poses"), ("heartbeat", "20 poses"), ("done", "21 poses")
        ]  # fmt: skip
    summaries = json.loads((out / "summaries.json").read_text())  # one per summary line
    beats = [s for s in summaries if s.get("component") == "heartbeat"]
    assert sorted(s["robot"] for s in beats) == ["fixed", "fl", "paper"]
    assert all(s["poses"] == 21 and s["rejected"] == {} for s in beats)


def test_a_broken_kind_is_one_line_naming_its_entry_point(rt, tmp_path: Path) -> None:
    """An entry point that is no ComponentKind stops ``launch`` (it plans every kind) at
    start, as a broken law or backend does: one line naming the group, the entry point and
    its package, exit 2."""
    env = install(tmp_path / "site")
    info = tmp_path / "site" / "zt_heartbeat-0.1.0.dist-info" / "entry_points.txt"
    info.write_text("[zentrack.components]\nheartbeat = zt_heartbeat:HeartbeatConfig\n")
    argv = rt.zentrack_argv("launch", str(SCENARIO), "--plan")
    run = subprocess.run(argv, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and run.stdout == "", run.stderr
    assert run.stderr.splitlines() == [
        "zentrack launch: entry point zentrack.components:heartbeat (from zt-heartbeat 0.1.0): "
        "expected a ComponentKind, got StructMeta"
    ]
