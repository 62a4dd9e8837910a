"""The live view's functional core (components/view_core.py) and its Foxglove adapters, on
plain messages: no Zenoh, no server."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from zentrack.components import view_core as vc
from zentrack.messages.wire import (
    Applied,
    ControllerState,
    Event,
    Keys,
    Pose,
    Reference,
    Select,
    Twist,
    decode_key,
    encode,
    parse_key,
)

R = "r1"
K = Keys(R)


def ref(k: int, x: float = 1.0, y: float = 2.0) -> Reference:
    return Reference(
        stamp=0.1 * k, seq=k, t=0.1 * k, x=x + k, y=y, vx=0.1, vy=0.0, theta=0.0, v=0.1, w=0.0,
        shape="circle", pose_seq=k,
    )  # fmt: skip


def pose(k: int) -> Pose:
    return Pose(stamp=0.1 * k, seq=k, x=0.5 * k, y=-0.1, theta=0.3, v=0.2, w=0.01)


def state(k: int, ctrl: str = "fixed", ex: float = 0.1, ey: float = -0.2) -> ControllerState:
    return ControllerState(
        stamp=0.1 * k, seq=k, controller=ctrl, ex=ex, ey=ey, kx=1.0, ky=2.0, law="fixed",
        pose_seq=k, extra={"g": 0.5},
    )  # fmt: skip


def twist(k: int, ctrl: str = "fixed") -> Twist:
    return Twist(stamp=0.1 * k, seq=k, v=0.4, w=-0.1, controller=ctrl, pose_seq=k)


def applied(k: int, ctrl: str = "fixed", **kw: object) -> Applied:
    args: dict = dict(
        stamp=0.1 * k, seq=k, v=0.3, w=-0.1, controller=ctrl, saturated=True, pose_seq=k,
        selected="fixed", sat_v=True, cmd_seq=k,
    )  # fmt: skip
    args.update(kw)
    return Applied(**args)


def run(msgs: list[tuple[str, object]]) -> tuple[vc.RobotState, list[vc.Out]]:
    st = vc.RobotState(R)
    outs: list[vc.Out] = []
    for key, m in msgs:
        st, o = vc.step(st, parse_key(key), m)  # type: ignore[arg-type]
        outs += o
    return st, outs


def by_topic(outs: list[vc.Out]) -> dict[str, list[vc.Out]]:
    d: dict[str, list[vc.Out]] = {}
    for o in outs:
        d.setdefault(o.topic, []).append(o)
    return d


def test_channels_are_namespaced_per_robot_and_fleet_channels_cannot_collide() -> None:
    assert vc.channel("r1", "pose") == "/r1/pose"
    assert vc.channel("r1", "cmd", "mit") == "/r1/cmd/mit"
    assert vc.fleet_channel("scene") == "/scene"
    with pytest.raises(ValueError):
        vc.fleet_channel("pose")
    # every per-robot topic has two chunks at least, every fleet topic one
    assert all(vc.fleet_channel(k).count("/") == 1 for k in vc.FLEET_KINDS)


def test_pose_gives_json_base_and_scene() -> None:
    _, outs = run([(K.pose, pose(3))])
    t = by_topic(outs)
    assert set(t) == {"/r1/pose", "/r1/base", "/r1/scene", "/scene"}
    data = t["/r1/pose"][0].data
    assert data == {"robot": R, **pose(3).to_dict()}
    assert json.loads(json.dumps(data)) == data  # plain JSON
    base = t["/r1/base"][0].data
    assert (base.x, base.y, base.theta, base.stamp) == (1.5, -0.1, 0.3, pytest.approx(0.3))
    sc = t["/r1/scene"][0].data
    assert t["/scene"][0].data is sc
    assert sc.base == (1.5, -0.1, 0.3) and sc.driven_path == ((1.5, -0.1),)
    assert sc.reference is None and sc.h is None


def test_json_messages_follow_their_schemas_required_fields() -> None:
    msgs = [
        (K.reference, ref(0)), (K.pose, pose(0)), (K.cmd("fixed"), twist(0)),
        (K.state("fixed"), state(0)), (K.applied, applied(0)), (K.truth, pose(0)),
    ]  # fmt: skip
    _, outs = run(msgs)
    kinds = set()
    for o in outs:
        if o.kind in vc.JSON_KINDS:
            kinds.add(o.kind)
            schema = vc.SCHEMAS[o.kind]
            missing = [f for f in schema["required"] if f not in o.data]
            assert not missing, (o.kind, missing)
            assert set(o.data) <= set(schema["properties"]) | {"extra"}, o.kind
    assert kinds == set(vc.JSON_KINDS)


def test_scene_paths_h_point_and_reference() -> None:
    msgs = []
    for k in range(3):
        msgs += [(K.reference, ref(k)), (K.pose, pose(k)), (K.state("fixed"), state(k))]
    msgs.append((K.pose, pose(3)))
    st, outs = run(msgs)
    sc = [o.data for o in outs if o.topic == "/r1/scene"][-1]
    assert sc.reference_path == ((1.0, 2.0), (2.0, 2.0), (3.0, 2.0))
    assert sc.driven_path == tuple((0.5 * k, -0.1) for k in range(4))
    assert sc.reference == (3.0, 2.0)
    # h = the reference the state answered (pose_seq 2) minus the error
    assert sc.h == pytest.approx((3.0 - 0.1, 2.0 + 0.2))
    assert st.active == "fixed"


def test_h_pairs_the_reference_by_pose_seq() -> None:
    msgs = [(K.reference, ref(0)), (K.reference, ref(1)), (K.state("fixed"), state(0))]
    st, _ = run(msgs)
    assert st.h == pytest.approx((1.0 - 0.1, 2.0 + 0.2))  # reference 0, not the latest


def test_paths_are_capped() -> None:
    st = vc.RobotState(R)
    for k in range(vc.MAX_PATH + 10):
        st, _ = vc.step(st, parse_key(K.pose), pose(k))
    assert len(st.driven_path) == vc.MAX_PATH
    assert st.driven_path[-1] == (0.5 * (vc.MAX_PATH + 9), -0.1)


def test_errors_and_gains_of_the_controller_in_use() -> None:
    msgs = [
        (K.state("fixed"), state(0, "fixed", 0.3, 0.4)),
        (K.state("mit"), state(0, "mit", 1.0, 1.0)),
    ]
    _, outs = run(msgs)
    t = by_topic(outs)
    assert set(t) == {"/r1/gains/fixed", "/r1/gains/mit", "/r1/errors"}
    err = t["/r1/errors"]
    assert len(err) == 1 and err[0].data["controller"] == "fixed"
    assert err[0].data["e"] == pytest.approx(0.5)
    gains = t["/r1/gains/mit"][0].data
    assert (gains["kx"], gains["ky"], gains["extra"]) == (1.0, 2.0, {"g": 0.5})


def test_tracking_commanded_vs_applied() -> None:
    msgs = [
        (K.cmd("fixed"), twist(4)),
        (K.state("fixed"), state(4)),
        (K.applied, applied(4)),
    ]
    _, outs = run(msgs)
    t = by_topic(outs)
    assert set(t) >= {"/r1/applied", "/r1/tracking", "/tracking"}
    tr = t["/r1/tracking"][0].data
    assert t["/tracking"][0].data is tr
    assert (tr["v_cmd"], tr["w_cmd"], tr["v"], tr["w"]) == (0.4, -0.1, 0.3, -0.1)
    assert tr["saturated"] and tr["sat_v"] and not tr["sat_w"]
    assert (tr["kx"], tr["ky"], tr["cmd_pose_seq"]) == (1.0, 2.0, 4)


def test_tracking_on_a_safety_stop_shows_the_selected_controller() -> None:
    msgs = [
        (K.cmd("fixed"), twist(1)),
        (K.applied, applied(2, "deadman", v=0.0, w=0.0, saturated=False, sat_v=None)),
    ]
    st, outs = run(msgs)
    tr = next(o.data for o in outs if o.topic == "/r1/tracking")
    assert tr["controller"] == "deadman" and tr["v"] == 0.0 and tr["v_cmd"] == 0.4
    assert st.active == "fixed"


def test_switch_moves_errors_to_the_new_controller() -> None:
    msgs = [
        (K.state("fixed"), state(0, "fixed")),
        (K.cmd("mit"), twist(1, "mit")),
        (K.applied, applied(1, "mit", selected="mit")),
        (K.state("fixed"), state(2, "fixed")),
        (K.state("mit"), state(2, "mit", 0.0, 0.0)),
    ]
    _, outs = run(msgs)
    errs = [o.data["controller"] for o in outs if o.topic == "/r1/errors"]
    assert errs == ["fixed", "mit"]


def test_events_and_selects_become_log_lines() -> None:
    ev = Event(stamp=1.5, seq=0, kind="deadman", detail="no cmd", source="sim/r1")
    sel = Select(stamp=2.0, seq=0, controller="mit")
    _, outs = run([(K.event, ev), (K.select, sel)])
    t = by_topic(outs)
    lines = [o.data for o in t["/r1/events"]]
    assert [o.data for o in t["/events"]] == lines
    assert lines[0] == vc.LogLine(1.5, vc.LOG_WARNING, "deadman: no cmd", "r1/sim/r1")
    assert lines[1].message == "select: mit" and lines[1].level == vc.LOG_INFO
    ok = Event(stamp=0.0, seq=1, kind="done", detail="", source="sim/r1")
    assert vc.log_line(R, ok).level == vc.LOG_INFO


def test_step_keeps_the_old_state_unchanged() -> None:
    st0 = vc.RobotState(R)
    st1, _ = vc.step(st0, parse_key(K.pose), pose(0))
    assert st0.pose is None and st0.driven_path == () and st1.pose == pose(0)


def test_wire_round_trip_values_are_the_json_values() -> None:
    """What the view sends is what was on the wire (float for float, after msgpack)."""
    p = Pose(stamp=0.1, seq=1, x=1 / 3, y=math.pi, theta=-1e-17, v=0.0, w=2.5)
    parsed, msg = decode_key(K.pose, encode(p))
    _, outs = vc.step(vc.RobotState(R), parsed, msg)
    data = json.loads(json.dumps(outs[0].data))
    assert Pose(**{k: v for k, v in data.items() if k != "robot"}) == p


def test_robot_filter() -> None:
    assert vc.wanted("r1", None) and vc.wanted("r1", frozenset({"r1"}))
    assert not vc.wanted("r2", frozenset({"r1"}))


# -- the Foxglove adapters (components/view.py) ---------------------------------------------


def test_foxglove_adapters_encode() -> None:
    view = pytest.importorskip("zentrack.components.view")
    msgs = []
    for k in range(5):
        msgs += [(K.reference, ref(k)), (K.pose, pose(k)), (K.state("fixed"), state(k))]
    msgs += [(K.pose, pose(5))]
    _, outs = run(msgs)
    sc = [o.data for o in outs if o.kind == vc.SCENE][-1]
    raw = view.scene_update(sc).encode()
    assert raw and b"r1/driven_path" in raw and b"r1/h" in raw and b"world" in raw
    assert view.pose_in_frame(vc.BaseFrame(0.1, 1.0, 2.0, 0.5)).encode()
    line = vc.LogLine(1.0, vc.LOG_ERROR, "failed: x", "r1/launcher/launcher")
    assert b"failed: x" in view.log_message(line).encode()
    ts = view.stamp_ts(12.3456789)
    assert (ts.sec, ts.nsec) == (12, 345678900)
    q = view.yaw(math.pi / 2)
    assert q.encode()  # z = sin(pi/4), w = cos(pi/4)


# -- the robot's body: footprint, wheels, ground truth ---------------------------------------

BODY = vc.Body(
    footprint=((0.2, 0.1), (-0.3, 0.1), (-0.3, -0.1), (0.2, -0.1)),
    wheel_radius=0.05,
    wheel_width=0.02,
    track=0.4,
    source="test",
)


def run_body(msgs: list[tuple[str, object]], body: vc.Body = BODY) -> tuple[vc.RobotState, list]:
    st = vc.RobotState(R, body=body)
    outs: list[vc.Out] = []
    for key, m in msgs:
        st, o = vc.step(st, parse_key(key), m)  # type: ignore[arg-type]
        outs += o
    return st, outs


def flat(points: object) -> list[float]:
    return [c for p in points for c in p]  # type: ignore[attr-defined]


def test_scene_has_the_footprint_and_wheels_at_the_measured_pose() -> None:
    p = Pose(stamp=0.0, seq=0, x=1.0, y=2.0, theta=math.pi / 2, v=0.0, w=0.0)
    _, outs = run_body([(K.pose, p)])
    sc = by_topic(outs)["/r1/scene"][0].data
    # rotated a quarter turn: forward is +y, left is −x
    assert flat(sc.footprint) == pytest.approx(flat(((0.9, 2.2), (0.9, 1.7), (1.1, 1.7), (1.1, 2.2))))
    left, right = sc.wheels
    assert (left.x, left.y, right.x, right.y) == pytest.approx((0.8, 2.0, 1.2, 2.0))
    assert (left.diameter, left.width, left.theta) == pytest.approx((0.1, 0.02, math.pi / 2))
    assert sc.truth is None and sc.truth_footprint is None and sc.body is BODY
    # a robot whose model the view does not know: the generic diff-drive base
    _, outs = run([(K.pose, pose(0))])
    sc = by_topic(outs)["/r1/scene"][0].data
    assert sc.body is vc.DEFAULT_BODY and len(sc.footprint) == 4 and len(sc.wheels) == 2
    assert math.dist(sc.wheels[0][:2], sc.wheels[1][:2]) == pytest.approx(vc.DEFAULT_BODY.track)


def truth(k: int) -> Pose:
    return Pose(stamp=0.1 * k, seq=k, x=0.5 * k + 0.3, y=0.0, theta=0.0, v=0.2, w=0.0)


def test_ground_truth_is_drawn_apart_from_the_measured_pose() -> None:
    """A scene is drawn once its tick has both the pose and the truth, whichever comes
    second (lockstep puts the pose first, the realtime loop the truth); the truth has its
    own JSON channel."""
    msgs: list[tuple[str, object]] = [(K.pose, pose(0))]
    _, outs = run_body(msgs)
    assert len(by_topic(outs)["/r1/scene"]) == 1  # no truth yet: drawn at the pose
    msgs += [(K.truth, truth(0)), (K.pose, pose(1)), (K.truth, truth(1))]
    _, outs = run_body(msgs)
    t = by_topic(outs)
    assert [o.data["seq"] for o in t["/r1/truth"]] == [0, 1]
    assert t["/r1/truth"][0].data == {"robot": R, **truth(0).to_dict()}
    scenes = [o.data for o in t["/r1/scene"]]
    assert len(scenes) == 3  # pose 0, truth 0, truth 1 (pose 1 waited for its truth)
    sc = scenes[-1]
    assert sc.base == (0.5, -0.1, 0.3) and sc.truth == (0.8, 0.0, 0.0)
    assert sc.truth_footprint == vc.placed(BODY.footprint, 0.8, 0.0, 0.0)
    assert sc.footprint == vc.placed(BODY.footprint, 0.5, -0.1, 0.3) != sc.truth_footprint
    # the truth first (realtime): each pose completes its tick
    _, outs = run_body([(K.truth, truth(0)), (K.pose, pose(0)), (K.truth, truth(1)), (K.pose, pose(1))])
    scenes = [o.data for o in outs if o.topic == "/r1/scene"]
    assert [(sc.base[0], sc.truth[0]) for sc in scenes] == [(0.0, 0.3), (0.5, 0.8)]
    # a truth that stopped (more than a tick behind): the pose draws the scene again
    _, outs = run_body([*msgs, (K.pose, pose(2)), (K.pose, pose(3))])
    assert [o.data.base[0] for o in outs if o.topic == "/r1/scene"][-1] == 1.5


def test_a_mujoco_robot_is_drawn_to_its_model() -> None:
    """physics/dimensions.py reads the compiled model (with its world: the wheel-radius
    scale) — the Pioneer's box body, wheels and track as the MJCF declares them."""
    pytest.importorskip("mujoco")
    view = pytest.importorskip("zentrack.components.view")
    from zentrack.config.scenario import load_scenario
    from zentrack.physics.dimensions import dimensions
    from zentrack.physics.options import parse_options

    d = dimensions(parse_options({}))
    assert (d.wheel_radius, d.track) == pytest.approx((0.0975, 0.357))
    # the box geom "body": 455 × 280 mm, centred 4 cm behind the axle
    box = ((0.1875, 0.14), (-0.2675, 0.14), (-0.2675, -0.14), (0.1875, -0.14))
    assert flat(d.footprint) == pytest.approx(flat(box))
    big = dimensions(parse_options({"wheel_radius_scale": 1.2}))
    assert big.wheel_radius == pytest.approx(1.2 * 0.0975) and big.track == pytest.approx(0.357)
    tb = dimensions(parse_options({"model": "turtlebot"}))
    assert (tb.wheel_radius, tb.track) == pytest.approx((0.033, 0.16))
    root = Path(__file__).resolve().parents[1]
    sc = load_scenario(root / "deploy" / "mujoco_circle.toml")
    b = view.bodies(sc)
    assert set(b) == {"fixed", "paper", "fl"}
    assert b["fl"] == vc.Body(d.footprint, d.wheel_radius, d.wheel_width, d.track, "mujoco p3dx")
    assert view.body_of(load_scenario(root / "deploy" / "sim_circle.toml").robots[0]) is (
        vc.DEFAULT_BODY
    )


def _varint(b: bytes, i: int) -> tuple[int, int]:
    n = shift = 0
    while True:
        c = b[i]
        i += 1
        n |= (c & 0x7F) << shift
        shift += 7
        if not c & 0x80:
            return n, i


def pb_fields(b: bytes) -> dict[int, list[object]]:
    """Protobuf wire format: field number → values (varints, doubles, bytes)."""
    import struct

    out: dict[int, list[object]] = {}
    i = 0
    while i < len(b):
        key, i = _varint(b, i)
        num, wt = key >> 3, key & 7
        if wt == 0:
            v, i = _varint(b, i)
        elif wt == 1:
            v, i = struct.unpack("<d", b[i : i + 8])[0], i + 8
        elif wt == 2:
            n, i = _varint(b, i)
            v, i = b[i : i + n], i + n
        elif wt == 5:
            v, i = struct.unpack("<f", b[i : i + 4])[0], i + 4
        else:
            raise ValueError(f"wire type {wt}")
        out.setdefault(num, []).append(v)
    return out


def pb_schema(data: bytes) -> dict[str, dict[str, tuple[int, str]]]:
    """A FileDescriptorSet: message name → field name → (number, message type or "")."""
    msgs: dict[str, dict[str, tuple[int, str]]] = {}
    for f in pb_fields(data).get(1, []):
        fd = pb_fields(f)  # type: ignore[arg-type]
        pkg = fd.get(2, [b""])[0].decode()  # type: ignore[union-attr]
        for m in fd.get(4, []):
            md = pb_fields(m)  # type: ignore[arg-type]
            name = f"{pkg}.{md[1][0].decode()}"  # type: ignore[union-attr]
            fields = {}
            for fl in md.get(2, []):
                fl_ = pb_fields(fl)  # type: ignore[arg-type]
                tn = fl_.get(6, [b""])[0].decode().lstrip(".")  # type: ignore[union-attr]
                fields[fl_[1][0].decode()] = (int(fl_[3][0]), tn)  # type: ignore[union-attr, arg-type]
            msgs[name] = fields
    return msgs


def pb_decode(b: bytes, typ: str, schema: dict[str, dict[str, tuple[int, str]]]) -> dict:
    """A message as {field name: [values]}, nested messages decoded."""
    raw = pb_fields(b)
    out: dict[str, list[object]] = {}
    for name, (num, tn) in schema[typ].items():
        vals = raw.get(num, [])
        if tn in schema:
            vals = [pb_decode(v, tn, schema) for v in vals]  # type: ignore[arg-type]
        elif tn == "" and vals and isinstance(vals[0], bytes):
            vals = [v.decode() for v in vals]  # type: ignore[union-attr]
        out[name] = vals
    return out


def test_scene_update_carries_footprint_wheels_and_truth() -> None:
    """The SceneUpdate read back through its own advertised schema."""
    view = pytest.importorskip("zentrack.components.view")
    from foxglove.messages import SceneUpdate

    msgs = [(K.pose, pose(1)), (K.truth, truth(1))]
    _, outs = run_body(msgs)
    sc = [o.data for o in outs if o.topic == "/r1/scene"][-1]
    schema = pb_schema(SceneUpdate.get_schema().data)
    upd = pb_decode(view.scene_update(sc).encode(), "foxglove.SceneUpdate", schema)
    ents = {e["id"][0]: e for e in upd["entities"]}  # type: ignore[index]
    assert {"r1/footprint", "r1/left_wheel", "r1/right_wheel", "r1/truth", "r1/base"} <= set(ents)

    def xy(p: dict) -> tuple[float, float]:
        return (p["x"][0] if p["x"] else 0.0, p["y"][0] if p["y"] else 0.0)

    (line,) = ents["r1/footprint"]["lines"]
    assert flat(xy(p) for p in line["points"]) == pytest.approx(flat(sc.footprint))
    for side, wh in zip(("left", "right"), sc.wheels, strict=True):
        (cube,) = ents[f"r1/{side}_wheel"]["cubes"]
        size = cube["size"][0]
        assert (size["x"][0], size["y"][0], size["z"][0]) == pytest.approx((0.1, 0.02, 0.1))
        assert xy(cube["pose"][0]["position"][0]) == pytest.approx((wh.x, wh.y))
    (tline,) = ents["r1/truth"]["lines"]
    assert flat(xy(p) for p in tline["points"]) == pytest.approx(flat(sc.truth_footprint or ()))
    colors = {k: ents[k]["lines"][0]["color"][0] for k in ("r1/footprint", "r1/truth")}
    assert colors["r1/footprint"] != colors["r1/truth"]  # drawn apart


# -- the layout (components/view_layout.py, deploy/foxglove/zentrack-layout.json) ------------


def test_layout_file_is_current_and_reads_the_views_channels() -> None:
    vl = pytest.importorskip("zentrack.components.view_layout")
    root = Path(__file__).resolve().parents[1]
    text = (root / vl.LAYOUT_FILE).read_text()
    assert text == vl.layout_json(), "regenerate: zentrack view --write-layout " + str(
        vl.LAYOUT_FILE
    )
    doc = json.loads(text)
    assert doc["variables"] == {"robot": "r1"}
    values = re.findall(r'"value": "([^"]+)"', text)
    assert len(values) >= 12
    fields = vc.SCHEMAS["tracking"]["properties"]
    for v in values:
        m = re.fullmatch(r"/tracking\{robot==\$robot\}\.(\w+)", v)
        assert m and m.group(1) in fields, v
    panels = re.findall(r'"panelType": "(\w+)"', text)
    assert sorted(set(panels)) == ["Log", "Plot", "StateTransitions", "ThreeDee"]
    assert '"/scene"' in text and '"topicToRender": "/events"' in text


# -- launch --view: the child (deploy/launch/children.py, pure data) and the flag ---------------------


def test_launch_view_child_and_flag(tmp_path) -> None:
    from zentrack.config.scenario import load_scenario
    from zentrack.deploy.launch.children import Children
    from zentrack.deploy.launch.cli import build_parser, prepare

    root = Path(__file__).resolve().parents[1]
    scenario = root / "deploy" / "sim_circle.toml"
    sc = load_scenario(scenario)
    _, workers, _ = Children(sc, tmp_path, "tcp/127.0.0.1:7447").build()
    assert not [c for c in workers if c.kind == "view"]
    _, workers, _ = Children(sc, tmp_path, "tcp/127.0.0.1:7447", view=9000).build()
    (view,) = [c for c in workers if c.kind == "view"]
    assert view.argv[:5] == ["view", "--bind", "127.0.0.1", "--ws-port", "9000"]
    assert "--robot" not in view.argv and "tcp/127.0.0.1:7447" in view.argv
    i = view.argv.index("--scenario")  # the robots' sizes: the run's resolved scenario
    assert view.argv[i + 1] == str(tmp_path / "scenario.json")
    # no token (the launcher waits for its ready line), nothing it answers or puts
    assert (view.tokens, view.outputs, view.inputs, view.restart) == ((), (), (), False)

    ap = build_parser()
    assert ap.parse_args([str(scenario)]).view is None
    assert ap.parse_args([str(scenario), "--view"]).view == 8765
    args = ap.parse_args([str(scenario), "--view", "9001", "--secure", "--out", str(tmp_path)])
    assert args.view == 9001
    prepared = prepare(args)  # a secure run can be watched: the view has a read-only identity
    assert prepared[0].secure
