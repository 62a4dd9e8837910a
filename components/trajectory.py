"""``zentrack trajectory --robot r1 --shape circle``: the trajectory generator of one robot.

Answers every Pose with a Reference sampled at the pose's stamp (``t = pose.stamp``,
``pose_seq = pose.seq``), so a controller can pair them by seq in both timing modes.  The curve
comes from flags, or from ``--scenario FILE --robot NAME`` (flags given explicitly win).

``--lookahead N`` (default 1 in lockstep, 0 in realtime): pose k also publishes the references
of ticks up to k+N (sampled at tick·T; the reference depends on time only), each once, so a
controller holds tick k's reference before pose k arrives and answers at once — one hop less
per lockstep tick (control/lookahead.py).  Realtime keeps 0: a frozen generator must stop the
robot within the stop-time guarantee, not N ticks later.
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
from zentrack.control.kinematics import T_DEFAULT
from zentrack.control.lookahead import Ahead, plan
from zentrack.control.spec import n_ticks
from zentrack.control.trajectories import TrajectoryParams, sample, shapes
from zentrack.messages.wire import EVENT_DONE, Event, Keys, Pose, Reference, event_source

_NUM_FIELDS = {f.name: f.type for f in dataclasses.fields(TrajectoryParams) if f.name != "shape"}


def _defaults(shape: str) -> dict[str, float]:
    known = shapes()
    return dict(known[shape].defaults) if shape in known else {}


def trajectory_params(args: argparse.Namespace) -> TrajectoryParams:
    """Scenario's trajectory (if any), then the spec default of the shape, then explicit flags.
    Also settles ``args.T`` (flag, else the scenario's, else the default period) and
    ``args.last_tick`` (the scenario's last tick; None without a scenario)."""
    args.last_tick = None
    args.scenario_lookahead = None
    if args.scenario:
        sc = load_scenario_arg(args.scenario, args.overrides)
        base = sc.robot(args.robot).trajectory
        args.scenario_lookahead = sc.robot(args.robot).trajectory_lookahead
        args.T = sc.T if args.T is None else args.T
        args.last_tick = n_ticks(sc.duration, sc.T) - 1  # no reference beyond the run
        values = dataclasses.asdict(base)
    else:
        shape = args.shape or "circle"
        values = {"shape": shape, **_defaults(shape)}
    args.T = T_DEFAULT if args.T is None else args.T
    if args.shape and args.shape != values["shape"]:
        values = {"shape": args.shape, **_defaults(args.shape)}
    for name in _NUM_FIELDS:
        v = getattr(args, name)
        if v is not None:
            values[name] = v
    return TrajectoryParams(**values)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="zentrack trajectory", description=__doc__)
    add_common_args(ap)
    add_scenario_args(ap)
    ap.add_argument(
        "--shape", choices=sorted(shapes()), default=None, help="curve (default circle)"
    )
    for name, tp in _NUM_FIELDS.items():
        ap.add_argument(
            f"--{name.replace('_', '-')}",
            dest=name,
            default=None,
            type=int if "int" in str(tp) else float,
            help=f"trajectory {name} (see zentrack.control.trajectories)",
        )
    ap.add_argument("--T", type=float, default=None, help="tick period (default: scenario)")
    ap.add_argument(
        "--lookahead",
        type=int,
        default=None,
        metavar="N",
        help="on pose k also publish the references of ticks up to k+N (default: the "
        "scenario's trajectory_lookahead, else 1 in lockstep, 0 in realtime)",
    )
    args = ap.parse_args(argv)
    name = args.name or args.robot
    log = setup_logging(args.log_level, f"{args.robot}/trajectory")
    try:
        params = trajectory_params(args)
        keys = Keys(args.robot, args.prefix)
        if not args.T > 0:
            raise ValueError(f"--T: must be > 0, got {args.T}")
        lookahead = args.lookahead  # the flag, else the scenario's, else the timing's default
        if lookahead is None:
            lookahead = args.scenario_lookahead
        if lookahead is None:
            lookahead = 1 if args.timing == "lockstep" else 0
        if lookahead < 0:
            raise ValueError(f"--lookahead: must be >= 0, got {lookahead}")
    except (ValueError, KeyError) as e:
        log.error("%s", e)
        return 2
    T, last_tick = args.T, args.last_tick
    stop = StopSignal()
    rejections = Rejections(log)
    received = Counts()
    lock = threading.Lock()  # one answer at a time: seq order == pose order
    with open_session(zenoh_config(args)) as session:
        ref_pub = SeqPublisher(session, keys.reference)
        ev_pub = SeqPublisher(session, keys.event)
        last_stamp = [0.0]
        ahead = [Ahead()]

        def on_pose(sample) -> None:
            received.add(str(sample.key_expr))
            if stop.is_set():  # stopping: a backlog is not answered (the session is closing)
                return
            pose = decode_or_reject(Pose, sample, rejections)
            if pose is None:
                return
            with lock:
                last_stamp[0] = pose.stamp
                ahead[0], ticks = plan(ahead[0], pose.seq, lookahead)
                for j in ticks:  # tick j's stamp is j·T; the pose's own tick: its stamp
                    if j != pose.seq and last_tick is not None and j > last_tick:
                        break
                    t = pose.stamp if j == pose.seq else j * T
                    ref_pub.put(sample_ref(params, t, j, ref_pub.next_seq()))

        sub = session.declare_subscriber(keys.pose, on_pose)
        token = session.liveliness().declare_token(keys.alive("trajectory", name))
        log.info(
            "%s trajectory (period %g s) for %s, answering %s (lookahead %d)",
            params.shape,
            params.period,
            args.robot,
            keys.pose,
            lookahead,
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


def sample_ref(params: TrajectoryParams, t: float, tick: int, seq: int) -> Reference:
    """The Reference of tick ``tick`` (stamp ``t``), the publisher's ``seq``-th."""
    s = sample(params, t)
    return Reference(
        stamp=t,
        seq=seq,
        t=s.t,
        x=s.x,
        y=s.y,
        vx=s.vx,
        vy=s.vy,
        theta=s.theta,
        v=s.v,
        w=s.w,
        shape=params.shape,
        pose_seq=tick,
    )


if __name__ == "__main__":
    sys.exit(main())
