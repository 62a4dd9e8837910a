"""The robot backend interface: the plant side of a robot process's realtime loop, and the
registry of backends a scenario's ``backend = "<name>"`` can name.

``components/tick_loop.py`` runs the loop (ticker, selection, safety layer, command age, Applied and
Events) over a :class:`Backend`: ``PlantBackend`` (that file) is the simulated robot, the ROS
2 bridge's ``RosRobot`` (``components/bridge.py``) a real one.  A new robot backend is a
subclass of this plus a :class:`BackendKind` — built in, or from another package through the
``zentrack.backends`` entry point group (docs/extending.md).

Lockstep is a capability a backend declares: a kind with a ``plant`` factory (``sim``: the
analytic plant of control/plant.py; ``mujoco``: a MuJoCo model, zentrack.physics; a plugin's)
gives a :class:`~zentrack.control.plant.Plant` the robot tick steps, so it runs in lockstep
and realtime (its realtime backend: that plant under the loop, unless the kind has a
``make``), and in process under ``zentrack simulate``.  A kind without one (``ros2``, a
plugin driving a robot) runs in realtime only.  Every kind runs in the one robot process
(components/robot_process.py): ``zentrack sim`` for a kind that steps, ``zentrack bridge
<name>`` for the others (a worked example: docs/extending.md).
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from zentrack.control.laws import PoseIn
from zentrack.control.plant import Plant
from zentrack.control.spec import R, with_plant


class Backend:
    """The plant side of the realtime loop: what is measured at a tick and where the decided
    command goes.  :class:`PlantBackend` is the simulated robot; the ROS 2 bridge's backend is
    a real one (components/bridge.py).  The loop, safety layer and selection are the same."""

    def prepare(self, stop: threading.Event, timeout: float) -> str | None:
        """Before the liveliness token (alive = ready): None, or why the robot is not ready."""
        return None

    def measure(self, k: int) -> PoseIn | None:
        """The robot's pose at tick k (None: no pose this tick)."""
        raise NotImplementedError

    def actuate(self, k: int, v: float, w: float) -> None:
        """Apply the command decided for tick k."""

    def dropout(self, k: int) -> None:
        """Tick k had no pose (no decision is made)."""

    def close(self) -> None:
        """At exit, before the final events."""

    def summary(self) -> dict[str, Any]:
        """Extra fields for the summary line."""
        return {}


def _options_as_dict(options: Mapping[str, Any] | None) -> dict[str, Any]:
    return dict(options or {})


@dataclass(frozen=True)
class BackendKind:
    """A robot backend as data.  ``make(session, outputs, robot, options, log)`` builds the
    :class:`Backend` of one robot process (``robot``: components/tick_loop.py's ``Robot`` — its
    spec, period, safety; ``outputs``: where Events go); ``options(backend_options)`` checks
    the scenario's ``[robots.backend_options]`` (raise ``ValueError("field: why")``) and
    returns what ``make`` gets.  ``plant(options, robot)``, when given, is the robot's
    :class:`~zentrack.control.plant.Plant` (``options``: what ``options`` returned): the backend
    can step, so it runs lockstep too (:attr:`steppable`), and without a ``make`` of its own
    its realtime backend is that plant under the realtime loop (``PlantBackend``).
    ``preflight(options)``: run once in the robot process before its session opens (a missing
    optional dependency: raise ``ValueError`` saying what to install)."""

    name: str
    make: Callable[..., Backend] | None = None
    options: Callable[[Mapping[str, Any] | None], Any] = _options_as_dict
    description: str = ""
    plant: Callable[[Any, Any], Plant] | None = None
    preflight: Callable[[Any], None] | None = None

    @property
    def steppable(self) -> bool:
        """The robot tick can step this backend's plant: lockstep, ``zentrack sim``, simulate."""
        return self.plant is not None

    def build(self, session: Any, out: Any, robot: Any, options: Any, log: Any) -> Backend:
        """The backend of one robot: ``make``'s, or (a kind that only steps) its plant under
        the realtime loop."""
        if self.make is not None:
            return self.make(session, out, robot, options, log)
        if self.plant is None:
            raise ValueError(f"backend {self.name!r}: a kind needs make or plant")
        from zentrack.components.tick_loop import PlantBackend  # tick_loop imports this module

        return PlantBackend(robot, out)


def _make_ros2(session: Any, out: Any, robot: Any, options: Any, log: Any) -> Backend:
    from zentrack.components.bridge import make_backend  # the ROS 2 backend's module

    return make_backend(robot, options, log)(session, out)


def _ros2_options(options: Mapping[str, Any] | None) -> Any:
    from zentrack.components.bridge_options import parse_options

    return parse_options(dict(options) if options is not None else None)


def _ros2_preflight(options: Any) -> None:
    """The rclpy transport needs the optional ``ros2`` extra: say so at start."""
    if options.transport != "rclpy":
        return
    from zentrack.components.ros2_node import Ros2Unavailable, require_rclpy

    try:
        require_rclpy()
    except Ros2Unavailable as e:
        raise ValueError(str(e)) from None


def _sim_plant(options: Any, robot: Any) -> Plant:
    plant: Plant = robot.plant
    return plant


def _mujoco_options(options: Mapping[str, Any] | None) -> Any:
    from zentrack.physics.options import parse_options

    return parse_options(options)


def _mujoco_plant(options: Any, robot: Any) -> Plant:
    from zentrack.physics.mujoco_plant import MujocoPlant

    return MujocoPlant(options)


#: the built-in backends: the simulator (its own process, ``zentrack sim``: lockstep too), a
#: MuJoCo robot (the same process and modes: zentrack.physics) and a ROS 2 robot (``zentrack
#: bridge ros2``, with its transport flags)
BUILTIN: dict[str, BackendKind] = {
    "sim": BackendKind(
        "sim", description="the simulated plant (control/plant.py)", plant=_sim_plant
    ),
    "mujoco": BackendKind(
        "mujoco",
        options=_mujoco_options,
        description="a MuJoCo robot model (zentrack.physics; docs/physics.md)",
        plant=_mujoco_plant,
    ),
    "ros2": BackendKind(
        "ros2",
        _make_ros2,
        _ros2_options,
        "a ROS 2 robot: Odometry in, Twist out",
        preflight=_ros2_preflight,
    ),
}


def stepping(robot: R) -> R:
    """The robot with the plant its backend steps (``sim``: itself; ``mujoco``: its model) —
    unchanged for a backend that cannot step (a real robot).  Raises ``ValueError`` naming the
    option for bad ``backend_options``."""
    kind = backends()[getattr(robot, "backend", "sim")]
    if kind.plant is None or getattr(robot, "backend", "sim") == "sim":
        return robot
    opts = kind.options(getattr(robot, "backend_options", None))
    return with_plant(robot, kind.plant(opts, robot))


@functools.cache
def backends() -> dict[str, BackendKind]:
    """Every backend by name: the built-ins and the installed plugins'."""
    from zentrack.control.registry import BACKENDS_GROUP, merged

    return merged(BACKENDS_GROUP, BUILTIN, BackendKind, "backend")


__all__ = ["BUILTIN", "Backend", "BackendKind", "backends", "stepping"]
