"""The process graph as data (deploy/launch/planner.py): what ``plan(scenario, host)`` holds for the
shipped scenarios, ``zentrack launch --plan [--json]``, and that a real launch starts exactly
the planned processes with the planned command lines."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import msgspec
import pytest

from zentrack.components.common import MESH_BATCH_SIZE, MESH_RUNTIME, SessionConfig, zenoh_config
from zentrack.components.robot_process import RobotProcessConfig, config_json, decode_config
from zentrack.config.scenario import Scenario, home, load_scenario, pinned
from zentrack.deploy.launch.planner import (
    ROBOT_KINDS,
    ProcessSpec,
    RunContext,
    launcher_cpus,
    launcher_link,
    plan,
    plan_table,
)
from zentrack.messages.wire import Keys, run_alive

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"

FLEET = """
name = "fleet"
robots_per_process = 2
[defaults]
selected = "fixed"
[[defaults.controllers]]
name = "fixed"
law = "fixed"
[[robots]]
name = "r0"
[[robots]]
name = "r1"
[[robots]]
name = "r2"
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


def robot_config(s: ProcessSpec) -> RobotProcessConfig:
    """A robot process's config: the one argument after ``--config-json``."""
    return decode_config(s.argv[s.argv.index("--config-json") + 1])


def config_of(spec: ProcessSpec) -> dict:
    """A launched component's config: the one ``--config-json JSON`` argument after its kind."""
    assert spec.argv[1] == "--config-json" and len(spec.argv) == 3, spec.argv
    return json.loads(spec.argv[2])


def served(spec: ProcessSpec) -> list[str]:
    """The robots a local spec's process serves, from its command line (its config)."""
    if spec.kind in ("trajectory", "controller"):
        return [r["robot"] for r in config_of(spec)["robots"]]
    return list(robot_config(spec).robots)


def check_plan(sc: Scenario, host: str, specs: list[ProcessSpec]) -> None:
    """What every plan must hold: the router first; one logger, on the logger's host; per robot
    one trajectory, every controller and one robot process, with the wire's keys; a remote
    spec (another host's) has no command line here, a local one starts as its kind."""
    p = sc.prefix
    assert specs[0].kind == "router" and specs[0].host == (host or None) and not specs[0].remote
    assert [s.kind for s in specs].count("router") == 1
    (logger,) = [s for s in specs if s.kind == "logger"]
    assert logger.tokens == (run_alive(p, "logger", "logger"),)
    assert logger.inputs == logger.outputs == () and logger.restart
    assert logger.host == (home(sc, sc.logger_host) if host else None)
    assert logger.remote == (bool(host) and logger.host != host)
    labels = [s.label for s in specs]
    assert len(set(labels)) == len(labels), labels
    for s in specs:
        assert (s.argv == ()) == s.remote, s.label
        if not s.remote:
            assert s.argv[0] == s.kind, s.label
            if s.kind in ROBOT_KINDS:  # one argument: the robot process's whole config
                cfg = robot_config(s)
                assert cfg.component == s.kind, s.label
                assert s.argv[1:] == ((s.kind != "sim") * (cfg.backend,) + (
                    "--config-json", config_json(cfg))), s.label  # fmt: skip
            if s.kind not in ("router", "logger", "view"):
                assert served(s) == list(s.robots), s.label
    for r in sc.robots:
        k = Keys(r.name, p)
        serving = [s for s in specs if r.name in s.robots]
        i = {s.kind: s.robots.index(r.name) for s in serving if s.kind != "controller"}
        (traj,) = [s for s in serving if s.kind == "trajectory"]
        assert traj.outputs[i["trajectory"]] == k.reference
        assert traj.inputs[i["trajectory"]] == (k.pose,)
        assert traj.tokens[i["trajectory"]] == k.alive("trajectory", r.name)
        assert traj.host == (home(sc, r.trajectory_host) if host else None)
        (robot,) = [s for s in serving if s.kind in ROBOT_KINDS]
        assert robot.outputs[i[robot.kind]] == k.pose and robot.inputs == ()
        assert robot.tokens[i[robot.kind]] == k.alive(robot.kind, r.name)
        assert robot.host == (home(sc, r.host) if host else None)
        ctrls = {s.label.split("/")[1]: s for s in serving if s.kind == "controller"}
        assert sorted(ctrls) == sorted(c.name for c in r.controllers), r.name
        for c in r.controllers:
            s = ctrls[c.name]
            j = s.robots.index(r.name)
            assert s.outputs[j] == k.cmd(c.name)
            assert s.inputs[j] == (k.pose, k.reference)
            assert s.tokens[j] == k.alive_controller(c.name)
            assert s.start_at == c.start_at and s.restart == c.restart
            assert s.host == (home(sc, c.host) if host else None)
            if s.start_at is None and not robot.remote:  # the robot waits for it
                assert s.tokens[j] in robot_config(robot).wait_for
            if not s.remote:
                cfg = config_of(s)
                assert cfg["name"] == c.name
                assert cfg["robots"][j]["law"] == c.law


@pytest.mark.parametrize("name", ["paper_circle", "hotswap"])
def test_plan_of_one_host_scenarios(name: str) -> None:
    sc = load_scenario(DEPLOY / f"{name}.toml")
    specs = plan(sc, "")
    check_plan(sc, "", specs)
    assert all(s.host is None and not s.remote for s in specs)
    n_ctrl = sum(len(r.controllers) for r in sc.robots)
    kinds = [s.kind for s in specs]
    assert kinds.count("controller") == n_ctrl and kinds.count("sim") == len(sc.robots)


def test_plan_of_hotswap_expects_its_switches_in_lockstep() -> None:
    """hotswap.toml is realtime (no --expect-selects); in lockstep the sim expects both."""
    sc = load_scenario(DEPLOY / "hotswap.toml")
    (sim,) = [s for s in plan(sc, "") if s.kind == "sim"]
    assert robot_config(sim).expect_selects == {}
    sc = load_scenario(DEPLOY / "hotswap.toml", ["timing=lockstep"])
    (sim,) = [s for s in plan(sc, "") if s.kind == "sim"]
    assert robot_config(sim).expect_selects == {"r1": 2}


def test_plan_across_two_hosts() -> None:
    """Each host plans every process of the run; each process is local on exactly one host
    (the logger on ``ws`` only), and the robot host's router dials nobody, ws dials it."""
    sc = load_scenario(DEPLOY / "two_hosts.toml")
    plans = {h: plan(sc, h) for h in sc.hosts}
    for h, specs in plans.items():
        check_plan(sc, h, specs)
    assert [s.label for s in plans["robot"]] == [s.label for s in plans["ws"]]
    local = {h: {s.label for s in specs if not s.remote and s.kind != "router"}
             for h, specs in plans.items()}  # fmt: skip
    assert not local["robot"] & local["ws"]
    assert local["robot"] | local["ws"] == {s.label for s in plans["ws"]} - {"router"}
    assert "logger" in local["ws"] and "logger" not in local["robot"]
    assert local["robot"] == {"r1/sim", "r1/fl"}
    robot_router, ws_router = plans["robot"][0].argv, plans["ws"][0].argv
    assert "--connect" not in robot_router
    assert ws_router[ws_router.index("--connect") + 1] == sc.hosts["robot"].listen[0]


def test_plan_of_a_fleet(tmp_path: Path) -> None:
    """``robots_per_process = 2``: r0+r1 share processes, r2 and late share theirs; the
    controller started mid-run is a process of its own, which no robot waits for."""
    path = tmp_path / "fleet.toml"
    path.write_text(FLEET)
    sc = load_scenario(path)
    specs = plan(sc, "")
    check_plan(sc, "", specs)
    assert [s.label for s in specs if s.kind == "sim"] == ["r0+1/sim", "r2+1/sim"]
    (late_mit,) = [s for s in specs if s.start_at is not None]
    assert late_mit.label == "late/mit" and late_mit.robots == ("late",)
    assert all(late_mit.tokens[0] not in s.argv for s in specs)


def session_of(spec: ProcessSpec) -> dict:
    """The session of a launched child (the config JSON after ``--config-json``)."""
    return json.loads(spec.argv[spec.argv.index("--config-json") + 1])["session"]


def test_peer_links_mesh_each_group_with_the_logger(tmp_path: Path) -> None:
    """Peer links: every child but the router is a peer on a socket of its own in the links
    folder, linked to the launcher's, the logger and to each process of its group started before it (a
    mid-run start to all of them); no link between two groups; every one still connects to
    the router (the launcher and tools).  Without the folder: clients of the router only."""
    path = tmp_path / "fleet.toml"
    path.write_text(FLEET)
    sc = load_scenario(path)
    links = "/tmp/zentrack-links-abcdefgh"
    specs = [s for s in plan(sc, "", RunContext(endpoint="tcp/127.0.0.1:7", links=links))
             if s.kind != "router"]  # fmt: skip
    sessions = {s.label: session_of(s) for s in specs}
    socks = {label: ss["listen"][0] for label, ss in sessions.items()}
    assert len(set(socks.values())) == len(socks), "one socket each"
    assert all(v.startswith(f"unixsock-stream/{links}/") and len(v) < 100 for v in socks.values())
    assert all(ss["mode"] == "peer" and ss["connect"] == ["tcp/127.0.0.1:7"]
               for ss in sessions.values())  # fmt: skip
    launcher, logger = launcher_link(links), socks["logger"]
    assert sessions["logger"]["peers"] == [launcher]
    groups = [["r0+1/trajectory", "r0+1/fixed", "r0+1/sim"],
              ["r2+1/trajectory", "r2+1/fixed", "r2+1/sim", "late/mit"]]  # fmt: skip
    for g in groups:
        for i, label in enumerate(g):
            assert sessions[label]["peers"] == [launcher, logger, *(socks[x] for x in g[:i])]
    assert all(s.start_at is None for s in specs if s.label != "late/mit")
    assert all(ss["runtime"] == MESH_RUNTIME for ss in sessions.values())
    plain = [s for s in plan(sc, "") if s.kind != "router"]
    assert all(session_of(s) == {"mode": "client", "connect": ["tcp/127.0.0.1:PORT"]}
               for s in plain)  # fmt: skip


def test_a_mesh_members_zenoh_config_links_only_what_it_is_given() -> None:
    """A session with peer links: gossip and scouting's wait off, and its links' batches
    MESH_BATCH_SIZE (a process holds batches per link: memory); a session outside a mesh keeps
    Zenoh's defaults."""
    mesh = zenoh_config(SessionConfig(mode="peer", connect=("tcp/127.0.0.1:7",), peers=()))
    plain = zenoh_config(SessionConfig(connect=("tcp/127.0.0.1:7",)))
    assert json.loads(mesh.get_json("scouting/gossip/enabled")) is False
    assert json.loads(mesh.get_json("scouting/delay")) == 0
    assert json.loads(mesh.get_json("transport/link/tx/batch_size")) == MESH_BATCH_SIZE
    assert json.loads(plain.get_json("transport/link/tx/batch_size")) > MESH_BATCH_SIZE
    assert json.loads(plain.get_json("scouting/gossip/enabled")) is not False


_THREADS = """
import os, sys, zenoh
from zentrack.components.common import MESH_RUNTIME, SessionConfig, zenoh_config
sock = sys.argv[1]
a = zenoh.open(zenoh_config(SessionConfig(mode="peer", listen=(sock,), peers=(),
                                          runtime=MESH_RUNTIME)))
b = zenoh.open(zenoh_config(SessionConfig(mode="peer", peers=(sock,))))
got = []
sub = a.declare_subscriber("t/**", got.append)
pub = b.declare_publisher("t/x")
while not pub.matching_status.matching:  # the link and the subscription are up (bounded: the
    pass                                 # test's timeout)
pub.put(b"1")
while not got:
    pass
names = sorted(open(f"/proc/self/task/{t}/comm").read().strip() for t in os.listdir("/proc/self/task"))
print(os.environ["ZENOH_RUNTIME"], "|", " ".join(names))
b.close(); a.close()
"""


@pytest.mark.parametrize("preset", [None, "(rx: (worker_threads: 1))"])
def test_a_mesh_member_runs_zenohs_tasks_on_one_thread_unless_told_otherwise(
    tmp_path: Path, preset: str | None
) -> None:
    """A real process with ``runtime`` (the planner gives MESH_RUNTIME to every peer-link
    child) has no ``rx``/``tx`` threads of Zenoh's once linked; a ZENOH_RUNTIME the user set
    wins (here: one rx thread of its own)."""
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    if preset:
        env["ZENOH_RUNTIME"] = preset
    out = subprocess.run([sys.executable, "-c", _THREADS, f"unixsock-stream/{tmp_path}/a.sock"],
                         env=env, capture_output=True, text=True, timeout=60)  # fmt: skip
    assert out.returncode == 0, out.stderr
    runtime, _, threads = out.stdout.strip().partition(" | ")
    names = threads.split()
    assert runtime == (preset or MESH_RUNTIME)
    if preset:
        assert "rx-0" in names and "rx-1" not in names, names
    else:
        assert not [n for n in names if n.startswith(("rx-", "tx-"))], names
        assert "net-0" in names


def test_launch_plan_prints_the_graph(tmp_path: Path, rt) -> None:
    """``--plan``: the table (every label, its token and keys), ``--plan --json``: the specs,
    the same as the planner's; exit 0 and nothing written."""
    scenario = DEPLOY / "paper_circle.toml"
    sc = load_scenario(scenario)
    run = subprocess.run(rt.zentrack_argv("launch", str(scenario), "--plan"), cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert lines[0].startswith("scenario paper_circle, lockstep: 11 processes")
    assert lines[1].split()[:4] == ["label", "kind", "host", "token"]
    rows = {ln.split()[0]: ln for ln in lines[2:] if not ln.startswith("links:")}
    expected = plan(sc, "", RunContext(links="LINKS"))
    assert list(rows) == [s.label for s in expected]
    assert lines[-1].startswith("links: peer"), "a lockstep run links its processes directly"
    assert "paper/pose,paper/reference -> paper/cmd/paper" in rows["paper/paper"]
    assert "paper/alive/sim/paper" in rows["paper/sim"]
    run = subprocess.run(rt.zentrack_argv("launch", str(scenario), "--plan", "--json", "--port", "7999"),
                         cwd=tmp_path, capture_output=True, text=True, timeout=60)  # fmt: skip
    assert run.returncode == 0, run.stderr
    got = msgspec.json.decode(run.stdout, type=list[ProcessSpec])
    placed = os.cpu_count() or 1  # a lockstep run on one host: placed on this host's CPUs
    assert got == plan(sc, "", RunContext(endpoint="tcp/127.0.0.1:7999", links="LINKS",
                                          cpus=placed))  # fmt: skip
    assert json.loads(run.stdout)[0]["kind"] == "router"
    assert list(tmp_path.iterdir()) == []  # no run folder
    run = subprocess.run(rt.zentrack_argv("launch", str(scenario), "--json"), cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert run.returncode == 2 and len(run.stderr.splitlines()) == 1, run.stderr


STARTED = re.compile(r"^\[launch\] started (\S+) \(pid \d+(?: on CPU [\d,]+)?\): zentrack (.*)$")
CPUS = re.compile(r"^\[launch\] started (\S+) \(pid \d+ on CPU ([\d,]+)\)")


PEER_LINKS = re.compile(r"peer links: the run's processes link directly \((\S+)\)")


@pytest.mark.integration
@pytest.mark.parametrize("links", ["auto", "router"])
def test_launch_starts_the_plan(launch, tmp_path: Path, links: str) -> None:
    """A real (short, lockstep) launch starts each planned process once, with the planned
    command line — with peer links (a lockstep run's default) each on its socket, linked to
    the ones started before it, the folder removed at the end — and its result lists exactly
    the planned children."""
    scenario = DEPLOY / "paper_circle.toml"
    lc = launch(scenario, "--set", "duration=2", "--links", links)
    rc = lc.child.wait(120)
    assert rc == 0, lc.child.text[-4000:]
    sc = load_scenario(scenario, ["duration=2", f"links={links}"])
    text = (lc.out / "launch.log").read_text()
    found = PEER_LINKS.search(text)
    assert (found is not None) == (links == "auto")
    folder = found.group(1) if found else None
    assert folder is None or not Path(folder).exists(), "the sockets' folder is removed"
    cpus = os.cpu_count() or 1  # a lockstep run on one host (pin_cpus auto): placed
    specs = plan(sc, "", RunContext(lc.out, lc.endpoint, links=folder, cpus=cpus))
    placed = {m.group(1): tuple(map(int, m.group(2).split(","))) for ln in text.splitlines()
              if (m := CPUS.match(ln))}  # fmt: skip
    assert placed == {s.label: s.cpus for s in specs if s.cpus}
    assert bool(placed) == (cpus >= 2)
    modes = {json.loads(s.argv[-1])["session"]["mode"] for s in specs
             if s.kind != "router"}  # fmt: skip
    assert modes == ({"peer"} if folder else {"client"})
    started = [m.groups() for ln in text.splitlines() if (m := STARTED.match(ln))]
    # started in phases (router, logger, workers, robots), each planned process once
    assert sorted(started) == sorted((s.label, " ".join(s.argv)) for s in specs)
    result = json.loads((lc.out / "result.json").read_text())
    got = [(c["label"], c["kind"], c["host"], c["remote"], tuple(c["robots"]))
           for c in result["children"]]  # fmt: skip
    assert sorted(got) == sorted((s.label, s.kind, s.host, s.remote, s.robots) for s in specs)


def test_runtime_page_shows_the_current_plan() -> None:
    """docs/runtime.md shows ``zentrack launch deploy/paper_circle.toml --plan`` as it is."""
    sc = load_scenario(DEPLOY / "paper_circle.toml")
    page = (DEPLOY.parent / "docs" / "runtime.md").read_text()
    assert plan_table(plan(sc, ""), sc.prefix) + "\n```" in page


def test_a_plan_piped_into_a_reader_that_stops_early_is_no_error(tmp_path: Path) -> None:
    """``zentrack launch X --plan | head -n 1``: the closed pipe ends it quietly, exit 0
    (it printed 'zentrack launch: [Errno 32] Broken pipe' and exited 2).  400 robots: a plan
    larger than the pipe's buffer, so the write meets the closed pipe."""
    robots = "".join(
        f'[[robots]]\nname = "r{i}"\n[[robots.controllers]]\nname = "c"\nlaw = "fixed"\n'
        for i in range(400)
    )
    (tmp_path / "fleet.toml").write_text(f'name = "fleet"\n{robots}')
    cmd = (f"{sys.executable} -m zentrack launch {tmp_path / 'fleet.toml'} --plan"
           " | head -n 1; exit ${PIPESTATUS[0]}")  # fmt: skip
    p = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=60)
    assert p.stdout.startswith("scenario fleet, lockstep: 1202 processes"), p.stdout[:200]
    assert (p.returncode, p.stderr) == (0, ""), (p.returncode, p.stderr[-500:])



def test_placement_keeps_each_tick_on_one_cpu(tmp_path: Path) -> None:
    """``pin_cpus`` auto (a lockstep run on one host): each robot group's robot process and
    controllers on one CPU, groups round-robin; with one group every other process (and the
    launcher) on the other CPUs, with several anywhere; fewer than 2 CPUs, a realtime run, a
    run across hosts or ``pin_cpus = "off"``: no placement."""
    one = load_scenario(DEPLOY / "paper_circle.toml", ["robots_per_process=3"])
    specs = plan(one, "", RunContext(cpus=2))
    tick = {s.label: s.cpus for s in specs if s.kind in ("sim", "controller")}
    assert tick and set(tick.values()) == {(0,)}, tick
    assert {s.cpus for s in specs if s.kind not in ("sim", "controller")} == {(1,)}
    assert launcher_cpus(specs) == (1,)
    three = plan(load_scenario(DEPLOY / "paper_circle.toml"), "", RunContext(cpus=2))
    by_robot = {s.robots: s.cpus for s in three if s.kind in ("sim", "controller")}
    assert by_robot == {("fixed",): (0,), ("paper",): (1,), ("fl",): (0,)}
    assert all(s.cpus == () for s in three if s.kind not in ("sim", "controller"))
    assert launcher_cpus(three) == ()
    assert all(s.cpus == () for s in plan(one, "", RunContext(cpus=1)))
    circle = DEPLOY / "paper_circle.toml"
    assert pinned(load_scenario(circle))
    assert not pinned(load_scenario(circle, ["timing=realtime"]))
    assert not pinned(load_scenario(circle, ["pin_cpus=off"]))
    assert not pinned(load_scenario(DEPLOY / "two_hosts.toml"))
