"""``zentrack echo`` / ``hz`` / ``top``: the introspection of a live run.

Pure (``zentrack.analysis.live``, made-up times and messages): short keys resolve through the
wire contract; a message prints as one line or one JSON object, a malformed one as its
reason; periods come from consecutive seqs' stamps (a missed tick is a gap, not a long
period); a command is paired with the pose its ``pose_seq`` names; components join the
launcher's ``result.json`` with the tokens seen; ``/proc`` texts parse (a command name with
spaces and parentheses); the tools are read-only (no publisher, no token, no put).

Through processes: a realtime launched run, observed by ``echo --json --count 5``, ``hz
--count 20`` and ``top --once --run DIR`` — each exits 0 on its own, echo shows every pose the
robot published (the log says which) with seqs one apart, hz's stamp period is the run's
``T``, top lists every child of the run as alive and each key under its publisher; and an
echo against a bare router prints a malformed sample, a valid one, and exits 0 on SIGINT.
"""

from __future__ import annotations

import ast
import json
import os
import re
import signal
import threading
from pathlib import Path
from typing import Any

import msgpack
import pytest

from zentrack.analysis.live import (
    KeyStats,
    Observer,
    decode_sample,
    format_message,
    format_rate,
    message_json,
    resolve_key,
    short_key,
)
from zentrack.analysis.top import (
    ProcSample,
    alive_cell,
    components,
    components_of_result,
    cpu_percent,
    parse_stat,
    parse_status,
    top_rows,
    top_table,
)
from zentrack.messages.wire import (
    AliveKey,
    ControllerState,
    Event,
    Keys,
    Pose,
    Select,
    Twist,
    WireError,
    alive_all,
    encode,
    parse_alive,
    parse_key,
    run_alive,
    run_alive_all,
)

ROOT = Path(__file__).resolve().parents[1]
K = Keys("r1")
T = 0.1


def pose(seq: int, stamp: float | None = None) -> bytes:
    st = seq * T if stamp is None else stamp
    return encode(Pose(stamp=st, seq=seq, x=1.0, y=2.0, theta=0.5, v=0.3, w=0.1))


def twist(seq: int, pose_seq: int, c: str = "a") -> bytes:
    return encode(Twist(stamp=pose_seq * T, seq=seq, v=0.2, w=0.1, controller=c, pose_seq=pose_seq))


# -- keys and messages -------------------------------------------------------------------------


def test_short_forms_resolve_through_the_wire_contract() -> None:
    assert resolve_key("r1/pose") == K.pose
    assert resolve_key("r1/cmd/a") == K.cmd("a")
    assert resolve_key("r1/cmd") == resolve_key("r1/cmd/*") == K.cmd_any
    assert resolve_key("r1/state") == K.state_any
    assert resolve_key("r1/event", "p/q") == Keys("r1", "p/q").event
    assert resolve_key("*/pose") == "zentrack/*/pose"
    assert resolve_key("zentrack/*/cmd/*") == "zentrack/*/cmd/*"  # a full expression: as given
    assert resolve_key("/r1/applied/") == K.applied
    for bad in ("r1", "r1/bogus", "r1/pose/x", "r 1/pose", "r1/cmd/a/b", "*/event"):
        with pytest.raises(WireError):
            resolve_key(bad)
    assert short_key(K.cmd("a")) == "r1/cmd/a" and short_key("other/x") == "other/x"


def test_tokens_parse_and_run_level_ones_have_their_own_expression() -> None:
    assert parse_alive(K.alive_controller("a")) == AliveKey("r1", "controller", "a")
    assert parse_alive(run_alive("zentrack", "logger", "logger")) == AliveKey(
        None, "logger", "logger"
    )
    assert run_alive_all() == "zentrack/@run/alive/**" != alive_all()
    for bad in (K.pose, "zentrack/r1/alive/controller", "other/r1/alive/sim/r1"):
        with pytest.raises(WireError):
            parse_alive(bad)


def test_a_message_prints_as_one_line_or_one_json_object() -> None:
    msg = Pose(stamp=0.3, seq=3, x=1.0, y=2.0, theta=0.5, v=0.3, w=0.1)
    assert format_message(K.pose, msg) == (
        "r1/pose Pose seq=3 stamp=0.3 x=1 y=2 theta=0.5 v=0.3 w=0.1"
    )
    st = ControllerState(
        stamp=0.1, seq=1, controller="a", ex=0.0, ey=0.0, kx=1.0, ky=1.0, extra={"g": 2.0}
    )
    assert format_message(K.state("a"), st).endswith('extra={"g":2.0}')
    doc = json.loads(message_json(K.pose, msg))
    assert doc == {"key": K.pose, "type": "Pose", "msg": msg.to_dict()}


def test_malformed_samples_give_their_reason_and_never_raise() -> None:
    bad_x = msgpack.packb({"stamp": 0.0, "seq": 0, "x": "no", "y": 0, "theta": 0, "v": 0, "w": 0})
    assert decode_sample(K.pose, bad_x) == "Pose.x: expected a number, got str"
    assert "not valid msgpack" in str(decode_sample(K.pose, b"\xc1"))
    assert "unknown topic" in str(decode_sample("zentrack/r1/nope", pose(0)))
    pk, msg = decode_sample(K.cmd("a"), twist(0, 0))  # type: ignore[misc]
    assert pk == parse_key(K.cmd("a")) and isinstance(msg, Twist)


# -- rates ---------------------------------------------------------------------------------------


def test_periods_come_from_consecutive_stamps_and_gaps_are_counted() -> None:
    s = KeyStats(window=100)
    for i, seq in enumerate([0, 1, 2, 5, 6, 7]):  # ticks 3 and 4 missed
        s.add(10.0 + 0.1 * i + (0.03 if i == 2 else 0.0), seq, seq * T)
    s.bad()
    r = s.report()
    assert (r.count, r.gaps, r.resets, r.malformed, r.periods) == (6, 2, 0, 1, 4)
    assert r.period_mean == pytest.approx(T) and r.period_min == pytest.approx(T)
    assert r.period_max == pytest.approx(T) and r.period_std == pytest.approx(0.0, abs=1e-12)
    assert r.stamp_hz == pytest.approx(10.0)
    assert r.rate == pytest.approx(5 / 0.5)  # receive times: 6 messages over 0.5 s
    s.add(11.0, 0, 0.0)  # a restarted publisher counts from 0 again
    assert s.report().resets == 1
    line = format_rate(K.pose, s.report())
    assert line.startswith("r1/pose: rate ") and "stamp period mean 0.1000 s" in line
    assert "gaps 2 resets 1 malformed 1" in line


def test_the_window_keeps_the_last_messages_only() -> None:
    s = KeyStats(window=3)
    for seq in range(10):
        s.add(seq * 1.0, seq, seq * (T if seq < 6 else 2 * T))
    r = s.report()
    assert r.count == 10 and r.periods == 3 and r.period_mean == pytest.approx(2 * T)
    assert r.rate == pytest.approx(1.0)
    assert KeyStats().report().rate is None and KeyStats().report().period_mean is None


# -- what top sees ------------------------------------------------------------------------------


def test_commands_pair_with_the_pose_their_pose_seq_names() -> None:
    obs = Observer()
    obs.sample(K.pose, pose(7), 1.000)
    obs.sample(K.pose, pose(8), 1.100)
    obs.sample(K.cmd("a"), twist(0, 7), 1.004)  # answers pose 7
    obs.sample(K.cmd("a"), twist(1, 8), 1.109)
    obs.sample(K.cmd("b"), twist(0, 99), 1.2)  # no such pose seen: no latency
    obs.sample(Keys("r2").cmd("a"), twist(0, 8), 1.2)  # another robot's poses: not these
    assert obs.latency[K.cmd("a")] == pytest.approx([0.004, 0.009])
    assert K.cmd("b") not in obs.latency and Keys("r2").cmd("a") not in obs.latency
    obs.sample(K.pose, b"garbage", 1.3)
    obs.sample("zentrack/r1/alive/x/y", b"", 1.3)  # no data key
    assert obs.stats[K.pose].malformed == 1 and obs.stray == 1
    ev = Event(stamp=1.0, seq=0, kind="deadman", detail="", source="sim/r1")
    obs.sample(K.event, encode(ev), 1.3)
    obs.interval()
    assert obs.latency == {} and obs.stats[K.pose].report().count == 0
    assert obs.events[("r1", "sim/r1", "deadman")] == 1, "events are counted since the start"
    obs.sample(K.pose, pose(10), 1.5)
    assert obs.stats[K.pose].report().gaps == 1, "seqs are followed across intervals"


RESULT = {
    "status": "running",
    "children": [
        {
            "label": "router",
            "kind": "router",
            "robot": None,
            "robots": [],
            "pid": 100,
            "restarts": 0,
        },
        {
            "label": "logger",
            "kind": "logger",
            "robot": None,
            "robots": [],
            "pid": 101,
            "restarts": 1,
        },
        {
            "label": "r1+1/trajectory",
            "kind": "trajectory",
            "robot": "r1",
            "robots": ["r1", "r2"],
            "pid": 102,
            "restarts": 0,
        },
        {
            "label": "r1+1/a",
            "kind": "controller",
            "robot": "r1",
            "robots": ["r1", "r2"],
            "pid": 103,
            "restarts": 0,
        },
        {
            "label": "r1+1/sim",
            "kind": "sim",
            "robot": "r1",
            "robots": ["r1", "r2"],
            "pid": 104,
            "restarts": 2,
        },
        {
            "label": "r3/sim",
            "kind": "sim",
            "robot": "r3",
            "robots": ["r3"],
            "pid": None,
            "remote": True,
            "restarts": 0,
        },
        {
            "label": "r1+1/sim",
            "kind": "sim",
            "robot": "r1",
            "robots": ["r1", "r2"],
            "pid": 105,
            "restarts": 3,
        },
        "not a child",
    ],
}


def tokens_of_a_run() -> list[AliveKey]:
    keys = [
        run_alive("zentrack", "logger", "logger"),
        run_alive("zentrack", "launcher", "launcher"),
        *(Keys(r).alive("trajectory", r) for r in ("r1", "r2")),
        *(Keys(r).alive_controller("a") for r in ("r1", "r2")),
        Keys("r1").alive("sim", "r1"),  # r2's is missing
        Keys("r9").alive_controller("x"),  # a component no child claims
    ]
    return [parse_alive(k) for k in keys]


def test_components_join_the_run_folder_with_the_tokens() -> None:
    children = components_of_result(RESULT)
    assert [c.label for c in children] == [
        "router", "logger", "r1+1/trajectory", "r1+1/a", "r1+1/sim", "r3/sim",
    ]  # fmt: skip
    sim = children[4]
    assert (sim.pid, sim.restarts, sim.robots) == (105, 3, ("r1", "r2")), "the last record wins"
    assert children[5].pid is None, "a remote child has no pid here"
    comps = components(children, tokens_of_a_run())
    by = {c.label: c for c in comps}
    assert list(by) == [c.label for c in children] + ["launcher", "r9/x"]
    running = ProcSample("S", 10, 1000)
    alive = {c.label: alive_cell(c, running if c.pid else None) for c in comps}
    assert alive == {
        "router": "yes",
        "logger": "yes",
        "r1+1/trajectory": "yes",
        "r1+1/a": "yes",
        "r1+1/sim": "1/2",
        "r3/sim": "no",
        "launcher": "yes",
        "r9/x": "yes",
    }
    assert alive_cell(by["router"], ProcSample("Z", 10, None)) == "no"
    assert alive_cell(by["router"], None) == "no", "a pid without a process"


def test_top_puts_each_key_under_its_publisher() -> None:
    comps = components(components_of_result(RESULT), tokens_of_a_run())
    obs = Observer()
    for k in range(5):
        t = k * T
        for r in ("r1", "r2"):
            obs.sample(Keys(r).pose, pose(k), t)
            obs.sample(Keys(r).reference, b"\x80", t)  # malformed: counted on its key
            obs.sample(Keys(r).cmd("a"), twist(k, k), t + 0.002)
        obs.sample(Keys("r9").cmd("x"), twist(k, k), t)
        obs.sample(K.select, encode(Select(stamp=t, seq=k, controller="a")), t)
    ev = Event(stamp=0.4, seq=0, kind="restarted", detail="r1/a", source="launcher/launcher")
    obs.sample(K.event, encode(ev), 0.4)
    rows = top_rows(comps, obs, 0.5, {}, {c.label: "yes" for c in comps})
    keys = {r["label"]: [k["key"] for k in r["keys"]] for r in rows}
    assert keys["r1+1/sim"] == [Keys("r1").event, Keys("r1").pose, Keys("r2").pose]
    assert keys["r1+1/a"] == [Keys("r1").cmd("a"), Keys("r2").cmd("a")]
    assert keys["r9/x"] == [Keys("r9").cmd("x")]
    assert keys["(other)"] == [K.select], "a select is the operator's"
    [launcher] = [r for r in rows if r["label"] == "launcher"]
    assert launcher["events"] == {"restarted": 1}
    [ctl] = [r for r in rows if r["label"] == "r1+1/a"]
    k0 = ctl["keys"][0]
    assert k0["hz"] == pytest.approx(10.0) and k0["stamp_hz"] == pytest.approx(10.0)
    assert k0["latency_ms"]["median"] == pytest.approx(2.0)
    [traj] = [r for r in rows if r["label"] == "r1+1/trajectory"]
    assert [k["malformed"] for k in traj["keys"]] == [5, 5]
    table = top_table(rows)
    lines = table.splitlines()
    assert lines[0].split()[:3] == ["component", "alive", "key"]
    assert any(
        re.match(r"r1\+1/a\s+yes\s+r1/cmd/a\s+10\.0\s+10\.0\s+0\s+0\s+2\.0 / 2\.0", x)
        for x in lines
    )
    assert any(re.match(r"\s+r2/cmd/a\s", x) for x in lines), "a further key: its own line"


def test_proc_texts_parse() -> None:
    stat = "4242 (zen (track) x) S 1 4242 4242 0 -1 4194560 500 0 0 0 150 25 0 0 20 0 9 0 77 0"
    assert parse_stat(stat) == ("S", 175)
    status = "Name:\tpython\nState:\tS (sleeping)\nVmPeak:\t  999 kB\nVmRSS:\t   35120 kB\n"
    assert parse_status(status) == 35120 and parse_status("Name:\tz\nState:\tZ\n") is None
    a, b = ProcSample("S", 100, 1), ProcSample("S", 150, 1)
    assert cpu_percent(a, b, 2.0, 100) == pytest.approx(25.0)
    assert cpu_percent(b, a, 2.0, 100) is None, "another process behind the pid"
    mine = Path(f"/proc/{os.getpid()}")
    if mine.is_dir():  # this very process, read as top reads its children
        state, ticks = parse_stat((mine / "stat").read_text())
        assert state in "RS" and ticks >= 0
        assert (parse_status((mine / "status").read_text()) or 0) > 0


def test_the_introspection_is_read_only() -> None:
    """No publisher, no token, no put: an observer changes nothing a run does."""
    for path in (
        ROOT / "deploy" / "tools" / "introspect.py",
        ROOT / "analysis" / "live.py",
        ROOT / "analysis" / "top.py",
    ):
        calls = {
            n.func.attr
            for n in ast.walk(ast.parse(path.read_text()))
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
        }
        assert not calls & {"declare_publisher", "declare_token", "put", "delete"}, path


def test_the_commands_are_dispatched() -> None:
    from zentrack.deploy import cli
    from zentrack.deploy.tools import introspect

    for cmd, fn in (("echo", "echo_main"), ("hz", "hz_main"), ("top", "top_main")):
        assert cli.COMMANDS[cmd][0] == f"zentrack.deploy.tools.introspect:{fn}"
        assert callable(getattr(introspect, fn))
    assert "echo" in cli.usage()
    with pytest.raises(SystemExit, match="^2$"):  # a bad key: exit 2 before any session
        cli.main(["echo", "r1/nope"])


# -- through processes -------------------------------------------------------------------------

SCENARIO = """
name = "introspect"
duration = 300.0
timing = "realtime"

[[robots]]
name = "r1"
selected = "a"
trajectory = { shape = "circle" }
[[robots.controllers]]
name = "a"
law = "fixed"
params = { kx = 1.0, ky = 1.0 }
[[robots.controllers]]
name = "b"
law = "fixed"
params = { kx = 2.0, ky = 2.0 }
"""


def run_tool(procs: Any, rt: Any, *argv: str, timeout: float = 90) -> list[str]:
    """Run a zentrack command to its own end: exit 0, its output lines."""
    c = procs.start(rt.zentrack_argv(*argv))
    rc = c.wait(timeout)
    assert rc == 0, f"{argv} exited {rc}:\n{c.text[-3000:]}"
    return c.text.splitlines()


@pytest.mark.integration
def test_echo_hz_and_top_against_a_live_run(launch, procs, rt, tmp_path) -> None:
    path = rt.write_scenario(tmp_path / "introspect.toml", SCENARIO)
    lc = launch(path)
    lc.child.wait_line(lambda x: "go: 1 robots running" in x, 120)  # result.json is written
    ep = lc.endpoint
    try:
        out = run_tool(procs, rt, "echo", "r1/pose", "--json", "--count", "5", "--connect", ep)
        docs = [json.loads(x) for x in out if x.startswith("{")]
        assert len(docs) == 5 and {d["key"] for d in docs} == {K.pose}
        assert {d["type"] for d in docs} == {"Pose"}
        seqs = [d["msg"]["seq"] for d in docs]
        assert all(d["msg"]["stamp"] == pytest.approx(d["msg"]["seq"] * T) for d in docs)
        assert "zentrack echo: 5 messages, 0 malformed" in out

        out = run_tool(procs, rt, "hz", "r1/pose", "--count", "20", "--connect", ep)
        last = [x for x in out if x.startswith("r1/pose: rate")][-1]
        print(last)  # the wall-clock rate: printed, never judged
        m = re.search(
            r"\(wall, (\d+) msgs\) \| stamp period mean (\S+) s min (\S+) max (\S+)", last
        )
        assert m, last
        assert int(m.group(1)) == 20
        assert [float(x) for x in m.groups()[1:]] == [T, T, T], "the period of the stamps is T"

        out = run_tool(procs, rt, "top", "--once", "--run", str(lc.out), "--connect", ep)
        print("\n".join(out))
        result = json.loads((lc.out / "result.json").read_text())
        labels = {c["label"] for c in result["children"]}
        assert labels == {"router", "logger", "r1/trajectory", "r1/a", "r1/b", "r1/sim"}
        start = next(i for i, x in enumerate(out) if x.startswith("component"))
        table = [x for x in out[start + 2 :] if x.strip() and not x.startswith("zentrack")]
        rows: dict[str, list[str]] = {}  # component -> the keys listed under it
        alive: dict[str, str] = {}
        current = ""
        for line in table:
            cells = line.split()
            if not line.startswith(" "):
                current = cells[0]
                alive[current] = cells[1]
                cells = cells[2:]
            if cells and "/" in cells[0]:
                rows.setdefault(current, []).append(cells[0])
        assert {lab: alive.get(lab) for lab in labels} == dict.fromkeys(labels, "yes")
        assert alive.get("launcher") == "yes", "the launcher's go token"
        assert (
            {"r1/applied", "r1/pose"}
            <= set(rows["r1/sim"])
            <= {
                "r1/applied",
                "r1/pose",
                "r1/event",
            }
        )
        assert rows["r1/a"] == ["r1/cmd/a", "r1/state/a"] and rows["r1/b"] == [
            "r1/cmd/b",
            "r1/state/b",
        ]
        assert rows["r1/trajectory"] == ["r1/reference"]
        [pose_line] = [x for x in table if re.search(r"\sr1/pose\s", x)]
        hz_cells = pose_line.split()[pose_line.split().index("r1/pose") + 1 :]
        assert hz_cells[1] == f"{1 / T:.1f}", f"stamp Hz of the poses is 1/T: {pose_line}"
    finally:
        os.killpg(lc.child.proc.pid, signal.SIGTERM)
        lc.child.wait(90)
    # echo showed every pose the robot published in that span, in order: seqs one apart but
    # where the robot itself skipped a tick (a missed deadline, which the log shows too)
    logged = [p.seq for p in rt.read_log(lc.mcap).msgs(K.pose)]
    assert seqs == [s for s in logged if seqs[0] <= s <= seqs[-1]], (seqs, logged[:50])
    print("echoed seqs", seqs)


@pytest.mark.integration
def test_echo_prints_malformed_samples_and_stops_on_sigint(procs, rt) -> None:
    ep = f"tcp/127.0.0.1:{rt.free_port()}"
    router = procs.start(rt.zentrack_argv("router", "--listen", ep))
    router.wait_line(lambda x: "ZENTRACK_READY" in x, 60)
    echo = procs.start(rt.zentrack_argv("echo", "r1/pose", "--connect", ep))
    with rt.client_session(ep) as s:
        pub = s.declare_publisher(K.pose)
        matched = threading.Event()
        listener = pub.declare_matching_listener(lambda st: matched.set() if st.matching else None)
        st = pub.matching_status
        assert getattr(st, "matching", st) or matched.wait(60), "echo never subscribed"
        listener.undeclare()
        pub.put(b"\xc1 not msgpack")
        pub.put(pose(3))
        echo.wait_line(lambda x: x.startswith("malformed: zentrack/r1/pose: Pose: not valid"), 30)
        echo.wait_line(lambda x: x.startswith("r1/pose Pose seq=3 stamp=0.3"), 30)
        pub.undeclare()
    os.kill(echo.proc.pid, signal.SIGINT)
    assert echo.wait(30) == 0, echo.text
    assert "zentrack echo: 1 messages, 1 malformed" in echo.text


def tool(procs: Any, rt: Any, *argv: str, cwd: Path | None = None) -> tuple[int, list[str]]:
    """Run a zentrack command to its own end: its exit status and output lines."""
    c = procs.start(rt.zentrack_argv(*argv), cwd=cwd)
    rc = c.wait(90)
    return rc, c.text.splitlines()


def test_live_tools_without_a_run_to_connect_to_say_so(procs, rt, tmp_path) -> None:
    """No --connect, no --run, not in a run folder: one line, exit 2 (before: a peer session
    linked to nothing, an empty result and exit 0)."""
    for argv in (["echo", "r1/pose", "--count", "1"], ["hz", "r1/pose", "--count", "1"],
                 ["top", "--once"], ["select", "r1", "a"], ["view", "--ws-port", "0"]):  # fmt: skip
        rc, out = tool(procs, rt, *argv, cwd=tmp_path)
        assert rc == 2 and out == [
            f"zentrack {argv[0]}: nothing to connect to: give --connect ENDPOINT or --run DIR "
            "(or run it in a launch's run folder)"
        ], (argv, out)
    rc, out = tool(procs, rt, "echo", "r1/pose", "--run", str(tmp_path), cwd=tmp_path)
    assert rc == 2 and out == [
        f"zentrack echo: --run {tmp_path}: no router.json (not the folder of a zentrack launch)"
    ]


@pytest.mark.integration
def test_live_tools_find_a_launched_run_by_its_folder(launch, procs, rt, tmp_path) -> None:
    """A realtime launch records its router (router.json); select, echo, hz, top and view given
    ``--run DIR`` (echo also run inside the folder, no flag) connect there; once the run is
    over, "nothing reachable" (exit 2), not an empty result."""
    path = rt.write_scenario(tmp_path / "introspect.toml", SCENARIO)
    lc = launch(path)
    lc.child.wait_line(lambda x: "go: 1 robots running" in x, 120)
    run = str(lc.out)
    try:
        assert json.loads((lc.out / "router.json").read_text())["endpoint"] == lc.endpoint

        rc, out = tool(procs, rt, "echo", "r1/pose", "--count", "3", "--run", run)
        assert rc == 0 and "zentrack echo: 3 messages, 0 malformed" in out, out
        assert len([x for x in out if x.startswith("r1/pose Pose seq=")]) == 3, out

        rc, out = tool(procs, rt, "echo", "r1/pose", "--count", "2", cwd=lc.out)
        assert rc == 0 and "zentrack echo: 2 messages, 0 malformed" in out, out

        rc, out = tool(procs, rt, "hz", "r1/pose", "--count", "10", "--run", run)
        assert rc == 0 and [x for x in out if x.startswith("r1/pose: rate")], out

        rc, out = tool(procs, rt, "top", "--once", "--run", run)
        assert rc == 0, out
        alive = {x.split()[0]: x.split()[1] for x in out if x and not x.startswith((" ", "zen"))}
        for label in ("router", "logger", "launcher", "r1/trajectory", "r1/a", "r1/b", "r1/sim"):
            assert alive.get(label) == "yes", (label, out)

        rc, out = tool(procs, rt, "select", "r1", "b", "--run", run)
        assert rc == 0 and any(x.startswith("zentrack select: r1: switched:") for x in out), out

        view = procs.start(rt.zentrack_argv("view", "--run", run, "--ws-port", str(rt.free_port())))
        view.wait_line(lambda x: "ZENTRACK_READY view ws://" in x, 60)
        os.kill(view.proc.pid, signal.SIGINT)
        assert view.wait(30) == 0, view.text
    finally:
        os.killpg(lc.child.proc.pid, signal.SIGTERM)
        lc.child.wait(90)
    status = json.loads((lc.out / "result.json").read_text())["status"]
    for argv in (["echo", "r1/pose"], ["top", "--once"], ["select", "r1", "a"]):
        rc, out = tool(procs, rt, *argv, "--run", run)
        assert rc == 2 and len(out) == 1, (argv, out)
        assert out[0].startswith(f"zentrack {argv[0]}: nothing reachable at {lc.endpoint} (")
        assert out[0].endswith(f"; the run in {run} is {status})"), out
