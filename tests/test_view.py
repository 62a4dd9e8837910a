"""The live view over real processes: a Foxglove-protocol WebSocket client (``websockets``,
subprotocol ``foxglove.sdk.v1``) reads the advertised channels, subscribes and decodes the
messages while a launched realtime run goes; the view never puts on the run's keys.

- ``zentrack launch … --view PORT``: pose, reference, command and gain messages of the robot
  arrive repeatedly, stamps stepping by T, values equal to the MCAP log's; the scene and the
  fleet channels are advertised with Foxglove's well-known schemas; no message in the log,
  no liveliness token and no publisher come from the view.
- ``zentrack view`` beside a router: a malformed sample is dropped and counted (the view goes
  on), ``--robot`` filters, SIGINT stops it cleanly.
"""

from __future__ import annotations

import itertools
import json
import signal
from pathlib import Path
from typing import Any

import msgpack
import pytest

from zentrack.messages.wire import Keys, Pose, alive_all, encode

pytest.importorskip("websockets.sync.client")  # tests/foxglove_client.py's client

pytestmark = pytest.mark.integration

SCENARIO = """
duration = {duration}
T = 0.1
timing = "realtime"

[[robots]]
name = "r1"
selected = "fixed"
trajectory = {{ shape = "circle", period = 25.0 }}
start = {{ offset_x = -0.5, offset_y = -0.3, theta = 0.0 }}
safety = {{ cmd_timeout = 0.3, limits = {{ v_max = 0.5, w_max = 0.6 }} }}
backend = "sim"

[[robots.controllers]]
name = "fixed"
law = "fixed"
params = {{ kx = 1.0, ky = 1.0 }}
"""


def by_seq(msgs: list[Any]) -> dict[int, Any]:
    return {m.seq: m for m in msgs}


def test_launched_run_with_view(launch, rt, tmp_path: Path) -> None:
    port = rt.free_port()
    path = rt.write_scenario(tmp_path / "view.toml", SCENARIO.format(duration=6.0))
    lc = launch(path, "--view", str(port))
    url = rt.foxglove.view_url(lc.child)
    assert url == f"ws://127.0.0.1:{port}"
    data_topics = ["/r1/pose", "/r1/reference", "/r1/cmd/fixed", "/r1/gains/fixed"]
    more = ["/r1/applied", "/r1/tracking", "/r1/errors", "/r1/scene", "/scene"]
    with rt.foxglove.foxglove_client(url) as fox:
        fox.until(lambda: all(t in fox.channels for t in data_topics + more), 60, "advertised")
        assert fox.server_info is not None
        fox.subscribe(data_topics + more)
        with rt.client_session(lc.endpoint) as s:  # while the view is up: its tokens
            tokens = [str(r.ok.key_expr) for r in s.liveliness().get(alive_all("zentrack"))]
            tokens += [str(r.ok.key_expr) for r in s.liveliness().get("zentrack/@run/alive/**")]
        fox.until(
            lambda: all(len(fox.messages[t]) >= 15 for t in data_topics) and fox.messages["/scene"],
            60,
            "15 messages on each data channel",
        )
    assert lc.child.wait(90) == 0, lc.child.text[-6000:]

    # advertised channels: JSON with the view's schemas, well-known Foxglove schemas
    ch = fox.channels
    for t, name in [
        ("/r1/pose", "zentrack.view.Pose"),
        ("/r1/reference", "zentrack.view.Reference"),
        ("/r1/cmd/fixed", "zentrack.view.Twist"),
        ("/r1/gains/fixed", "zentrack.view.ControllerState"),
        ("/r1/tracking", "zentrack.view.Tracking"),
    ]:
        assert (ch[t]["encoding"], ch[t]["schemaName"]) == ("json", name), ch[t]
        assert json.loads(ch[t]["schema"])["title"] == name
    for t, name in [
        ("/r1/scene", "foxglove.SceneUpdate"),
        ("/scene", "foxglove.SceneUpdate"),
        ("/r1/base", "foxglove.PoseInFrame"),
    ]:
        assert (ch[t]["encoding"], ch[t]["schemaName"]) == ("protobuf", name), ch[t]
    if "/r1/events" in ch:
        assert ch["/r1/events"]["schemaName"] == "foxglove.Log"
    assert all(p for _, p in fox.messages["/r1/scene"])
    # the robot's body in its scene (a sim robot: the generic base), no truth (none published)
    for _, p in fox.messages["/r1/scene"]:
        assert b"r1/footprint" in p and b"r1/left_wheel" in p and b"r1/right_wheel" in p
        assert b"r1/truth" not in p

    # the decoded messages are the run's: stamps step by T, values equal the log's
    log = rt.read_log(lc.mcap)
    T = 0.1
    for topic, key in [
        ("/r1/pose", "zentrack/r1/pose"),
        ("/r1/reference", "zentrack/r1/reference"),
        ("/r1/cmd/fixed", "zentrack/r1/cmd/fixed"),
        ("/r1/gains/fixed", "zentrack/r1/state/fixed"),
    ]:
        got = fox.json_messages(topic)
        assert len(got) >= 15 and all(m["robot"] == "r1" for m in got)
        stamps = [m["stamp"] for m in got]
        steps = [round((b - a) / T, 6) for a, b in itertools.pairwise(stamps)]
        assert all(s >= 1 and s == int(s) for s in steps), (topic, steps)
        logged = by_seq(log.msgs(key))
        for m in got:
            want = logged[m["seq"]].to_dict()
            assert {k: v for k, v in m.items() if k != "robot"} == want, topic
    applied = by_seq(log.msgs("zentrack/r1/applied"))
    for m in fox.json_messages("/r1/tracking"):
        a = applied[m["pose_seq"]]
        assert (m["v"], m["w"], m["saturated"]) == (a.v, a.w, a.saturated)
    for m in fox.json_messages("/r1/gains/fixed"):
        assert (m["kx"], m["ky"]) == (1.0, 1.0)

    # read-only: no token, no publisher, nothing in the log from the view
    assert not [t for t in tokens if "/view" in t], tokens
    rows = json.loads((lc.out / "summaries.json").read_text())
    view = next(r for r in rows if r.get("component") == "view")
    assert view["published"] == {} and view["rc"] == 0 and view["rejected"] == {}
    published = {k for r in rows for k in (r.get("published") or {})}
    logger = next(r for r in rows if r.get("component") == "logger")
    assert set(logger["channels"]) <= published | {"zentrack/r1/event"}
    for k in logger["channels"]:  # every data message recorded comes from a run's publisher
        if k.endswith("/event"):
            continue  # the launcher's Events too (it prints no summary)
        assert logger["channels"][k] == sum((r.get("published") or {}).get(k, 0) for r in rows)
    sources = {e.source for e in log.msgs("zentrack/r1/event")}
    assert not [s for s in sources if s.startswith("view")], sources
    drain = logger["drain"]
    assert not [t for t in drain["remaining"] + drain["no_done"] if "/view" in t], drain


MUJOCO_SCENARIO = """
duration = 6.0
T = 0.1
timing = "realtime"

[[robots]]
name = "r1"
trajectory = { shape = "circle" }
backend = "mujoco"
backend_options = { model = "p3dx", odometry = "wheels" }

[[robots.controllers]]
name = "fl"
law = "fl"
"""


def test_launched_mujoco_run_with_view_draws_its_model_and_truth(launch, rt, tmp_path) -> None:
    """A MuJoCo robot publishing wheel odometry: the scene draws the Pioneer's wheels (the
    model's diameter) and the ground truth; ``/r1/truth`` carries the logged truth."""
    import struct

    pytest.importorskip("mujoco")
    port = rt.free_port()
    lc = launch(rt.write_scenario(tmp_path / "mj.toml", MUJOCO_SCENARIO), "--view", str(port))
    url = rt.foxglove.view_url(lc.child)
    with rt.foxglove.foxglove_client(url) as fox:
        topics = ["/r1/scene", "/r1/truth"]
        fox.until(lambda: all(t in fox.channels for t in topics), 60, "advertised")
        fox.subscribe(topics)
        fox.until(
            lambda: len(fox.messages["/r1/truth"]) >= 10 and len(fox.messages["/r1/scene"]) >= 5,
            60,
            "truth and scenes",
            lambda: lc.child.text[-3000:],
        )
    assert lc.child.wait(90) == 0, lc.child.text[-6000:]
    diameter = struct.pack("<d", 2 * 0.0975)  # physics/models/p3dx.xml's tyres
    for _, p in fox.messages["/r1/scene"]:
        assert b"r1/footprint" in p and b"r1/left_wheel" in p and diameter in p
    assert any(b"r1/truth" in p for _, p in fox.messages["/r1/scene"])
    logged = by_seq(rt.read_log(lc.mcap).msgs("zentrack/r1/truth"))
    for m in fox.json_messages("/r1/truth"):
        assert {k: v for k, v in m.items() if k != "robot"} == logged[m["seq"]].to_dict()
    rows = json.loads((lc.out / "summaries.json").read_text())
    view = next(r for r in rows if r.get("component") == "view")
    assert view["bodies"] == {"r1": "mujoco p3dx"} and view["rejected"] == {}


def test_view_beside_a_router_drops_malformed_and_filters(procs, rt) -> None:
    rport, vport = rt.free_port(), rt.free_port()
    endpoint = f"tcp/127.0.0.1:{rport}"
    router = procs.start(rt.zentrack_argv("router", "--listen", endpoint))
    router.wait_line(lambda s: "ZENTRACK_READY router" in s, 60)
    view = procs.start(
        rt.zentrack_argv(
            "view", "--connect", endpoint, "--ws-port", str(vport), "--robot", "a,b",
        )
    )  # fmt: skip
    url = rt.foxglove.view_url(view)
    with rt.foxglove.foxglove_client(url) as fox, rt.client_session(endpoint) as s:
        ka, kc = Keys("a"), Keys("c")
        s.put(ka.pose, b"\xc1 not msgpack")
        s.put(ka.pose, msgpack.packb({"stamp": 0.0, "seq": 0, "x": float("nan")}))
        s.put(kc.pose, encode(Pose(stamp=0.0, seq=0, x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0)))
        k = 0

        def put_next() -> bool:
            nonlocal k
            s.put(ka.pose, encode(Pose(stamp=0.1 * k, seq=k, x=k, y=0.0, theta=0.0, v=0, w=0)))
            k += 1
            return "/a/pose" in fox.channels

        def view_output() -> str:
            return f"puts {k}; the view's output:\n{view.text[-3000:]}"

        fox.until(put_next, 30, "/a/pose advertised", view_output)
        fox.subscribe(["/a/pose"])
        fox.until(
            lambda: put_next() and len(fox.messages["/a/pose"]) >= 3, 30, "a's poses", view_output
        )
        got = fox.json_messages("/a/pose")
        seqs = [m["seq"] for m in got]
        assert seqs == sorted(seqs) and all(m["x"] == m["seq"] for m in got)
        assert not [t for t in fox.channels if t.startswith("/c/")]
    view.proc.send_signal(signal.SIGINT)
    assert view.wait(30) == 0, view.text[-4000:]
    (summary,) = [
        json.loads(line.split("ZENTRACK_SUMMARY", 1)[1])
        for line in view.lines
        if "ZENTRACK_SUMMARY" in line
    ]
    assert summary["published"] == {}
    assert summary["rejected"] == {"zentrack/a/pose": 2}
    assert summary["ignored"] >= 1  # robot c: not asked for
    assert summary["robots"] == ["a"]


class _Frames:
    """A websocket stand-in for the client's own logic: hands out the given frames, keeps
    what is sent."""

    def __init__(self, frames: list[str]) -> None:
        self.frames, self.sent = list(frames), []

    def recv(self, timeout: float) -> str:
        if not self.frames:
            raise TimeoutError
        return self.frames.pop(0)

    def send(self, text: str) -> None:
        self.sent.append(json.loads(text))


def test_client_subscribes_again_when_the_server_has_not_recorded_its_advertise(rt) -> None:
    """The Foxglove SDK's advertise-then-record race (tests/foxglove_client.py
    ``_resubscribe``): "Unknown channel ID" for a channel it advertised and we subscribed to
    brings the same subscription again; one for a channel never advertised does not."""
    advertise = {"op": "advertise", "channels": [{"id": 7, "topic": "/a/pose", "encoding": "json"}]}
    ws = _Frames([json.dumps(advertise)])
    fox = rt.foxglove.FoxgloveClient(ws)
    fox.pump(0)
    fox.subscribe(["/a/pose"])
    ws.frames += [
        json.dumps({"op": "status", "level": 2, "message": "Unknown channel ID: 7"}),
        json.dumps({"op": "status", "level": 2, "message": "Unknown channel ID: 9"}),
    ]
    fox.pump(0)
    fox.pump(0)
    first = {"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 7}]}
    assert ws.sent == [first, first]
