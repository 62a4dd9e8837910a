"""``zentrack controller --robot r1 --law fixed --controller-name fixed``: one controller process.

Pairs every Pose with the Reference that answers it (``reference.pose_seq == pose.seq``; the
rules — first reference wins, later duplicates refused and counted, seq order, staleness — are
:mod:`zentrack.control.pairing`'s), steps the law once per pair, and publishes Twist on
``cmd/<name>`` (the robot waits for it), then ControllerState on ``state/<name>``
(``pose_seq`` = the pose answered).  Law
parameters come from ``--scenario FILE --robot R`` (the controller entry named
``--controller-name``) and/or ``--param k=v``; the robot's ``a``, the run's ``T`` and the
velocity limits are injected where the law has such fields (as in the in-process simulation).

Realtime: a pair whose pose arrived more than ``--stale-ticks`` periods before its reference
is not answered (counted ``stale``): after a frozen trajectory comes back, its backlog of
references for old poses must not turn into commands for a robot that has moved on; the
robot's deadman covers the gap.  Lockstep never drops a pair (the robot waits for it).

A step whose answer (or the law's new state) is not finite is not published (counted
``nonfinite``) and does not replace the law's state (counted ``state_kept``: the rule of
:func:`zentrack.control.laws.guarded_step`, the same in ``zentrack simulate``): one pair of
extreme but valid inputs costs that tick only.

``--robot r1,r2,…``: one process runs this controller for each robot (a
:class:`ControllerNode` each: its own law state, pairing, keys, token and summary line).

The flags (and ``--scenario``) are resolved once, in ``main``, into a :class:`ControllerConfig`;
``run(config)`` is the process.  A launched one gets that config as its one argument,
``--config-json JSON`` (components/kinds.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from typing import Annotated, Any, Literal

import msgspec

from zentrack.components.common import (
    SeqPublisher,
    SessionConfig,
    StopSignal,
    add_common_args,
    robots_label,
    session_config,
    setup_logging,
)
from zentrack.components.kinds import (
    ComponentKind,
    add_config_json,
    config_or_args,
    default_of,
)
from zentrack.components.node import (
    RobotNode,
    add_scenario_args,
    load_scenario_arg,
    robot_names,
    serve_nodes,
)
from zentrack.config.scenario import parse_param
from zentrack.control.kinematics import T_DEFAULT
from zentrack.control.laws import (
    Controller,
    PoseIn,
    RefIn,
    finite_answer,
    get_law,
    laws,
    make_params,
)
from zentrack.control.pairing import Pair, Pairing
from zentrack.control.spec import ControllerSpec, RobotSpec, law_params
from zentrack.messages.build import controller_state_message
from zentrack.messages.wire import (
    TOPIC_POSE,
    TOPIC_REFERENCE,
    Keys,
    Pose,
    Reference,
    Twist,
)
from zentrack.options import Parser, fail

#: realtime: a pair whose pose waited longer than this many periods is stale (not answered)
STALE_TICKS = 3.0


class ControllerRobot(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """One robot's law in a controller process."""

    robot: Annotated[str, msgspec.Meta(description="the robot answered")]
    law: Annotated[str, msgspec.Meta(description="the registered control law")]
    params: Annotated[
        dict[str, Any],
        msgspec.Meta(description="the law's parameters, resolved (the robot's a, T and limits in)"),
    ]


class ControllerConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """A controller process: one controller name, its law for each robot it serves."""

    session: SessionConfig
    name: Annotated[str, msgspec.Meta(description="the cmd/<name> key and liveliness name")]
    robots: Annotated[
        tuple[ControllerRobot, ...], msgspec.Meta(description="the robots served, in order")
    ]
    T: Annotated[float, msgspec.Meta(gt=0, description="control period (s)")]
    timing: Annotated[Literal["lockstep", "realtime"], msgspec.Meta(description="timing mode")]
    stale_ticks: Annotated[
        float,
        msgspec.Meta(gt=0, description="realtime: a pose older than this many periods is "
                     "not answered"),
    ] = STALE_TICKS  # fmt: skip


def controller_robot(
    sc: Any, robot_name: str, name: str | None, law: str | None, T: float | None,
    overrides: dict[str, Any] | None = None,
) -> tuple[str, ControllerRobot, float]:  # fmt: skip
    """(name, the robot's law and parameters, T) from the scenario entry (``sc``: a Scenario,
    or None: the law's defaults on a default robot), ``law`` (given: it wins over the entry's)
    and ``overrides``.  ``name``: the controller name (None: the law); ``T`` (None: the
    scenario's, else the default period)."""
    if sc is not None:
        robot = sc.robot(robot_name)
        T = sc.T if T is None else T
        by_name = {c.name: c for c in robot.controllers}
        name = name or law
        if name not in by_name and law is None:
            raise ValueError(
                f"robot {robot_name!r} has no controller {name!r} (has {sorted(by_name)})"
            )
        entry = by_name.get(name)
        law = law or (entry.law if entry is not None else "")
        params = dict(entry.params) if entry is not None and entry.law == law else {}
    else:
        if law is None:
            raise ValueError("--law is required without --scenario")
        robot, T = RobotSpec(name=robot_name), T or T_DEFAULT
        name, params = name or law, {}
    assert name is not None
    spec = ControllerSpec(name=name, law=law, params={**params, **(overrides or {})})
    p = dataclasses.asdict(law_params(robot, spec, T))  # every value, defaults included
    return name, ControllerRobot(robot_name, law, p), T


def controller_config(
    session: SessionConfig, sc: Any, robots: list[str], name: str | None, law: str | None,
    timing: str, T: float | None = None, overrides: dict[str, Any] | None = None,
    stale_ticks: float = STALE_TICKS,
) -> ControllerConfig:  # fmt: skip
    """The config of a controller process serving ``robots`` (the launcher's planner and the
    flags both build it here): each robot's law checked now."""
    entries = [controller_robot(sc, r, name, law, T, overrides) for r in robots]
    names, T_used = {n for n, _, _ in entries}, entries[0][2]
    (cname,) = names
    return ControllerConfig(session, cname, tuple(e for _, e, _ in entries), T_used,
                            timing, stale_ticks)  # type: ignore[arg-type]  # fmt: skip


class ControllerNode(RobotNode):
    """One robot's controller in a process: its law and pairing, its publishers and callbacks
    (a process serves one robot, or several with ``--robot r1,r2``: one node each)."""

    component = "controller"

    def __init__(
        self,
        session: Any,
        cfg: ControllerConfig,
        robot: ControllerRobot,
        ctrl: Controller,
        stop: StopSignal,
        log: Any,
    ) -> None:
        self.law, self.ctrl = robot.law, ctrl
        super().__init__(session, Keys(robot.robot, cfg.session.prefix), cfg.name, stop, log)
        stale_after = cfg.stale_ticks * cfg.T if cfg.timing == "realtime" else math.inf
        self.pairing: Pairing[Pose, Reference] = Pairing(stale_after=stale_after)
        self.stats = {"answered": 0, "nonfinite": 0, "errors": 0}
        self.cmd_pub = SeqPublisher(session, self.keys.cmd(self.name))
        self.state_pub = SeqPublisher(session, self.keys.state(self.name))
        self.publishers = [self.state_pub, self.cmd_pub]

    def topics(self) -> list[tuple[str, Any]]:
        return [(TOPIC_POSE, self.on_pose), (TOPIC_REFERENCE, self.on_ref)]

    def done_detail(self) -> str:
        return f"answered {self.stats['answered']} poses"

    def announce(self, session: Any) -> None:
        super().announce(session)
        self.log.info(
            "controller %s (law %s) for %s: %s", self.name, self.law, self.robot, self.ctrl.params
        )

    def counters(self) -> dict[str, Any]:
        pairing = {k: v for k, v in self.pairing.stats.as_dict().items() if k != "paired"}
        return {"law": self.law, **self.stats, "state_kept": self.ctrl.kept, **pairing}

    def answer(self, pair: Pair[Pose, Reference] | None) -> None:
        # under lock: both halves of one tick are here and not stale
        if pair is None:
            return
        k, pose, ref = pair
        self.last_stamp = pose.stamp
        try:
            out = self.ctrl.step(
                PoseIn(pose.x, pose.y, pose.theta, pose.v, pose.w),
                RefIn(ref.t, ref.x, ref.y, ref.vx, ref.vy, ref.theta, ref.v, ref.w),
            )
        except Exception as e:  # a law error must not kill the process
            self.stats["errors"] += 1
            self.log.error("law %s failed on pose %d: %s", self.law, k, e)
            return
        if not finite_answer(out):  # the law goes on from its state before this tick
            self.stats["nonfinite"] += 1
            self.log.warning("non-finite output on pose %d: not published", k)
            return
        # the command first: the robot waits for it; the state is the record
        self.cmd_pub.put(
            Twist(
                stamp=pose.stamp,
                seq=self.cmd_pub.next_seq(),
                v=out.v,
                w=out.w,
                controller=self.name,
                pose_seq=k,
            )
        )
        seq = self.state_pub.next_seq()
        self.state_pub.put(controller_state_message(out, pose.stamp, seq, self.name, self.law, k))
        self.stats["answered"] += 1

    def on_pose(self, sample: Any) -> None:
        pose = self.take(sample, Pose)
        if pose is None:
            return
        with self.lock:
            self.answer(self.pairing.on_pose(pose.seq, pose, time.monotonic()))

    def on_ref(self, sample: Any) -> None:
        ref = self.take(sample, Reference)
        if ref is None:
            return
        if ref.pose_seq is None:
            self.rejections.reject(str(sample.key_expr), "Reference without pose_seq")
            return
        with self.lock:
            self.answer(self.pairing.on_ref(ref.pose_seq, ref, time.monotonic()))


def build_parser() -> Parser:
    ap = Parser(
        prog="zentrack controller",
        description="One controller process (any registered law): pairs every Pose with the "
        "Reference\nthat answers it, steps the law once per pair, publishes Twist on "
        "cmd/<name>,\nthen ControllerState.  Started by zentrack launch.  Details: "
        "docs/runtime.md.",
        epilog="examples:\n  zentrack controller --scenario deploy/hotswap.toml --robot r1 "
        "--law mit\n  zentrack controller --robot r1 --law fixed -e "
        "tcp/127.0.0.1:7447",
    )
    add_config_json(ap)
    add_common_args(ap, several=True)
    add_scenario_args(ap)
    ap.add_argument("--law", choices=sorted(laws()), default=None, help="registered control law")
    ap.add_argument(
        "--controller-name",
        default=None,
        metavar="NAME",
        help="its cmd/<NAME> key and liveliness name (default: the law)",
    )
    ap.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="K=V",
        help="law parameter (repeatable), e.g. --param kx=1.0",
    )
    ap.add_argument("--T", type=float, default=None, help="control period (default: scenario)")
    ap.add_argument(
        "--stale-ticks",
        type=float,
        default=default_of(ControllerConfig, "stale_ticks"),
        metavar="N",
        help="realtime: skip a pose whose reference is N periods late (%(default)g)",
    )
    return ap


def config_of_args(args: argparse.Namespace) -> ControllerConfig:
    """The flags' config (``--scenario`` read once, here)."""
    if not args.stale_ticks > 0:
        raise ValueError(f"--stale-ticks: must be > 0, got {args.stale_ticks}")
    sc = load_scenario_arg(args.scenario, args.overrides) if args.scenario else None
    overrides = dict(parse_param(p) for p in args.param)
    return controller_config(
        session_config(args), sc, robot_names(args.robot), args.controller_name, args.law,
        args.timing, args.T, overrides, args.stale_ticks,
    )  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    cfg, args = config_or_args(build_parser(), argv, ControllerConfig)
    if cfg is None:
        assert args is not None
        setup_logging(args.log_level, f"{args.robot}/{args.controller_name or args.law}")
        try:
            cfg = config_of_args(args)
        except (ValueError, KeyError, TypeError) as e:
            fail("zentrack controller", str(e))
    return run(cfg)


def run(cfg: ControllerConfig) -> int:
    """The process of ``cfg``: every robot's controller built (its configuration checked)
    before anything starts, then one :class:`ControllerNode` each."""
    log = setup_logging(
        cfg.session.log_level, f"{robots_label(r.robot for r in cfg.robots)}/{cfg.name}"
    )
    try:
        built = [(r, Controller(get_law(r.law), make_params(r.law, r.params))) for r in cfg.robots]
        for r in cfg.robots:
            Keys(r.robot, cfg.session.prefix).cmd(cfg.name)
    except (ValueError, KeyError, TypeError) as e:
        fail("zentrack controller", str(e))
    return serve_nodes(
        cfg.session, log,
        lambda session, stop: [ControllerNode(session, cfg, r, c, stop, log) for r, c in built],
    )  # fmt: skip


KIND = ComponentKind("controller", ControllerConfig, run)


if __name__ == "__main__":
    sys.exit(main())
