"""``zentrack launch --secure`` / ``secure = true``: the launched run is authenticated and
access-controlled end to end (components/security.py, docs/security.md).

- A secure realtime run (``secure = true`` in the file) tracks as usual; a secure lockstep run
  (``--secure`` flag) equals ``zentrack simulate`` to 1e-9, as a plain one does.
- Sessions without the selected controller's credentials cannot make the robot move: while
  its controller is frozen (the robot stopped by its deadman), intruders with the
  trajectory's, a sibling controller's and another robot's controller's credentials put huge
  commands on ``cmd/<selected>``; every Applied stays a zero ``deadman`` twist, the robot
  received none of them (its received count on the key == the controller's published count)
  and the log holds none.  Each intruder's denied puts are followed by a marker on a key it
  may use, from the same session: once the marker arrived, a forwarded denied put would have.
- An unauthenticated session (no user, a wrong password) cannot connect at all.
- No password reaches a file of the run (launch.log, summaries, metadata, scenario, every MCAP
  record decoded), a child's command line or environment (``RUST_LOG``/``ZENOH_*`` scrubbed);
  the credentials folder is gone after the run.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh

from zentrack.components.common import parse_summaries
from zentrack.messages.wire import (
    Applied,
    ControllerState,
    Event,
    Keys,
    Pose,
    Select,
    Twist,
    encode,
)

pytestmark = pytest.mark.integration

SECURE_RT = """
name = "secure_rt"
duration = 9.0
timing = "realtime"
secure = true

[defaults]
trajectory = { shape = "circle" }

[[robots]]
name = "r1"
selected = "a"
[[robots.controllers]]
name = "a"
law = "fixed"
params = { kx = 1.0, ky = 1.0 }
[[robots.controllers]]
name = "b"
law = "fl"

[[robots]]
name = "r2"
[[robots.controllers]]
name = "c"
law = "fixed"
params = { kx = 1.0, ky = 1.0 }
"""
K1, K2 = Keys("r1"), Keys("r2")
HUGE = (123.456, -65.4321)  # never a real command: a trace would be recognisable
N_DENIED = 30
BLOCK = zenoh.CongestionControl.BLOCK


def pid_of(lc: Any, label: str) -> int:
    pids = re.findall(rf"started {re.escape(label)} \(pid (\d+)\)", lc.child.text)
    assert pids, f"{label} was not started:\n{lc.child.text[-3000:]}"
    return int(pids[-1])


def _config(path: Path, **changes: Any) -> zenoh.Config:
    doc = json.loads(path.read_text())
    auth = doc["transport"]["auth"]["usrpwd"]
    for k, v in changes.items():
        if v is None:
            auth.pop(k, None)
        else:
            auth[k] = v
    return zenoh.Config.from_json5(json.dumps(doc))


def _passwords(security: Path) -> dict[str, str]:
    out = {}
    for line in (security / "users.txt").read_text().splitlines():
        user, pw = line.split(":", 1)
        out[user] = pw
    return out


def _intrude(session: zenoh.Session, key: str, marker_key: str, marker: Any, events: Any) -> None:
    """N_DENIED huge commands on ``key``, then a marker Event on a key the session may use;
    wait until the marker arrived (same session, same path: the denied ones would have)."""
    for i in range(N_DENIED):
        tw = Twist(stamp=0.0, seq=i, v=HUGE[0], w=HUGE[1], controller="a", pose_seq=0)
        session.put(key, encode(tw), congestion_control=BLOCK)
    session.put(marker_key, encode(marker), congestion_control=BLOCK)
    events.wait_for(lambda e: e.kind == "intruder" and e.detail == marker.detail, 15)


def _files_hold(run: Path, secrets: list[str]) -> list[str]:
    """Files under ``run`` (every MCAP record decoded too) that contain a secret."""
    from mcap.reader import make_reader

    found = []
    for f in run.rglob("*"):
        if not f.is_file():
            continue
        data = f.read_bytes()
        texts = [data]
        if f.suffix == ".mcap":
            with open(f, "rb") as fh:
                reader = make_reader(fh)
                texts += [m.data for _, _, m in reader.iter_messages()]
                texts += [json.dumps(m.metadata).encode() for m in reader.iter_metadata()]
                summ = reader.get_summary()
                if summ is not None:
                    texts += [json.dumps(c.metadata).encode() for c in summ.channels.values()]
        for s in secrets:
            if any(s.encode() in t for t in texts):
                found.append(f"{f.relative_to(run)}: holds a password")
    return found


def test_secure_realtime_run_refuses_intruders_and_leaks_nothing(
    launch, rt, tmp_path, monkeypatch
) -> None:
    monkeypatch.setenv("RUST_LOG", "debug")  # would make Zenoh print its config (passwords)
    monkeypatch.setenv("ZENOH_CONFIG", "/nonexistent")
    path = rt.write_scenario(tmp_path / "secure_rt.toml", SECURE_RT)
    lc = launch(path)
    security = lc.out / "security"
    clients = security / "clients"
    pw = _passwords(security)
    assert len(pw) == 10  # robot and trajectory x 2, 3 controllers, operator, logger, view
    assert "secure run: 10 users, default deny" in lc.child.text

    # -- an unauthenticated session cannot connect at all ------------------------------------
    for changes in ({"user": None, "password": None}, {"password": "wrong-" + "x" * 20}):
        with pytest.raises(zenoh.ZError):
            zenoh.open(_config(clients / "logger.json5", **changes)).close()
    # a plain client of the run's router (what every non-secure tool does) is refused too
    with pytest.raises(zenoh.ZError), rt.client_session(lc.endpoint):
        pass

    obs = zenoh.open(zenoh.Config.from_file(str(clients / "logger.json5")))  # read-only
    try:
        poses = rt.Recorder(obs, K1.pose, Pose)
        applied = rt.Recorder(obs, K1.applied, Applied)
        events = rt.Recorder(obs, K1.event, Event)
        events2 = rt.Recorder(obs, K2.event, Event)
        states2 = rt.Recorder(obs, K2.state("c"), ControllerState)
        poses.wait_for(lambda p: p.stamp >= 1.0 and p.v != 0.0, 90)

        # no secret on a command line or in an environment; RUST_LOG / ZENOH_* scrubbed
        secrets = list(pw.values())
        for label in ("router", "logger", "r1/trajectory", "r1/a", "r1/sim", "r2/c"):
            pid = pid_of(lc, label)
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
            environ = Path(f"/proc/{pid}/environ").read_bytes()
            assert not any(s.encode() in cmdline + environ for s in secrets), label
            env = dict(x.split(b"=", 1) for x in environ.split(b"\0") if b"=" in x)
            assert b"RUST_LOG" not in env and b"ZENOH_CONFIG" not in env, label
            if label != "router":  # the flag, or the field of its one --config-json argument
                assert b"--zenoh-config" in cmdline or b'"zenoh_config":"' in cmdline, label

        # -- freeze the selected controller: the deadman stops the robot ----------------------
        pid_a = pid_of(lc, "r1/a")
        t_stop = time.monotonic()
        os.kill(pid_a, signal.SIGSTOP)
        try:
            t_dead, _ = applied.wait_for(lambda a: a.controller == "deadman", 10, after=t_stop)
            intruders = [
                ("trajectory.r1", K1.event, events),  # the robot's own trajectory
                ("controller.r1.b", K1.event, events),  # a sibling controller
                ("controller.r2.c", K2.event, events2),  # another robot's controller
            ]
            for i, (user, marker_key, inbox) in enumerate(intruders):
                s = zenoh.open(zenoh.Config.from_file(str(clients / f"{user}.json5")))
                try:
                    src = (
                        "trajectory/r1"
                        if user.startswith("trajectory")
                        else f"controller/{user.rsplit('.', 1)[1]}"
                    )
                    marker = Event(
                        stamp=0.0, seq=i, kind="intruder", detail=f"{user} {i}", source=src
                    )
                    _intrude(s, K1.cmd("a"), marker_key, marker, inbox)
                finally:
                    s.close()
            t_check = time.monotonic()  # a few more ticks of the deadman
            applied.wait_for(lambda a: True, 5, after=t_check + 0.3)
        finally:
            os.kill(pid_a, signal.SIGCONT)
        t_cont = time.monotonic()
        frozen = [a for t, a in applied.snapshot() if t_dead <= t <= t_cont]
        assert len(frozen) >= 3
        assert all(a.controller == "deadman" and a.v == 0.0 and a.w == 0.0 for a in frozen), [
            (a.pose_seq, a.controller, a.v) for a in frozen if a.controller != "deadman"
        ]
        applied.wait_for(lambda a: a.controller == "a", 10, after=t_cont)  # tracking resumes
        events.wait_for(lambda e: e.kind == "done" and e.source == "sim/r1", 60)
    finally:
        obs.close()
    rc = lc.child.wait(90)
    assert rc == 0, lc.child.text[-5000:]

    # -- nothing the intruders sent reached the robot or the log ------------------------------
    sums = parse_summaries(lc.child.text)
    sim1 = next(s for s in sums if s["component"] == "sim" and s["robot"] == "r1")
    ctl_a = next(
        s
        for s in sums
        if s["component"] == "controller" and s["name"] == "a" and s["robot"] == "r1"
    )
    assert sim1["received"][K1.cmd("a")] == ctl_a["published"][K1.cmd("a")]
    assert sim1["rejected"] == {}
    log = rt.read_log(lc.mcap)
    assert not [m for m in log.msgs(K1.cmd("a")) if (m.v, m.w) == HUGE]
    lim_ok = all(abs(a.v) <= 1.0 and abs(a.w) <= 0.6 for a in log.msgs(K1.applied))
    assert lim_ok
    markers = [e for e in log.msgs(K1.event) + log.msgs(K2.event) if e.kind == "intruder"]
    assert len(markers) == 3, "the intruders were connected (their allowed markers got through)"

    # -- tracking as usual ----------------------------------------------------------------------
    st = log.msgs(K2.state("c"))
    rho = [math.hypot(m.ex, m.ey) for m in st]
    print(
        f"\nr2 tracking error: {rho[0]:.3f} m at start -> {rho[-1]:.3f} m after {st[-1].stamp:.1f} s"
    )
    assert rho[-1] < 0.1 < rho[0]
    assert states2.items, "the observer (logger identity) reads everything"

    # -- no credential left or leaked ----------------------------------------------------------
    assert not security.exists(), "credentials removed at the end"
    leaks = _files_hold(lc.out, secrets)
    assert not leaks, leaks
    assert not any(s in lc.child.text for s in secrets)


def test_secure_lockstep_launch_equals_simulate(launch, rt) -> None:
    """``--secure`` changes nothing a run computes: hotswap in lockstep, secured, logs the
    poses and commands of ``zentrack simulate`` (to 1e-9)."""
    from zentrack.config.scenario import load_scenario
    from zentrack.deploy.experiments.simulate_cmd import simulate_one

    path = rt.DEPLOY / "hotswap.toml"
    lc = launch(path, "--lockstep", "--secure")
    pw = _passwords(lc.out / "security")
    rc = lc.child.wait(120)
    assert rc == 0, lc.child.text[-5000:]
    assert "secure run: 8 users" in lc.child.text
    sc = load_scenario(path, ["timing=lockstep"])
    res = simulate_one(sc, sc.robot("r1"))
    log = rt.read_log(lc.mcap)
    poses = log.msgs(K1.pose)
    assert len(poses) == len(res.t)
    for f in ("x", "y", "theta"):
        err = max(abs(getattr(p, f) - res.pose[f][p.seq]) for p in poses)
        assert err <= 1e-9, f"pose.{f} differs from simulate by {err:g}"
    assert [a.controller for a in log.msgs(K1.applied)] == list(res.source)
    assert not (lc.out / "security").exists()
    assert not _files_hold(lc.out, list(pw.values()))


def test_secure_run_is_watched_by_a_view_that_cannot_put(launch, rt, tmp_path) -> None:
    """``--secure --view``: the view connects with its own, subscribe-only identity (its
    client config from the run's security folder) and a Foxglove client receives the robot's
    poses, equal to the log's.  A session with the view's credentials puts huge commands on
    the selected controller's key and selects another controller: the router refuses every
    one (the robot received exactly what the controller published, rejected nothing, never
    switched; the log holds none), and the view published nothing."""
    pytest.importorskip("websockets.sync.client")
    port = rt.free_port()
    path = rt.write_scenario(tmp_path / "secure_rt.toml", SECURE_RT)
    lc = launch(path, "--set", "duration=6", "--view", str(port))
    url = rt.foxglove.view_url(lc.child)
    view_conf = lc.out / "security" / "clients" / "view.json5"
    cmdline = Path(f"/proc/{pid_of(lc, 'view')}/cmdline").read_bytes().split(b"\0")
    assert cmdline[cmdline.index(b"--zenoh-config") + 1] == str(view_conf).encode()
    with rt.foxglove.foxglove_client(url) as fox:
        fox.until(lambda: "/r1/pose" in fox.channels, 60, "/r1/pose advertised")
        fox.subscribe(["/r1/pose"])
        fox.until(lambda: len(fox.messages["/r1/pose"]) >= 15, 60, "15 poses")
        s = zenoh.open(zenoh.Config.from_file(str(view_conf)))
        try:
            for i in range(N_DENIED):
                tw = Twist(stamp=0.0, seq=i, v=HUGE[0], w=HUGE[1], controller="a", pose_seq=0)
                s.put(K1.cmd("a"), encode(tw), congestion_control=BLOCK)
                s.put(K1.select, encode(Select(stamp=0.0, seq=i, controller="b")))
            # its reply comes after the router handled the puts on this link
            list(s.liveliness().get("zentrack/**", timeout=10))
        finally:
            s.close()
        got = fox.json_messages("/r1/pose")
    assert lc.child.wait(90) == 0, lc.child.text[-5000:]
    sums = parse_summaries(lc.child.text)
    sim1 = next(s for s in sums if s["component"] == "sim" and s["robot"] == "r1")
    ctl_a = next(
        s
        for s in sums
        if s["component"] == "controller" and s["name"] == "a" and s["robot"] == "r1"
    )
    assert sim1["received"][K1.cmd("a")] == ctl_a["published"][K1.cmd("a")]
    assert K1.select not in sim1["received"] and sim1["rejected"] == {}, sim1
    log = rt.read_log(lc.mcap)
    assert not [m for m in log.msgs(K1.cmd("a")) if (m.v, m.w) == HUGE]
    assert log.msgs(K1.select) == [] and {a.selected for a in log.msgs(K1.applied)} == {"a"}
    logged = {m.seq: m for m in log.msgs(K1.pose)}
    assert len(got) >= 15 and all(m["robot"] == "r1" for m in got)
    for m in got:
        assert {k: v for k, v in m.items() if k != "robot"} == logged[m["seq"]].to_dict()
    rows = json.loads((lc.out / "summaries.json").read_text())
    view = next(r for r in rows if r.get("component") == "view")
    assert view["published"] == {} and view["rc"] == 0 and view["rejected"] == {}
    assert view["received"].get(K1.pose, 0) >= 15
    assert not (lc.out / "security").exists()
