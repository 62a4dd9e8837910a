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
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

from zentrack.components.common import (
    SeqPublisher,
    StopSignal,
    add_common_args,
    setup_logging,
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
from zentrack.control.laws import Controller, PoseIn, RefIn, finite_answer, laws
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
from zentrack.options import Parser

#: realtime: a pair whose pose waited longer than this many periods is stale (not answered)
STALE_TICKS = 3.0


def build_controller(args: argparse.Namespace, robot_name: str) -> tuple[str, str, Controller]:
    """(name, law, Controller) of ``robot_name`` from the scenario entry and/or the flags."""
    overrides = dict(parse_param(p) for p in args.param)
    if args.scenario:
        sc = load_scenario_arg(args.scenario, args.overrides)
        robot = sc.robot(robot_name)
        T = sc.T if args.T is None else args.T
        by_name = {c.name: c for c in robot.controllers}
        name = args.controller_name or args.law
        if name not in by_name and args.law is None:
            raise ValueError(
                f"robot {robot_name!r} has no controller {name!r} (has {sorted(by_name)})"
            )
        entry = by_name.get(name)
        law = args.law or (entry.law if entry is not None else "")
        params = dict(entry.params) if entry is not None and entry.law == law else {}
    else:
        if args.law is None:
            raise ValueError("--law is required without --scenario")
        robot, T = RobotSpec(name=robot_name), args.T or T_DEFAULT
        law, name, params = args.law, args.controller_name or args.law, {}
    spec = ControllerSpec(name=name, law=law, params={**params, **overrides})
    p = law_params(robot, spec, T)
    args.T = T  # the period in use (the staleness bound is counted in periods)
    return name, law, Controller(laws()[law], p)


class ControllerNode(RobotNode):
    """One robot's controller in a process: its law and pairing, its publishers and callbacks
    (a process serves one robot, or several with ``--robot r1,r2``: one node each)."""

    component = "controller"

    def __init__(
        self,
        session: Any,
        args: argparse.Namespace,
        robot: str,
        built: tuple[str, str, Controller],
        stop: StopSignal,
        log: Any,
    ) -> None:
        name, self.law, self.ctrl = built  # build_controller(args, robot)'s
        super().__init__(session, Keys(robot, args.prefix), name, stop, log)
        stale_after = args.stale_ticks * args.T if args.timing == "realtime" else math.inf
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


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="zentrack controller", description=__doc__)
    add_common_args(ap, several=True)
    add_scenario_args(ap)
    ap.add_argument("--law", choices=sorted(laws()), default=None, help="registered control law")
    ap.add_argument(
        "--controller-name",
        default=None,
        help="the cmd/<name> key and liveliness name (default: the law)",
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
        default=STALE_TICKS,
        metavar="N",
        help="realtime: do not answer a pose whose reference arrived more than N periods "
        "after it (default %(default)g)",
    )
    args = ap.parse_args(argv)
    log = setup_logging(args.log_level, f"{args.robot}/{args.controller_name or args.law}")
    try:
        # every robot's controller built (its configuration checked) before anything starts
        built = {robot: build_controller(args, robot) for robot in robot_names(args.robot)}
        for robot, (name, _, _) in built.items():
            Keys(robot, args.prefix).cmd(name)
        if not args.stale_ticks > 0:
            raise ValueError(f"--stale-ticks: must be > 0, got {args.stale_ticks}")
    except (ValueError, KeyError, TypeError) as e:
        log.error("%s", e)
        return 2
    return serve_nodes(
        args,
        log,
        lambda session, stop: [
            ControllerNode(session, args, r, b, stop, log) for r, b in built.items()
        ],
    )


if __name__ == "__main__":
    sys.exit(main())
