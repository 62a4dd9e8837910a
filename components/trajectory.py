"""``zentrack trajectory --robot r1 --shape circle``: the trajectory generator of one robot.

Answers every Pose with a Reference sampled at the pose's stamp (``t = pose.stamp``,
``pose_seq = pose.seq``), so a controller can pair them by seq in both timing modes.  The curve
comes from flags, or from ``--scenario FILE --robot NAME`` (flags given explicitly win).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import threading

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
from zentrack.control.trajectories import SHAPE_DEFAULTS, SHAPES, TrajectoryParams, sample
from zentrack.messages.wire import EVENT_DONE, Event, Keys, Pose, Reference, event_source

_NUM_FIELDS = {f.name: f.type for f in dataclasses.fields(TrajectoryParams) if f.name != "shape"}


def trajectory_params(args: argparse.Namespace) -> TrajectoryParams:
    """Scenario's trajectory (if any), then the spec default of the shape, then explicit flags."""
    if args.scenario:
        base = load_scenario_arg(args.scenario, args.overrides).robot(args.robot).trajectory
        values = dataclasses.asdict(base)
    else:
        shape = args.shape or "circle"
        values = {"shape": shape, **SHAPE_DEFAULTS.get(shape, {})}
    if args.shape and args.shape != values["shape"]:
        values = {"shape": args.shape, **SHAPE_DEFAULTS.get(args.shape, {})}
    for name in _NUM_FIELDS:
        v = getattr(args, name)
        if v is not None:
            values[name] = v
    return TrajectoryParams(**values)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="zentrack trajectory", description=__doc__)
    add_common_args(ap)
    add_scenario_args(ap)
    ap.add_argument("--shape", choices=sorted(SHAPES), default=None, help="curve (default circle)")
    for name, tp in _NUM_FIELDS.items():
        ap.add_argument(
            f"--{name.replace('_', '-')}",
            dest=name,
            default=None,
            type=int if "int" in str(tp) else float,
            help=f"trajectory {name} (see zentrack.control.trajectories)",
        )
    args = ap.parse_args(argv)
    name = args.name or args.robot
    log = setup_logging(args.log_level, f"{args.robot}/trajectory")
    try:
        params = trajectory_params(args)
        keys = Keys(args.robot, args.prefix)
    except (ValueError, KeyError) as e:
        log.error("%s", e)
        return 2
    stop = StopSignal()
    rejections = Rejections(log)
    received = Counts()
    lock = threading.Lock()  # one answer at a time: seq order == pose order
    with open_session(zenoh_config(args)) as session:
        ref_pub = SeqPublisher(session, keys.reference)
        ev_pub = SeqPublisher(session, keys.event)
        last_stamp = [0.0]

        def on_pose(sample) -> None:
            received.add(str(sample.key_expr))
            if stop.is_set():  # stopping: a backlog is not answered (the session is closing)
                return
            pose = decode_or_reject(Pose, sample, rejections)
            if pose is None:
                return
            r = sample_ref(params, pose)
            with lock:
                last_stamp[0] = pose.stamp
                ref_pub.put(dataclasses.replace(r, seq=ref_pub.next_seq()))

        sub = session.declare_subscriber(keys.pose, on_pose)
        token = session.liveliness().declare_token(keys.alive("trajectory", name))
        log.info(
            "%s trajectory (period %g s) for %s, answering %s",
            params.shape,
            params.period,
            args.robot,
            keys.pose,
        )
        stop.wait()
        log.info("stopping (signal %s)", stop.signum)
        sub.undeclare()
        with lock:  # the very last message: the logger's drain waits for it
            ev_pub.put(
                Event(
                    stamp=last_stamp[0],
                    seq=ev_pub.next_seq(),
                    kind=EVENT_DONE,
                    detail=f"{ref_pub.count} references",
                    source=event_source("trajectory", name),
                )
            )
        token.undeclare()
    print_summary(
        "trajectory",
        name,
        robot=args.robot,
        published={ref_pub.key: ref_pub.count, ev_pub.key: ev_pub.count},
        received=received.snapshot(),
        rejected=dict(rejections.counts),
    )
    return 0


def sample_ref(params: TrajectoryParams, pose: Pose) -> Reference:
    """The Reference answering one Pose (seq filled in by the publisher)."""
    s = sample(params, pose.stamp)
    return Reference(
        stamp=pose.stamp,
        seq=0,
        t=s.t,
        x=s.x,
        y=s.y,
        vx=s.vx,
        vy=s.vy,
        theta=s.theta,
        v=s.v,
        w=s.w,
        shape=params.shape,
        pose_seq=pose.seq,
    )


if __name__ == "__main__":
    sys.exit(main())
