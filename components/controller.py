"""``zentrack controller --robot r1 --law fixed --controller-name fixed``: one controller process.

Pairs every Pose with the Reference that answers it (``reference.pose_seq == pose.seq``; the
rules — first reference wins, later duplicates refused and counted, seq order, staleness — are
:mod:`zentrack.control.pairing`'s), steps the law once per pair, and publishes ControllerState
on ``state/<name>`` then Twist on ``cmd/<name>`` (``pose_seq`` = the pose answered).  Law
parameters come from ``--scenario FILE --robot R`` (the controller entry named
``--controller-name``) and/or ``--param k=v``; the robot's ``a``, the run's ``T`` and the
velocity limits are injected where the law has such fields (as in the in-process simulation).

Realtime: a pair whose pose arrived more than ``--stale-ticks`` periods before its reference
is not answered (counted ``stale``): after a frozen trajectory comes back, its backlog of
references for old poses must not turn into commands for a robot that has moved on; the
robot's deadman covers the gap.  Lockstep never drops a pair (the robot waits for it).
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
import tomllib
from typing import Any

from zentrack.components.common import (
    Rejections,
    SeqPublisher,
    StopSignal,
    add_common_args,
    decode_or_reject,
    open_session,
    print_summary,
    setup_logging,
    zenoh_config,
)
from zentrack.components.node import Counts, add_scenario_args, load_scenario_arg
from zentrack.control.kinematics import T_DEFAULT
from zentrack.control.laws import Controller, PoseIn, RefIn, laws
from zentrack.control.pairing import Pair, Pairing
from zentrack.control.spec import ControllerSpec, RobotSpec, law_params
from zentrack.messages.wire import (
    EVENT_DONE,
    ControllerState,
    Event,
    Keys,
    Pose,
    Reference,
    Twist,
    event_source,
)

#: realtime: a pair whose pose waited longer than this many periods is stale (not answered)
STALE_TICKS = 3.0


def parse_param(text: str) -> tuple[str, Any]:
    if "=" not in text:
        raise ValueError(f"--param {text!r}: expected name=value")
    k, v = text.split("=", 1)
    try:
        value = tomllib.loads(f"v = {v.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = v.strip()
    return k.strip(), value


def build_controller(args: argparse.Namespace) -> tuple[str, str, Controller]:
    """(name, law, Controller) from the scenario entry and/or the flags."""
    overrides = dict(parse_param(p) for p in args.param)
    if args.scenario:
        sc = load_scenario_arg(args.scenario, args.overrides)
        robot = sc.robot(args.robot)
        T = sc.T if args.T is None else args.T
        by_name = {c.name: c for c in robot.controllers}
        name = args.controller_name or args.law
        if name not in by_name and args.law is None:
            raise ValueError(
                f"robot {args.robot!r} has no controller {name!r} (has {sorted(by_name)})"
            )
        entry = by_name.get(name)
        law = args.law or (entry.law if entry is not None else "")
        params = dict(entry.params) if entry is not None and entry.law == law else {}
    else:
        if args.law is None:
            raise ValueError("--law is required without --scenario")
        robot, T = RobotSpec(name=args.robot), args.T or T_DEFAULT
        law, name, params = args.law, args.controller_name or args.law, {}
    spec = ControllerSpec(name=name, law=law, params={**params, **overrides})
    p = law_params(robot, spec, T)
    args.T = T  # the period in use (the staleness bound is counted in periods)
    return name, law, Controller(laws()[law], p)


def _finite_extra(extra: dict[str, float]) -> dict[str, float]:
    return {k: float(v) for k, v in extra.items() if math.isfinite(float(v))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="zentrack controller", description=__doc__)
    add_common_args(ap)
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
        name, law, ctrl = build_controller(args)
        keys = Keys(args.robot, args.prefix)
        keys.cmd(name)
        if not args.stale_ticks > 0:
            raise ValueError(f"--stale-ticks: must be > 0, got {args.stale_ticks}")
    except (ValueError, KeyError, TypeError) as e:
        log.error("%s", e)
        return 2
    stale_after = args.stale_ticks * args.T if args.timing == "realtime" else math.inf

    stop = StopSignal()
    rejections = Rejections(log)
    received = Counts()
    lock = threading.Lock()
    pairing: Pairing[Pose, Reference] = Pairing(stale_after=stale_after)
    stats = {"answered": 0, "nonfinite": 0, "errors": 0}

    with open_session(zenoh_config(args)) as session:
        state_pub = SeqPublisher(session, keys.state(name))
        cmd_pub = SeqPublisher(session, keys.cmd(name))
        ev_pub = SeqPublisher(session, keys.event)
        last_stamp = [0.0]

        def answer(pair: Pair[Pose, Reference] | None) -> None:
            # under lock: both halves of one tick are here and not stale
            if pair is None:
                return
            k, pose, ref = pair
            last_stamp[0] = pose.stamp
            try:
                out = ctrl.step(
                    PoseIn(pose.x, pose.y, pose.theta, pose.v, pose.w),
                    RefIn(ref.t, ref.x, ref.y, ref.vx, ref.vy, ref.theta, ref.v, ref.w),
                )
            except Exception as e:  # a law error must not kill the process
                stats["errors"] += 1
                log.error("law %s failed on pose %d: %s", law, k, e)
                return
            if not all(math.isfinite(x) for x in (out.v, out.w, out.ex, out.ey, out.kx, out.ky)):
                stats["nonfinite"] += 1
                log.warning("non-finite output on pose %d: not published", k)
                return
            state_pub.put(
                ControllerState(
                    stamp=pose.stamp,
                    seq=state_pub.next_seq(),
                    controller=name,
                    ex=out.ex,
                    ey=out.ey,
                    kx=out.kx,
                    ky=out.ky,
                    law=law,
                    pose_seq=k,
                    extra=_finite_extra(out.extra),
                )
            )
            cmd_pub.put(
                Twist(
                    stamp=pose.stamp,
                    seq=cmd_pub.next_seq(),
                    v=out.v,
                    w=out.w,
                    controller=name,
                    pose_seq=k,
                )
            )
            stats["answered"] += 1

        def on_pose(sample) -> None:
            received.add(str(sample.key_expr))
            if stop.is_set():  # stopping: a backlog is not answered (the session is closing)
                return
            pose = decode_or_reject(Pose, sample, rejections)
            if pose is None:
                return
            with lock:
                answer(pairing.on_pose(pose.seq, pose, time.monotonic()))

        def on_ref(sample) -> None:
            received.add(str(sample.key_expr))
            if stop.is_set():  # stopping: a backlog is not answered (the session is closing)
                return
            ref = decode_or_reject(Reference, sample, rejections)
            if ref is None:
                return
            if ref.pose_seq is None:
                rejections.reject(str(sample.key_expr), "Reference without pose_seq")
                return
            with lock:
                answer(pairing.on_ref(ref.pose_seq, ref, time.monotonic()))

        subs = [
            session.declare_subscriber(keys.pose, on_pose),
            session.declare_subscriber(keys.reference, on_ref),
        ]
        token = session.liveliness().declare_token(keys.alive_controller(name))
        log.info("controller %s (law %s) for %s: %s", name, law, args.robot, ctrl.params)
        stop.wait()
        log.info("stopping (signal %s)", stop.signum)
        for s in subs:
            s.undeclare()
        with lock:  # the very last message: the logger's drain waits for it
            ev_pub.put(
                Event(
                    stamp=last_stamp[0],
                    seq=ev_pub.next_seq(),
                    kind=EVENT_DONE,
                    detail=f"answered {stats['answered']} poses",
                    source=event_source("controller", name),
                )
            )
        token.undeclare()
    print_summary(
        "controller",
        name,
        robot=args.robot,
        law=law,
        published={
            state_pub.key: state_pub.count,
            cmd_pub.key: cmd_pub.count,
            ev_pub.key: ev_pub.count,
        },
        received=received.snapshot(),
        rejected=dict(rejections.counts),
        **stats,
        **{k: v for k, v in pairing.stats.as_dict().items() if k != "paired"},
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
