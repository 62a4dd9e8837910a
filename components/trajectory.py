"""``zentrack trajectory --robot r1 --shape circle``: the trajectory generator of one robot.

Answers every Pose with a Reference sampled at the pose's stamp (``t = pose.stamp``,
``pose_seq = pose.seq``), so a controller can pair them by seq in both timing modes.  The curve
comes from flags, or from ``--scenario FILE --robot NAME`` (flags given explicitly win).

``--lookahead N`` (default 1 in lockstep, 0 in realtime): pose k also publishes the references
of ticks up to k+N (sampled at tick·T; the reference depends on time only), each once, so a
controller holds tick k's reference before pose k arrives and answers at once — one hop less
per lockstep tick (control/lookahead.py).  Realtime keeps 0: a frozen generator must stop the
robot within the stop-time guarantee, not N ticks later.

``--robot r1,r2,…``: one process generates each robot's references (a
:class:`TrajectoryNode` each, one pose subscriber for all).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import threading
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
from zentrack.components.node import (
    ByRobot,
    Counts,
    add_scenario_args,
    load_scenario_arg,
    robot_names,
)
from zentrack.control.kinematics import T_DEFAULT
from zentrack.control.lookahead import Ahead, plan
from zentrack.control.spec import n_ticks
from zentrack.control.trajectories import TrajectoryParams, sample, shapes
from zentrack.messages.wire import (
    EVENT_DONE,
    TOPIC_POSE,
    Event,
    Keys,
    Pose,
    Reference,
    event_source,
    every_robot,
)

_NUM_FIELDS = {f.name: f.type for f in dataclasses.fields(TrajectoryParams) if f.name != "shape"}


def _defaults(shape: str) -> dict[str, float]:
    known = shapes()
    return dict(known[shape].defaults) if shape in known else {}


@dataclasses.dataclass(frozen=True)
class TrajectoryConfig:
    """What one robot's generator needs: the curve, the period, the last tick of the run
    (None without a scenario: no end) and the lookahead."""

    params: TrajectoryParams
    T: float
    last_tick: int | None
    lookahead: int


def trajectory_config(args: argparse.Namespace, robot: str) -> TrajectoryConfig:
    """Scenario's trajectory of ``robot`` (if any), then the spec default of the shape, then
    explicit flags.  ``T``: the flag, else the scenario's, else the default period; lookahead:
    the flag, else the scenario's ``trajectory_lookahead``, else the timing's default."""
    last_tick = None
    scenario_lookahead = None
    T = args.T
    if args.scenario:
        sc = load_scenario_arg(args.scenario, args.overrides)
        base = sc.robot(robot).trajectory
        scenario_lookahead = sc.robot(robot).trajectory_lookahead
        T = sc.T if T is None else T
        last_tick = n_ticks(sc.duration, sc.T) - 1  # no reference beyond the run
        values = dataclasses.asdict(base)
    else:
        shape = args.shape or "circle"
        values = {"shape": shape, **_defaults(shape)}
    T = T_DEFAULT if T is None else T
    if not T > 0:
        raise ValueError(f"--T: must be > 0, got {T}")
    if args.shape and args.shape != values["shape"]:
        values = {"shape": args.shape, **_defaults(args.shape)}
    for name in _NUM_FIELDS:
        v = getattr(args, name)
        if v is not None:
            values[name] = v
    lookahead = args.lookahead
    if lookahead is None:
        lookahead = scenario_lookahead
    if lookahead is None:
        lookahead = 1 if args.timing == "lockstep" else 0
    if lookahead < 0:
        raise ValueError(f"--lookahead: must be >= 0, got {lookahead}")
    return TrajectoryConfig(TrajectoryParams(**values), T, last_tick, lookahead)


class TrajectoryNode:
    """One robot's generator in a process (``--robot r1,r2``: one node each, one session)."""

    def __init__(
        self, session: Any, cfg: TrajectoryConfig, keys: Keys, name: str, stop: StopSignal, log: Any
    ) -> None:
        self.cfg = cfg
        self.keys = keys
        self.name = name
        self.stop = stop
        self.log = log
        self.rejections = Rejections(log)
        self.received = Counts()
        self.lock = threading.Lock()  # one answer at a time: seq order == pose order
        self.ref_pub = SeqPublisher(session, keys.reference)
        self.ev_pub = SeqPublisher(session, keys.event)
        self.last_stamp = 0.0
        self.ahead = Ahead()
        self.sub: Any = None
        self.token: Any = None

    def on_pose(self, sample: Any) -> None:
        self.received.add(str(sample.key_expr))
        if self.stop.is_set():  # stopping: a backlog is not answered (the session is closing)
            return
        pose = decode_or_reject(Pose, sample, self.rejections)
        if pose is None:
            return
        cfg = self.cfg
        with self.lock:
            self.last_stamp = pose.stamp
            self.ahead, ticks = plan(self.ahead, pose.seq, cfg.lookahead)
            for j in ticks:  # tick j's stamp is j·T; the pose's own tick: its stamp
                if j != pose.seq and cfg.last_tick is not None and j > cfg.last_tick:
                    break
                t = pose.stamp if j == pose.seq else j * cfg.T
                self.ref_pub.put(sample_ref(cfg.params, t, j, self.ref_pub.next_seq()))

    def subscribe(self, session: Any) -> None:
        self.sub = session.declare_subscriber(self.keys.pose, self.on_pose)

    def announce(self, session: Any) -> None:
        """The token, after the subscriber: alive means answering."""
        self.token = session.liveliness().declare_token(self.keys.alive("trajectory", self.name))
        self.log.info(
            "%s trajectory (period %g s) for %s, answering %s (lookahead %d)",
            self.cfg.params.shape,
            self.cfg.params.period,
            self.keys.robot,
            self.keys.pose,
            self.cfg.lookahead,
        )

    def close(self) -> None:
        if self.sub is not None:
            self.sub.undeclare()
        with self.lock:  # the very last message: the logger's drain waits for it
            self.ev_pub.put(
                Event(
                    stamp=self.last_stamp,
                    seq=self.ev_pub.next_seq(),
                    kind=EVENT_DONE,
                    detail=f"{self.ref_pub.count} references",
                    source=event_source("trajectory", self.name),
                )
            )
        if self.token is not None:
            self.token.undeclare()

    def summary(self) -> None:
        print_summary(
            "trajectory",
            self.name,
            robot=self.keys.robot,
            published={self.ref_pub.key: self.ref_pub.count, self.ev_pub.key: self.ev_pub.count},
            received=self.received.snapshot(),
            rejected=dict(self.rejections.counts),
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="zentrack trajectory", description=__doc__)
    add_common_args(ap, several=True)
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
    log = setup_logging(args.log_level, f"{args.robot}/trajectory")
    try:
        robots = robot_names(args.robot)
        # one robot: its --name (default the robot); several: each robot's own name
        names = [args.name or robots[0]] if len(robots) == 1 else robots
        cfgs = [trajectory_config(args, r) for r in robots]
        keys = [Keys(r, args.prefix) for r in robots]
    except (ValueError, KeyError) as e:
        log.error("%s", e)
        return 2
    stop = StopSignal()
    with open_session(zenoh_config(args)) as session:
        nodes = [
            TrajectoryNode(session, c, k, n, stop, log)
            for c, k, n in zip(cfgs, keys, names, strict=True)
        ]
        shared: ByRobot | None = None
        if len(nodes) == 1:
            nodes[0].subscribe(session)
        else:  # one pose subscriber for all the robots served
            handlers = {n.keys.robot: n.on_pose for n in nodes}
            shared = ByRobot(session, args.prefix, every_robot(args.prefix, TOPIC_POSE), handlers)
        for node in nodes:
            node.announce(session)
        stop.wait()
        log.info("stopping (signal %s)", stop.signum)
        if shared is not None:
            shared.undeclare()
        for node in nodes:
            node.close()
    for node in nodes:
        node.summary()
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
