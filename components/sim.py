"""``zentrack sim --scenario FILE --robot r1 [--timing lockstep|realtime]``: the simulated robot.

The robot integrates the plant (control/plant.py), and its safety layer (control/supervisor.py)
decides each tick which command reaches the actuator: only the selected controller's, limited,
with a deadman.  It publishes Pose (seq k, stamp k·T at tick k), Applied (exactly one per tick
with a pose) and Events (start, select, select_refused, switch, deadman, deadman_clear, timeout,
done, stopped; with ``[robots.shadow]`` also ``shadow``: a candidate's pass/fail changed,
control/shadow.py) on ``event``.

Timing (see docs/runtime.md):

- lockstep: publish pose k, wait (condition variable) for the selected controller's Twist with
  ``pose_seq == k`` up to ``lockstep_timeout``, decide (``decide_lockstep``), step the plant;
  tick k's Applied goes out just after pose k+1.  Same core calls in the same order as control/simulate.py.
- realtime: a drift-free 10 Hz Ticker; at tick k: begin_tick, step the plant over T with the
  command decided for tick k−1, publish pose k; when the selected controller's answer to pose k
  arrives → on_cmd + decide → Applied; without an answer by tick k+1 → decide(now) there (a
  command older than cmd_timeout gives the deadman's zero twist).

A Select takes effect at the first tick whose stamp is ≥ the Select's stamp, and never before
the next tick: an operator's select applies at the next tick; the launcher pre-stamps the
scenario's scheduled switches, so a lockstep run with switches is deterministic too.
Before tick 0 the robot waits (bounded) for every liveliness token given with ``--wait-for``.

This is an entry point of the one robot process (components/robot_process.py, shared with
``zentrack bridge KIND``): flags → :class:`RobotProcessConfig` → :func:`run`.  The plant is
one :class:`Backend` (:class:`PlantBackend`: measure = step the model to tick k and read it,
actuate = hold the command for the tick), a real robot is another.  The state and the loops
are in components/tick_loop.py; the process — :class:`SimNode`, one robot on the Node context
(components/node.py: subscribers before the token, ``done`` last, one summary line) — in
components/robot_process.py.

``--robot r1,r2,…``: one process simulates each robot (a thread per robot's tick loop, one
session; beyond a few robots one subscriber per topic routed by key:
:class:`~zentrack.components.node.ByRobot`),
each with its own keys, token, Events and summary line, as if alone.
"""

from __future__ import annotations

import sys

from zentrack.components.robot_process import (
    RobotProcessConfig,
    SimNode,
    add_robot_args,
    expected_selects,
    main_of,
    run,
)
from zentrack.components.tick_loop import (
    Outputs,
    PlantBackend,
    Robot,
    run_lockstep,
    run_realtime,
)
from zentrack.options import Parser


def main(argv: list[str] | None = None) -> int:
    ap = Parser(
        prog="zentrack sim",
        description="The simulated robot: integrates the plant; its safety layer decides each "
        "tick\nwhich command reaches the actuator (the selected controller's, limited, with "
        "a\ndeadman).  Publishes Pose, Applied and Events.  Started by zentrack launch.\n"
        "Details: docs/runtime.md, docs/control.md.",
        epilog="examples:\n  zentrack sim --scenario deploy/hotswap.toml --robot r1 "
        "--timing lockstep -e tcp/127.0.0.1:7447",
    )
    add_robot_args(ap, several=True)
    return main_of(ap, argv, "sim")


__all__ = [
    "Outputs",
    "PlantBackend",
    "Robot",
    "RobotProcessConfig",
    "SimNode",
    "add_robot_args",
    "expected_selects",
    "main",
    "run",
    "run_lockstep",
    "run_realtime",
]


if __name__ == "__main__":
    sys.exit(main())
