"""The registry of robot backends a scenario's ``backend = "<name>"`` can name.

A backend is data (:class:`BackendKind`): how its ``[robots.backend_options]`` are checked,
whether it can step in lockstep (a ``plant`` factory) and how the robot process builds it
(``make``).  The scenario floor validates a scenario against this registry without importing the
components: a built-in's ``make`` is a ``"module:function"`` reference into the components floor,
resolved by the robot process when it builds the backend (the way a plugin's entry point is).
Plugins add kinds through the ``zentrack.backends`` entry point group (docs/extending.md).

Lockstep is a capability a backend declares: a kind with a ``plant`` factory (``sim``: the
analytic plant of control/plant.py; ``mujoco``: a MuJoCo model, zentrack.physics) gives a
:class:`~zentrack.control.plant.Plant` the robot tick steps, so it runs in lockstep and realtime,
and in process under ``zentrack simulate``.  A kind without one (``ros2``, most plugins) drives a
robot in realtime only.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from zentrack.config.bridge_options import parse_options as parse_ros2_options
from zentrack.control.plant import Plant
from zentrack.control.registry import BACKENDS_GROUP, merged
from zentrack.control.spec import R, with_plant
from zentrack.physics.options import parse_options as parse_mujoco_options


def _options_as_dict(options: Mapping[str, Any] | None) -> dict[str, Any]:
    return dict(options or {})


@dataclass(frozen=True)
class Lazy:
    """A ``"module:function"`` reference called on first use: a built-in backend's ``make``
    lives in the components floor, which this floor may not import."""

    ref: str

    def __call__(self, *args: Any) -> Any:
        module, _, name = self.ref.partition(":")
        return getattr(importlib.import_module(module), name)(*args)


#: the realtime backend of a kind that only gives a plant: the plant under the realtime loop
_PLANT_BACKEND = Lazy("zentrack.components.tick_loop:make_plant_backend")


@dataclass(frozen=True)
class BackendKind:
    """A robot backend as data.  ``make(session, outputs, robot, options, log)`` builds the
    :class:`~zentrack.components.backend.Backend` of one robot process (``robot``:
    components/tick_loop.py's ``Robot`` — its spec, period, safety; ``outputs``: where Events
    go); ``options(backend_options)`` checks the scenario's ``[robots.backend_options]`` (raise
    ``ValueError("field: why")``) and returns what ``make`` gets.  ``plant(options, robot)``, when
    given, is the robot's :class:`~zentrack.control.plant.Plant` (``options``: what ``options``
    returned): the backend can step, so it runs lockstep too (:attr:`steppable`), and without a
    ``make`` of its own its realtime backend is that plant under the realtime loop
    (``PlantBackend``).  ``preflight(options)``: run once by the robot process before its
    session opens (a missing optional dependency: raise ``ValueError`` saying what to install)."""

    name: str
    make: Callable[..., Any] | None = None
    options: Callable[[Mapping[str, Any] | None], Any] = _options_as_dict
    description: str = ""
    plant: Callable[[Any, Any], Plant] | None = None
    preflight: Callable[[Any], None] | None = None

    @property
    def steppable(self) -> bool:
        """The robot tick can step this backend's plant: lockstep, ``zentrack sim``, simulate."""
        return self.plant is not None

    def build(self, session: Any, out: Any, robot: Any, options: Any, log: Any) -> Any:
        """The backend of one robot: ``make``'s, or (a kind that only steps) its plant under
        the realtime loop."""
        make = self.make if self.make is not None else _PLANT_BACKEND if self.plant else None
        if make is None:
            raise ValueError(f"backend {self.name!r}: a BackendKind needs a make or a plant")
        return make(session, out, robot, options, log)


def _ros2_options(options: Mapping[str, Any] | None) -> Any:
    return parse_ros2_options(dict(options) if options is not None else None)


def _sim_plant(options: Any, robot: Any) -> Plant:
    plant: Plant = robot.plant
    return plant


def _mujoco_options(options: Mapping[str, Any] | None) -> Any:
    opts = parse_mujoco_options(options)
    # imported here: mujoco (and its start-up) only for the scenarios that name it
    from zentrack.physics.mujoco_plant import check_model

    check_model(opts)  # the model compiled once: ValueError("model: …") for a file without the names
    return opts


def _mujoco_plant(options: Any, robot: Any) -> Plant:
    # imported here: mujoco (and its start-up) only for the runs that use it
    from zentrack.physics.mujoco_plant import MujocoPlant

    return MujocoPlant(options)


#: the built-in backends: the simulator (lockstep too), a MuJoCo robot (the same process and
#: modes: zentrack.physics) and a ROS 2 robot (with its transport flags)
BUILTIN: dict[str, BackendKind] = {
    "sim": BackendKind("sim", description="the simulated plant (control/plant.py)", plant=_sim_plant),
    "mujoco": BackendKind(
        "mujoco",
        options=_mujoco_options,
        description="a MuJoCo robot model (zentrack.physics; docs/physics.md)",
        plant=_mujoco_plant,
    ),
    "ros2": BackendKind(
        "ros2",
        Lazy("zentrack.components.bridge:make_ros2_backend"),
        _ros2_options,
        "a ROS 2 robot: Odometry in, Twist out",
        preflight=Lazy("zentrack.components.bridge:ros2_preflight"),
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
    return merged(BACKENDS_GROUP, BUILTIN, BackendKind, "backend")


__all__ = ["BUILTIN", "BackendKind", "Lazy", "backends", "stepping"]
