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

The flags (and ``--scenario``) are resolved once, in ``main``, into a :class:`TrajectoryConfig`;
``run(config)`` is the process.  A launched one gets that config as its one argument,
``--config-json JSON`` (components/kinds.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import Annotated, Any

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
from zentrack.control.lookahead import Ahead, check, plan, resolve
from zentrack.control.pairing import PAIR_WINDOW
from zentrack.control.spec import n_ticks
from zentrack.control.trajectories import TrajectoryParams, sample, shapes
from zentrack.messages.build import reference_message
from zentrack.messages.wire import (
    TOPIC_POSE,
    Keys,
    Pose,
    Reference,
)
from zentrack.options import Parser, fail

_NUM_FIELDS = {f.name: f.type for f in dataclasses.fields(TrajectoryParams) if f.name != "shape"}


def _defaults(shape: str) -> dict[str, float]:
    known = shapes()
    return dict(known[shape].defaults) if shape in known else {}


class TrajectoryRobot(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """What one robot's generator needs: the curve, the last tick of the run and the
    lookahead."""

    robot: Annotated[str, msgspec.Meta(description="the robot whose poses are answered")]
    name: Annotated[str, msgspec.Meta(description="the generator's liveliness name")]
    params: Annotated[TrajectoryParams, msgspec.Meta(description="the reference curve")]
    last_tick: Annotated[
        Annotated[int, msgspec.Meta(ge=0)] | None,
        msgspec.Meta(description="no reference beyond this tick (None: no end)"),
    ]
    lookahead: Annotated[
        int, msgspec.Meta(ge=0, description="on pose k also the references up to tick k+N")
    ]
    burst: Annotated[
        int,
        msgspec.Meta(
            ge=1, le=PAIR_WINDOW, description="references published at once (1 in B poses)"
        ),
    ]


class TrajectoryConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """A trajectory process: the period and each robot's generator."""

    session: SessionConfig
    T: Annotated[float, msgspec.Meta(gt=0, description="tick period (s)")]
    robots: Annotated[
        tuple[TrajectoryRobot, ...], msgspec.Meta(description="the robots served, in order")
    ]


def trajectory_robot(
    sc: Any, robot: str, name: str, timing: str, T: float | None = None,
    flags: dict[str, Any] | None = None, lookahead: int | None = None,
    burst: int | None = None,
) -> tuple[TrajectoryRobot, float]:  # fmt: skip
    """Scenario's trajectory of ``robot`` (``sc``: a Scenario, or None), then the spec default
    of the shape, then ``flags`` (``shape`` and the numbers of TrajectoryParams given).  ``T``:
    the given one, else the scenario's, else the default period; lookahead and burst: the
    given one, else the scenario's ``trajectory_lookahead`` / ``trajectory_burst``, else the
    timing's default (control/lookahead.py).  (config, T)."""
    flags = flags or {}
    last_tick = scenario_lookahead = scenario_burst = None
    if sc is not None:
        base = sc.robot(robot).trajectory
        scenario_lookahead = sc.robot(robot).trajectory_lookahead
        scenario_burst = sc.robot(robot).trajectory_burst
        T = sc.T if T is None else T
        last_tick = n_ticks(sc.duration, sc.T) - 1  # no reference beyond the run
        values = dataclasses.asdict(base)
    else:
        shape = flags.get("shape") or "circle"
        values = {"shape": shape, **_defaults(shape)}
    T = T_DEFAULT if T is None else T
    if not T > 0:
        raise ValueError(f"--T: must be > 0, got {T}")
    shape = flags.get("shape")
    if shape and shape != values["shape"]:
        values = {"shape": shape, **_defaults(shape)}
    values.update({k: v for k, v in flags.items() if k != "shape" and v is not None})
    lookahead, burst = resolve(
        timing,
        scenario_lookahead if lookahead is None else lookahead,
        scenario_burst if burst is None else burst,
    )
    try:
        check(lookahead, burst, PAIR_WINDOW)
    except ValueError as e:
        raise ValueError(f"--{e}") from None
    params = convert(values, TrajectoryParams, at="trajectory")  # a flag's range: its annotation
    return TrajectoryRobot(robot, name, params, last_tick, lookahead, burst), T


def trajectory_config(
    session: SessionConfig, sc: Any, robots: list[str], names: list[str], timing: str,
    T: float | None = None, flags: dict[str, Any] | None = None, lookahead: int | None = None,
    burst: int | None = None,
) -> TrajectoryConfig:  # fmt: skip
    """The config of a trajectory process serving ``robots`` (named ``names``): the
    launcher's planner and the flags both build it here."""
    out = [trajectory_robot(sc, r, n, timing, T, flags, lookahead, burst)
           for r, n in zip(robots, names, strict=True)]  # fmt: skip
    return TrajectoryConfig(session, out[0][1], tuple(r for r, _ in out))


class TrajectoryNode(RobotNode):
    """One robot's generator in a process (``--robot r1,r2``: one node each)."""

    component = "trajectory"

    def __init__(
        self, session: Any, cfg: TrajectoryRobot, T: float, prefix: str, stop: StopSignal, log: Any
    ) -> None:
        keys = Keys(cfg.robot, prefix)
        super().__init__(session, keys, cfg.name, stop, log)
        self.cfg = cfg
        self.T = T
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
            self.ahead, ticks = plan(self.ahead, pose.seq, cfg.lookahead, cfg.burst)
            for j in ticks:  # tick j's stamp is j·T; the pose's own tick: its stamp
                if j != pose.seq and cfg.last_tick is not None and j > cfg.last_tick:
                    break
                t = pose.stamp if j == pose.seq else j * self.T
                self.ref_pub.put(sample_ref(cfg.params, t, j, self.ref_pub.next_seq()))


def build_parser() -> Parser:
    ap = Parser(
        prog="zentrack trajectory",
        description="The trajectory generator of one robot (or several), started by zentrack "
        "launch:\nanswers every Pose with a Reference at its stamp (curve: flags or "
        "--scenario).",
        epilog="examples:\n  zentrack trajectory --robot r1 --shape circle -e "
        "tcp/127.0.0.1:7447\n  zentrack trajectory --scenario deploy/hotswap.toml --robot r1",
    )
    add_config_json(ap)
    add_common_args(ap, several=True)
    add_scenario_args(ap)
    ap.add_argument(
        "--shape",
        choices=sorted(shapes()),
        default=None,
        metavar="SHAPE",
        help=f"{', '.join(sorted(shapes()))} (default circle)",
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
        help="on pose k, also ticks up to k+N (lockstep 1, realtime 0)",
    )
    ap.add_argument(
        "--burst",
        type=int,
        default=None,
        metavar="B",
        help="publish them B at a time (lockstep 32, realtime 1)",
    )
    return ap


def config_of_args(args: argparse.Namespace) -> TrajectoryConfig:
    """The flags' config (``--scenario`` read once, here)."""
    robots = robot_names(args.robot)
    # one robot: its --name (default the robot); several: each robot's own name
    names = [args.name or robots[0]] if len(robots) == 1 else robots
    sc = load_scenario_arg(args.scenario, args.overrides) if args.scenario else None
    flags = {"shape": args.shape, **{n: getattr(args, n) for n in _NUM_FIELDS}}
    return trajectory_config(
        session_config(args),
        sc,
        robots,
        names,
        args.timing,
        args.T,
        flags,
        args.lookahead,
        args.burst,
    )


def main(argv: list[str] | None = None) -> int:
    cfg, args = config_or_args(build_parser(), argv, TrajectoryConfig)
    if cfg is None:
        assert args is not None
        setup_logging(args.log_level, f"{args.robot}/trajectory")
        try:
            cfg = config_of_args(args)
        except (ValueError, KeyError) as e:
            fail("zentrack trajectory", str(e))
    return run(cfg)


def run(cfg: TrajectoryConfig) -> int:
    """The process of ``cfg``: one :class:`TrajectoryNode` per robot."""
    log = setup_logging(
        cfg.session.log_level, f"{robots_label(r.robot for r in cfg.robots)}/trajectory"
    )
    try:
        for r in cfg.robots:  # the names and the prefix, before anything starts
            Keys(r.robot, cfg.session.prefix).alive("trajectory", r.name)
    except ValueError as e:
        fail("zentrack trajectory", str(e))
    return serve_nodes(
        cfg.session, log,
        lambda session, stop: [
            TrajectoryNode(session, r, cfg.T, cfg.session.prefix, stop, log) for r in cfg.robots
        ],
    )  # fmt: skip


KIND = ComponentKind("trajectory", TrajectoryConfig, run)


def sample_ref(params: TrajectoryParams, t: float, tick: int, seq: int) -> Reference:
    """The Reference of tick ``tick`` (stamp ``t``), the publisher's ``seq``-th."""
    return reference_message(sample(params, t), t, seq, params.shape, tick)


if __name__ == "__main__":
    sys.exit(main())
