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
from zentrack.control.config import convert
from zentrack.control.kinematics import T_DEFAULT
from zentrack.control.lookahead import Ahead, plan
from zentrack.control.spec import n_ticks
from zentrack.control.trajectories import TrajectoryParams, sample, shapes
from zentrack.messages.build import reference_message
from zentrack.messages.wire import (
    TOPIC_POSE,
    Keys,
    Pose,
    Reference,
)
from zentrack.options import Parser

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
    params = convert(values, TrajectoryParams, at="trajectory")  # a flag's range: its annotation
    return TrajectoryConfig(params, T, last_tick, lookahead)


class TrajectoryNode(RobotNode):
    """One robot's generator in a process (``--robot r1,r2``: one node each)."""

    component = "trajectory"

    def __init__(
        self, session: Any, cfg: TrajectoryConfig, keys: Keys, name: str, stop: StopSignal, log: Any
    ) -> None:
        super().__init__(session, keys, name, stop, log)
        self.cfg = cfg
        self.ahead = Ahead()
        self.ref_pub = SeqPublisher(session, keys.reference)
        self.publishers = [self.ref_pub]

    def topics(self) -> list[tuple[str, Any]]:
        return [(TOPIC_POSE, self.on_pose)]

    def done_detail(self) -> str:
        return f"{self.ref_pub.count} references"

    def announce(self, session: Any) -> None:
        super().announce(session)
        self.log.info(
            "%s trajectory (period %g s) for %s, answering %s (lookahead %d)",
            self.cfg.params.shape,
            self.cfg.params.period,
            self.robot,
            self.keys.pose,
            self.cfg.lookahead,
        )

    def on_pose(self, sample: Any) -> None:
        pose = self.take(sample, Pose)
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


def main(argv: list[str] | None = None) -> int:
    ap = Parser(
        prog="zentrack trajectory",
        description="The trajectory generator of one robot (or several): answers every Pose "
        "with a\nReference sampled at the pose's stamp.  The curve from flags or from "
        "--scenario.\nStarted by zentrack launch.  Details: docs/runtime.md.",
        epilog="examples:\n  zentrack trajectory --robot r1 --shape circle -e "
        "tcp/127.0.0.1:7447\n  zentrack trajectory --scenario deploy/hotswap.toml --robot r1 "
        "-e tcp/127.0.0.1:7447",
    )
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
            help=f"trajectory {name} (docs/runtime.md: the curves)",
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
    return serve_nodes(
        args,
        log,
        lambda session, stop: [
            TrajectoryNode(session, c, k, n, stop, log)
            for c, k, n in zip(cfgs, keys, names, strict=True)
        ],
    )


def sample_ref(params: TrajectoryParams, t: float, tick: int, seq: int) -> Reference:
    """The Reference of tick ``tick`` (stamp ``t``), the publisher's ``seq``-th."""
    return reference_message(sample(params, t), t, seq, params.shape, tick)


if __name__ == "__main__":
    sys.exit(main())
