"""Extension points: a tiny third-party package adds a law, a trajectory and a robot backend
through entry points (``zentrack.laws``, ``zentrack.trajectories``, ``zentrack.backends``),
and scenarios use them — in process and through every launched process — without a change to
zentrack's files.

The package is installed the way pip lays one out (the module plus a ``.dist-info`` with its
``entry_points.txt``) into a folder on ``PYTHONPATH`` of the child processes only, so the
test's own process (and every other test) never sees it.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

PLUGIN = '''
"""zt_demo: a law whose gain grows with the error, and an ellipse."""
import math
from dataclasses import dataclass

from zentrack.control.kinematics import A_DEFAULT, BasePose, point_h
from zentrack.control.laws import Law, LawOutput, eq6
from zentrack.control.trajectories import Shape


@dataclass(frozen=True)
class GentleParams:
    k0: float = 0.5
    k1: float = 1.0
    ix: float = 25.0
    iy: float = 25.0
    a: float = A_DEFAULT


@dataclass(frozen=True)
class NoState:
    pass


def gentle_init(p):
    return NoState()


def gentle_step(p, s, pose, ref):
    hx, hy = point_h(BasePose(pose.x, pose.y, pose.theta), p.a)
    ex, ey = ref.x - hx, ref.y - hy
    k = p.k0 + p.k1 * math.hypot(ex, ey)
    v, w = eq6(pose.theta, ex, ey, ref.vx, ref.vy, k, k, p.ix, p.iy, p.a)
    return LawOutput(v, w, ex, ey, k, k, {"k": k}), s


GENTLE = Law("gentle", GentleParams, gentle_init, gentle_step, "gain k0 + k1 |e|")


def ellipse(p, phi, om):
    c, s = math.cos(phi), math.sin(phi)
    return (p.ax * c, p.ay * s, -p.ax * om * s, p.ay * om * c, -p.ax * om * om * c, -p.ay * om * om * s)


ELLIPSE = Shape("ellipse", ellipse, {"period": 30.0, "ax": 1.2, "ay": 0.8})
NOT_A_LAW = 42


from zentrack.components.backend import Backend, BackendKind
from zentrack.control.laws import PoseIn
from zentrack.control.spec import initial_pose


class ToyRobot(Backend):
    """An ideal unicycle the backend integrates itself; its wheels give ``gain`` × the command."""

    def __init__(self, robot, gain):
        p = initial_pose(robot.spec)
        self.x, self.y, self.th, self.v, self.w = p.x, p.y, p.theta, 0.0, 0.0
        self.T, self.gain, self.k, self.actuated = robot.T, gain, None, 0

    def measure(self, k):
        if self.k is not None:
            dt = (k - self.k) * self.T
            self.x += self.v * math.cos(self.th) * dt
            self.y += self.v * math.sin(self.th) * dt
            self.th += self.w * dt
        self.k = k
        return PoseIn(self.x, self.y, self.th, self.v, self.w)

    def actuate(self, k, v, w):
        self.v, self.w = self.gain * v, self.gain * w
        self.actuated += 1

    def summary(self):
        return {"toy": {"actuated": self.actuated, "gain": self.gain}}


def toy_options(options):
    opts = dict(options or {})
    gain = opts.pop("gain", 1.0)
    if opts:
        raise ValueError(f"{sorted(opts)[0]}: unknown option (toy takes gain)")
    if isinstance(gain, bool) or not isinstance(gain, (int, float)) or not gain > 0:
        raise ValueError(f"gain: must be a number > 0, got {gain!r}")
    return float(gain)


TOY = BackendKind(
    "toy", lambda session, out, robot, gain, log: ToyRobot(robot, gain), toy_options, "ideal unicycle"
)
'''

ENTRY_POINTS = """
[zentrack.laws]
gentle = zt_demo:GENTLE

[zentrack.trajectories]
ellipse = zt_demo:ELLIPSE

[zentrack.backends]
toy = zt_demo:TOY
"""

TOY_SCENARIO = """
name = "toy_robot"
duration = 3.0
timing = "realtime"

[[robots]]
name = "r1"
backend = "toy"
backend_options = {{ gain = {gain} }}
trajectory = {{ shape = "circle" }}
start = {{ offset_x = -0.3, offset_y = 0.2 }}
[[robots.controllers]]
name = "fixed"
law = "fixed"
"""

SCENARIO = """
name = "plugin_demo"
duration = 12.0
timing = "lockstep"

[[robots]]
name = "r1"
trajectory = { shape = "ellipse" }
[[robots.controllers]]
name = "g"
law = "gentle"
params = { k0 = 0.4, k1 = 0.8 }
"""


def install(
    site: Path, entry_points: str = ENTRY_POINTS, module: str = "zt_demo", source: str = PLUGIN
) -> dict[str, str]:
    """The plugin, laid out as pip installs it, in ``site``; the environment that sees it."""
    (site / module).mkdir(parents=True)
    (site / module / "__init__.py").write_text(source)
    dist = module.replace("_", "-")
    info = site / f"{module}-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text(entry_points)
    return {**os.environ, "PYTHONPATH": str(site)}


def test_a_plugin_law_and_trajectory_run_everywhere(procs, rt, tmp_path) -> None:
    env = install(tmp_path / "site")
    sc = rt.write_scenario(tmp_path / "plugin_demo.toml", SCENARIO)
    sim = procs.start(rt.zentrack_argv("simulate", str(sc), "--json"), env=env)
    assert sim.wait(60) == 0, sim.text
    want = json.loads(sim.text)[0]
    assert (want["controller"], want["trajectory"]) == ("g", "ellipse")
    assert math.isfinite(want["iae"]) and want["iae"] > 0
    out = tmp_path / "run"
    lc = procs.start(
        rt.zentrack_argv(
            "launch", str(sc), "--lockstep", "--out", str(out), "--port", str(rt.free_port())
        ),
        env=env,
        log=out / "launch.log",
    )
    assert lc.wait(120) == 0, lc.text[-4000:]
    assert "law gentle" in lc.text or "--law gentle" in lc.text, "the launcher started it"
    an = procs.start(rt.zentrack_argv("analyze", str(out / "run.mcap"), "--json"), env=env)
    assert an.wait(120) == 0, an.text
    got = next(r for r in json.loads(an.text[an.text.index("[") :]) if r["robot"] == "r1")
    for m in ("iae", "ise", "rms", "max", "final", "tv_v", "tv_w"):
        assert abs(got[m] - want[m]) <= 1e-9 * max(1.0, abs(want[m])), (m, got[m], want[m])
    assert got["kx"] == pytest.approx(want["kx"], abs=1e-9), "the plugin's gains in the log"


def test_a_broken_plugin_is_an_error_naming_it(procs, rt, tmp_path) -> None:
    env = install(tmp_path / "site", "[zentrack.laws]\ngentle = zt_demo:NOT_A_LAW\n")
    sc = rt.write_scenario(tmp_path / "plugin_demo.toml", SCENARIO.replace('"ellipse"', '"circle"'))
    sim = procs.start(rt.zentrack_argv("simulate", str(sc)), env=env)
    assert sim.wait(60) == 2, sim.text
    assert "entry point zentrack.laws:gentle (from zt-demo 0.1.0): expected a Law" in sim.text


#: a plugin per group whose entry point names a module that is not installed, and the commands
#: that read that group (each otherwise given good input, and each fails before any run)
BROKEN = {
    "zentrack.laws": (
        "gentle = zt_missing:GENTLE",
        ["simulate", "launch", "sweep", "tune", "replay", "controller --help"],
    ),
    "zentrack.trajectories": (
        "ellipse = zt_missing:ELLIPSE",
        ["simulate", "launch", "sweep", "tune", "replay", "certify", "trajectory --help"],
    ),
    "zentrack.backends": (
        "toy = zt_missing:TOY",
        ["simulate", "launch", "sweep", "tune", "bridge --help"],
    ),
}


def _argv(cmd: str, rt, tmp: Path) -> list[str]:
    built_in = SCENARIO.replace('"ellipse"', '"circle"').replace('"gentle"', '"fixed"')
    sc = rt.write_scenario(tmp / "circle.toml", built_in.replace("k0 = 0.4, k1 = 0.8", ""))
    full = {
        "simulate": ["simulate", str(sc)],
        "launch": ["launch", str(sc), "--out", str(tmp / "launch"), "--port", "1"],
        "sweep": ["sweep", str(rt.DEPLOY / "sweeps" / "adaptive.toml"), "--out", str(tmp / "sw")],
        "tune": ["tune", str(rt.DEPLOY / "tunes" / "fixed_circle.toml"), "--out", str(tmp / "tu")],
        "replay": ["replay", str(rt.REPO / "tests" / "data" / "wire-v1-legacy.mcap")],
        "certify": ["certify", "--paths", "circle", "--", "zentrack", "controller"],
    }
    return rt.zentrack_argv(*full.get(cmd, cmd.split()))


@pytest.mark.parametrize("group", sorted(BROKEN))
def test_a_plugin_that_does_not_load_is_one_line_wherever_its_group_is_read(
    group, rt, tmp_path
) -> None:
    """Every command that reads the group: one line on stderr naming the group, the entry
    point and the package (no field path before it, no traceback), exit 2."""
    line, cmds = BROKEN[group]
    env = install(tmp_path / "site", f"[{group}]\n{line}\n")
    name = line.split(" = ")[0]
    want = (
        f"entry point {group}:{name} = '{line.split(' = ')[1]}' (from zt-demo 0.1.0) does not "
        "load: ModuleNotFoundError: No module named 'zt_missing'"
    )
    running = {}
    for cmd in cmds:
        argv = _argv(cmd, rt, tmp_path)
        running[cmd] = subprocess.Popen(
            argv, env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
    failures = []
    try:
        for cmd, p in running.items():
            _, err = p.communicate(timeout=120)
            prog = f"zentrack {cmd.split()[0]}: "
            if p.returncode != 2 or err.splitlines() != [prog + want]:
                failures.append(f"{cmd}: exit {p.returncode}, stderr:\n{err[-1500:]}")
    finally:
        for p in running.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    assert not failures, "\n".join(failures)


def test_without_the_plugin_its_names_are_unknown(procs, rt, tmp_path) -> None:
    sc = rt.write_scenario(tmp_path / "plugin_demo.toml", SCENARIO)
    sim = procs.start(rt.zentrack_argv("simulate", str(sc)))
    assert sim.wait(60) == 2 and "unknown shape 'ellipse'" in sim.text, sim.text


def test_a_plugin_backend_drives_its_robot(procs, rt, tmp_path) -> None:
    """``backend = "toy"``: the launcher starts ``zentrack bridge toy`` (the robot process with
    the plugin's Backend), options checked by the plugin, every tick measured and actuated."""
    env = install(tmp_path / "site")
    sc = rt.write_scenario(tmp_path / "toy.toml", TOY_SCENARIO.format(gain=0.9))
    out = tmp_path / "run"
    lc = procs.start(
        rt.zentrack_argv("launch", str(sc), "--out", str(out), "--port", str(rt.free_port())),
        env=env,
        log=out / "launch.log",
    )
    assert lc.wait(120) == 0, lc.text[-4000:]
    assert "[r1/bridge]" in lc.text, "the robot ran as the bridge process"
    summaries = json.loads((out / "summaries.json").read_text())
    robot = next(s for s in summaries if s["component"] == "bridge")
    assert robot["completed"] and robot["toy"]["gain"] == 0.9
    log = rt.read_log(out / "run.mcap")
    poses = log.msgs("zentrack/r1/pose")
    applied = log.msgs("zentrack/r1/applied")
    assert len(poses) >= 25 and robot["toy"]["actuated"] == len(applied) > 0
    moved = math.hypot(poses[-1].x - poses[0].x, poses[-1].y - poses[0].y)
    assert moved > 0.1, "the commands moved the toy robot"
    bad = rt.write_scenario(tmp_path / "bad.toml", TOY_SCENARIO.format(gain=-1))
    chk = procs.start(rt.zentrack_argv("simulate", str(bad)), env=env)
    assert chk.wait(60) == 2, chk.text
    assert "robots[0].backend_options.gain: must be a number > 0" in chk.text, chk.text
    unknown = procs.start(rt.zentrack_argv("simulate", str(sc)))  # without the plugin
    assert unknown.wait(60) == 2 and "robots[0].backend: one of" in unknown.text, unknown.text


def _worked_example(rt) -> tuple[str, str, str]:
    """docs/extending.md's worked example as written there: the plugin's module, its entry
    point (as ``entry_points.txt``) and the scenario — its section's three fenced blocks."""
    import re
    import tomllib

    text = (rt.REPO / "docs" / "extending.md").read_text()
    section = text.split("### Worked example", 1)[1].split("\n### ", 1)[0]
    module, entry, scenario = re.findall(r"```(?:python|toml)\n(.*?)```", section, re.S)
    eps = tomllib.loads(entry)["project"]["entry-points"]
    entry_points = "".join(
        f"[{group}]\n" + "".join(f"{k} = {v}\n" for k, v in names.items())
        for group, names in eps.items()
    )
    return module, entry_points, scenario


def test_the_documented_steppable_backend_runs_in_lockstep(procs, rt, tmp_path) -> None:
    """The worked example of docs/extending.md — a backend in one file with a ``plant`` plus
    its entry point — runs in process (``simulate``) and launched in lockstep, the robot in
    the ``zentrack sim`` process stepping the plugin's plant: the two agree (lockstep equals
    simulate for a plugin backend too)."""
    module, entry_points, scenario = _worked_example(rt)
    env = install(tmp_path / "site", entry_points, "zt_lag", module)
    sc = rt.write_scenario(tmp_path / "lag.toml", scenario)
    sim = procs.start(rt.zentrack_argv("simulate", str(sc), "--json"), env=env)
    assert sim.wait(60) == 0, sim.text
    want = json.loads(sim.text)[0]
    out = tmp_path / "run"
    lc = procs.start(
        rt.zentrack_argv(
            "launch", str(sc), "--lockstep", "--out", str(out), "--port", str(rt.free_port())
        ),
        env=env,
    )
    assert lc.wait(120) == 0, lc.text[-4000:]
    summaries = json.loads((out / "summaries.json").read_text())
    robot = next(s for s in summaries if s.get("robot") == "r1" and s["component"] == "sim")
    assert robot["completed"] and robot["timing"] == "lockstep" and robot["lag_tau"] == 0.3
    an = procs.start(rt.zentrack_argv("analyze", str(out / "run.mcap"), "--json"), env=env)
    assert an.wait(120) == 0, an.text
    got = next(r for r in json.loads(an.text[an.text.index("[") :]) if r["robot"] == "r1")
    for m in ("iae", "ise", "rms", "max", "final", "tv_v", "tv_w"):
        assert abs(got[m] - want[m]) <= 1e-9 * max(1.0, abs(want[m])), (m, got[m], want[m])
    ideal = procs.start(rt.zentrack_argv("simulate", str(sc), "--json",
                                         "--set", "robots.0.backend=sim"), env=env)  # fmt: skip
    assert ideal.wait(60) == 0, ideal.text
    assert json.loads(ideal.text)[0]["iae"] != want["iae"], "the lagging plant was stepped"
