"""``zentrack view [--robot a,b] [--bind ADDR] [--ws-port PORT]``: the run live in Foxglove.

Subscribes to every robot's keys under the prefix (one subscriber on ``<prefix>/**``, routed
by :func:`~zentrack.messages.wire.parse_key`), decodes them strictly (a malformed sample is
dropped and counted) and serves them with the Foxglove SDK's WebSocket server (protocol
``foxglove.sdk.v1``): the channels of components/view_core.py, created as robots appear.
Open ``ws://ADDR:PORT`` in Foxglove (or the layout ``deploy/foxglove/zentrack-layout.json``).

Read-only: the view declares no publisher and no liveliness token (the launcher waits for
its ``ZENTRACK_READY view ws://…`` line, the logger's drain never waits for it) — nothing it
does can reach the run's keys.  In a secure run (``launch --secure --view``) it connects with
the plan's ``view`` identity, which the router's ACL lets subscribe and receive, never put or
declare a token (components/security.py).  A scene (whole paths) is rendered only for a client that
subscribed to it, at most ``--scene-rate`` per second and robot.  On SIGINT/SIGTERM it stops
the server, closes the session and prints its ``ZENTRACK_SUMMARY`` line.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import threading
import time
from pathlib import Path
from typing import Any

import foxglove
from foxglove.channels import LogChannel, PoseInFrameChannel, SceneUpdateChannel
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    Point3,
    Pose,
    PoseInFrame,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from zentrack.components.common import (
    Rejections,
    StopSignal,
    payload_bytes,
    print_summary,
    setup_logging,
    zenoh_config,
)
from zentrack.components.liverun import add_live_args, open_live, resolve_run
from zentrack.components.node import Counts, load_scenario_arg, robot_names
from zentrack.components.router import READY_TAG
from zentrack.components.view_core import (
    BASE,
    DEFAULT_BODY,
    JSON_KINDS,
    LOG,
    SCENE,
    SCHEMAS,
    BaseFrame,
    Body,
    LogLine,
    Out,
    RobotState,
    Scene,
    step,
    wanted,
)
from zentrack.components.view_layout import layout_json
from zentrack.messages.wire import (
    TOPIC_TYPES,
    WireError,
    all_keys,
    check_prefix,
    decode,
    parse_key,
    robot_of,
)
from zentrack.options import Parser, add_renamed, examples, fail

PROG = "zentrack view"
DESCRIPTION = """\
A live run in Foxglove: every robot's keys under the prefix, decoded (a
malformed sample dropped and counted), served on a Foxglove WebSocket; open
ws://ADDR:PORT in Foxglove (layout: deploy/foxglove/zentrack-layout.json).
Read-only: it publishes nothing and declares no token.  Prints
"ZENTRACK_READY view ws://..." once serving.  Details: docs/live-view.md."""

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
FRAME = "world"

# ---------------------------------------------------------------------------------------------
# view messages -> Foxglove well-known messages
# ---------------------------------------------------------------------------------------------


def stamp_ts(stamp: float) -> Timestamp:
    """The run's stamp (s) as a Foxglove timestamp (negative stamps read as 0)."""
    ns = max(0, round(stamp * 1e9))
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def yaw(theta: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def _line(
    points: tuple[tuple[float, float], ...],
    color: Color,
    z: float,
    kind: LinePrimitiveLineType = LinePrimitiveLineType.LineStrip,
) -> LinePrimitive:
    return LinePrimitive(
        type=kind,
        thickness=0.02,
        points=[Point3(x=x, y=y, z=z) for x, y in points],
        color=color,
    )


def _dot(p: tuple[float, float], color: Color, size: float = 0.07) -> SpherePrimitive:
    return SpherePrimitive(
        pose=Pose(position=Vector3(x=p[0], y=p[1], z=0.0), orientation=yaw(0.0)),
        size=Vector3(x=size, y=size, z=size),
        color=color,
    )


REF_COLOR = Color(r=0.2, g=0.5, b=1.0, a=1.0)
DRIVEN_COLOR = Color(r=1.0, g=0.55, b=0.1, a=1.0)
H_COLOR = Color(r=0.1, g=0.8, b=0.3, a=1.0)
BASE_COLOR = Color(r=0.9, g=0.9, b=0.9, a=1.0)
WHEEL_COLOR = Color(r=0.15, g=0.15, b=0.15, a=1.0)
#: the ground truth (a physics robot publishing odometry): magenta, apart from the measured body
TRUTH_COLOR = Color(r=1.0, g=0.2, b=0.8, a=1.0)


def scene_update(sc: Scene) -> SceneUpdate:
    """A robot's :class:`Scene` as entities ``<robot>/reference_path``, ``…/driven_path``,
    ``…/reference``, ``…/h``, ``…/base`` (arrow along the heading, name label),
    ``…/footprint`` (the chassis outline at the measured pose), ``…/left_wheel`` and
    ``…/right_wheel`` (boxes: diameter × width × diameter) and, with a ground truth,
    ``…/truth`` (its outline and heading arrow, magenta)."""
    ts = stamp_ts(sc.stamp)

    def entity(name: str, **prims: Any) -> SceneEntity:
        return SceneEntity(timestamp=ts, frame_id=FRAME, id=f"{sc.robot}/{name}", **prims)

    x, y, th = sc.base
    base_pose = Pose(position=Vector3(x=x, y=y, z=0.0), orientation=yaw(th))
    entities = [
        entity("reference_path", lines=[_line(sc.reference_path, REF_COLOR, 0.0)]),
        entity("driven_path", lines=[_line(sc.driven_path, DRIVEN_COLOR, 0.005)]),
        entity(
            "base",
            arrows=[
                ArrowPrimitive(
                    pose=base_pose,
                    shaft_length=0.2,
                    shaft_diameter=0.04,
                    head_length=0.08,
                    head_diameter=0.1,
                    color=BASE_COLOR,
                )
            ],
            texts=[
                TextPrimitive(
                    pose=Pose(position=Vector3(x=x, y=y, z=0.15), orientation=yaw(0.0)),
                    billboard=True,
                    font_size=14.0,
                    scale_invariant=True,
                    color=BASE_COLOR,
                    text=sc.robot,
                )
            ],
        ),
    ]
    if sc.footprint:
        loop = LinePrimitiveLineType.LineLoop
        entities.append(
            entity("footprint", lines=[_line(sc.footprint, BASE_COLOR, 0.01, loop)])
        )
    for side, wh in zip(("left", "right"), sc.wheels, strict=False):
        cube = CubePrimitive(
            pose=Pose(
                position=Vector3(x=wh.x, y=wh.y, z=wh.diameter / 2), orientation=yaw(wh.theta)
            ),
            size=Vector3(x=wh.diameter, y=wh.width, z=wh.diameter),
            color=WHEEL_COLOR,
        )
        entities.append(entity(f"{side}_wheel", cubes=[cube]))
    if sc.truth is not None:
        tx, ty, tth = sc.truth
        loop = LinePrimitiveLineType.LineLoop
        entities.append(
            entity(
                "truth",
                lines=[_line(sc.truth_footprint or (), TRUTH_COLOR, 0.012, loop)],
                arrows=[
                    ArrowPrimitive(
                        pose=Pose(position=Vector3(x=tx, y=ty, z=0.0), orientation=yaw(tth)),
                        shaft_length=0.2,
                        shaft_diameter=0.03,
                        head_length=0.08,
                        head_diameter=0.08,
                        color=TRUTH_COLOR,
                    )
                ],
            )
        )
    if sc.reference is not None:
        entities.append(entity("reference", spheres=[_dot(sc.reference, REF_COLOR)]))
    if sc.h is not None:
        entities.append(entity("h", spheres=[_dot(sc.h, H_COLOR, 0.05)]))
    return SceneUpdate(entities=entities)


def body_of(robot: Any) -> Body:
    """A scenario robot's body as drawn: a ``mujoco`` robot's from its model with its world
    (physics/dimensions.py: wheel radius, width, track, the chassis box), any other the
    generic diff-drive base (``view_core.DEFAULT_BODY``).  ``ValueError`` for bad options."""
    if getattr(robot, "backend", "sim") != "mujoco":
        return DEFAULT_BODY
    # imported here, not at the top: numpy only when this runs
    from zentrack.config.backends import backends

    # imported here, not at the top: mujoco, numpy only when this runs
    from zentrack.physics.dimensions import dimensions

    opts = backends()["mujoco"].options(robot.backend_options)
    d = dimensions(opts)
    return Body(d.footprint, d.wheel_radius, d.wheel_width, d.track, f"mujoco {opts.model}")


def bodies(sc: Any) -> dict[str, Body]:
    """Every robot's body (:func:`body_of`) of a loaded scenario."""
    return {r.name: body_of(r) for r in sc.robots}


def pose_in_frame(b: BaseFrame) -> PoseInFrame:
    return PoseInFrame(
        timestamp=stamp_ts(b.stamp),
        frame_id=FRAME,
        pose=Pose(position=Vector3(x=b.x, y=b.y, z=0.0), orientation=yaw(b.theta)),
    )


#: view_core's levels (foxglove LogLevel values) -> the SDK's enum members
LOG_LEVELS = {
    0: LogLevel.Unknown,
    1: LogLevel.Debug,
    2: LogLevel.Info,
    3: LogLevel.Warning,
    4: LogLevel.Error,
    5: LogLevel.Fatal,
}


def log_message(line: LogLine) -> Log:
    return Log(
        timestamp=stamp_ts(line.stamp),
        level=LOG_LEVELS.get(line.level, LogLevel.Unknown),
        message=line.message,
        name=line.name,
    )


# ---------------------------------------------------------------------------------------------
# the Foxglove side
# ---------------------------------------------------------------------------------------------


class Channels:
    """The Foxglove channels, created on their first message (a new robot or controller is
    advertised to connected clients as it appears)."""

    def __init__(self, context: foxglove.Context, scene_rate: float) -> None:
        self.context = context
        self.min_scene_gap = 1.0 / scene_rate if scene_rate > 0 else 0.0
        self.channels: dict[str, Any] = {}
        self.sent: dict[str, int] = {}
        self._last_scene: dict[str, float] = {}

    def _channel(self, out: Out) -> Any:
        ch = self.channels.get(out.topic)
        if ch is None:
            ctx = self.context
            if out.kind in JSON_KINDS:
                ch = foxglove.Channel(out.topic, schema=SCHEMAS[out.kind], context=ctx)
            elif out.kind == SCENE:
                ch = SceneUpdateChannel(out.topic, context=ctx)
            elif out.kind == BASE:
                ch = PoseInFrameChannel(out.topic, context=ctx)
            elif out.kind == LOG:
                ch = LogChannel(out.topic, context=ctx)
            else:  # pragma: no cover - view_core's kinds are all above
                raise ValueError(f"unknown view kind {out.kind!r}")
            self.channels[out.topic] = ch
        return ch

    def publish(self, out: Out, now: float) -> None:
        ch = self._channel(out)
        if out.kind == SCENE:  # whole paths: only for a subscriber, rate-limited
            if not ch.has_sinks() or now - self._last_scene.get(out.topic, -math.inf) < (
                self.min_scene_gap
            ):
                return
            self._last_scene[out.topic] = now
            ch.log(scene_update(out.data))
        elif out.kind == BASE:
            ch.log(pose_in_frame(out.data))
        elif out.kind == LOG:
            ch.log(log_message(out.data))
        else:
            ch.log(json.dumps(out.data).encode())
        self.sent[out.topic] = self.sent.get(out.topic, 0) + 1


class View:
    """The Zenoh side: one callback for every sample under the prefix."""

    def __init__(
        self,
        prefix: str,
        only: frozenset[str] | None,
        channels: Channels,
        log: Any,
        robot_bodies: dict[str, Body] | None = None,
    ) -> None:
        self.prefix = prefix
        #: the robots' bodies from the scenario (a robot not in it: the default body)
        self.bodies = robot_bodies or {}
        self.only = only
        self.channels = channels
        self.rejections = Rejections(log)
        #: view messages the SDK refused (per Foxglove topic)
        self.unsent = Rejections(log)
        self.received = Counts()
        self.ignored = 0
        self.states: dict[str, RobotState] = {}
        self.lock = threading.Lock()

    def on_sample(self, sample: Any) -> None:
        key = str(sample.key_expr)
        if not wanted(robot_of(key, self.prefix), self.only):
            with self.lock:
                self.ignored += 1
            return
        self.received.add(key)
        try:  # a wildcard or an invalid name in the key, an unknown topic
            parsed = parse_key(key, self.prefix)
        except WireError as e:
            self.rejections.reject(key, e)
            return
        try:
            msg = decode(TOPIC_TYPES[parsed.topic], payload_bytes(sample))
        except WireError as e:
            self.rejections.reject(key, e)
            return
        except Exception as e:  # any other bad sample is still no crash
            self.rejections.reject(key, f"{type(e).__name__}: {e}")
            return
        with self.lock:
            st = self.states.get(parsed.robot) or RobotState(
                parsed.robot, body=self.bodies.get(parsed.robot, DEFAULT_BODY)
            )
            try:
                self.states[parsed.robot], outs = step(st, parsed, msg)
            except Exception as e:  # a message the core cannot show: dropped, counted
                self.rejections.reject(key, f"view: {type(e).__name__}: {e}")
                return
            now = time.monotonic()
            for out in outs:
                try:
                    self.channels.publish(out, now)
                except Exception as e:  # a value Foxglove refuses: count it, go on
                    self.unsent.reject(out.topic, f"{type(e).__name__}: {e}")


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(
        prog=PROG,
        description=DESCRIPTION,
        epilog=examples(
            "zentrack view --run runs/hotswap-20260101-120000",
            "zentrack view --connect tcp/127.0.0.1:7447 --robot r1,r2 --ws-port 9000",
            "zentrack launch deploy/sim_circle.toml --view   # started by the launch",
        ),
    )
    add_live_args(ap, name=True)
    # the launcher's view child (deploy/launch/children.py, its common flags) still passes --timing:
    # parsed, hidden and unused until it stops passing it
    ap.add_argument("--timing", help=argparse.SUPPRESS)
    ap.add_argument(
        "--robot",
        default=None,
        metavar="NAMES",
        help="show only these robots (a,b; default: every robot under the prefix)",
    )
    ap.add_argument(
        "--bind",
        default=DEFAULT_HOST,
        metavar="ADDR",
        help=f"the WebSocket's address (default {DEFAULT_HOST}; 0.0.0.0: every interface)",
    )
    ap.add_argument(
        "--ws-port",
        type=int,
        default=DEFAULT_PORT,
        metavar="PORT",
        help=f"the WebSocket's port (default {DEFAULT_PORT}; 0: a free one)",
    )
    add_renamed(ap, "--host", "--bind ADDR", "bind")  # the old spellings (issue 25)
    add_renamed(ap, "--port", "--ws-port PORT", "ws_port", type=int)
    ap.add_argument(
        "--write-layout",
        default=None,
        metavar="FILE",
        help="write the Foxglove layout (deploy/foxglove/zentrack-layout.json) to FILE and exit",
    )
    ap.add_argument(
        "--scenario",
        default=None,
        metavar="FILE",
        help="the run's scenario (.toml, or the launcher's scenario.json; default: the run "
        "folder's scenario.json, when there is one): robots drawn to their model's size",
    )
    ap.add_argument(
        "--scene-rate",
        type=float,
        default=10.0,
        metavar="HZ",
        help="render each robot's scene at most this often (default 10; 0: every pose)",
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.write_layout:
        with open(args.write_layout, "w", encoding="utf-8") as f:
            f.write(layout_json())
        return 0
    name = args.name or "view"
    log = setup_logging(args.log_level, f"view/{name}")
    try:
        check_prefix(args.prefix)
        only = frozenset(robot_names(args.robot)) if args.robot else None
    except (WireError, ValueError) as e:
        fail(PROG, str(e))
    resolve_run(args, PROG)  # before serving: a view of nothing is an error
    zenoh_config(args)  # a bad transport flag fails before the server starts
    scenario = args.scenario
    if scenario is None and args.run is not None and (Path(args.run) / "scenario.json").is_file():
        scenario = Path(args.run) / "scenario.json"
    robot_bodies: dict[str, Body] = {}
    if scenario is not None:
        # imported here, not at the top: numpy only when this runs
        from zentrack.config.scenario import ScenarioError

        try:
            robot_bodies = bodies(load_scenario_arg(scenario))
        except (ScenarioError, ValueError) as e:
            fail(PROG, f"--scenario {scenario}: {e}")
    stop = StopSignal()
    context = foxglove.Context()
    view = View(args.prefix, only, Channels(context, args.scene_rate), log, robot_bodies)
    try:
        server = foxglove.start_server(
            name=f"zentrack {args.prefix}", host=args.bind, port=args.ws_port, context=context
        )
    except Exception as e:  # the port is taken, a bad address
        print(f"{PROG}: cannot serve on {args.bind}:{args.ws_port}: {e}", file=sys.stderr)
        return 1
    url = f"ws://{args.bind}:{server.port}"
    try:
        with open_live(args, PROG) as session:
            sub = session.declare_subscriber(all_keys(args.prefix), view.on_sample)
            print(f"{READY_TAG} view {url}", flush=True)
            log.info("serving %s/** on %s (Foxglove: open connection, %s)", args.prefix, url, url)
            stop.wait()
            log.info("stopping (signal %s)", stop.signum)
            with contextlib.suppress(Exception):
                sub.undeclare()
    finally:
        with contextlib.suppress(Exception):
            server.stop()
    print_summary(
        "view",
        name,
        url=url,
        robots=sorted(view.states),
        bodies={n: b.source for n, b in robot_bodies.items()},
        published={},
        received=view.received.snapshot(),
        rejected=dict(view.rejections.counts),
        ignored=view.ignored,
        unsent=dict(view.unsent.counts),
        sent=dict(view.channels.sent),
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
