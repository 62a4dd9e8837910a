"""``[robots.backend_options]`` of ``backend = "mujoco"``: the robot model and its world, as
data.  Checked like every other scenario field (control/config.py: errors name the field,
``payload.mass: must be >= 0, got -1.0``; the scenario puts ``robots[0].backend_options.``
before it).  Units and meaning: docs/physics.md."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from zentrack.control.config import convert

MODELS_DIR = Path(__file__).resolve().parent / "models"
#: the project's robot models by name (physics/models/*.xml; sources in each file)
MODELS: dict[str, str] = {"p3dx": "p3dx.xml", "turtlebot": "turtlebot3_burger.xml"}

Odometry = Literal["truth", "wheels"]
NonNegative = Annotated[float, msgspec.Meta(ge=0.0)]
Positive = Annotated[float, msgspec.Meta(gt=0.0)]


@dataclass(frozen=True)
class FrictionRegion:
    """A rectangle of floor (world frame, m) with its own wheel–floor friction coefficient."""

    x: tuple[float, float]
    y: tuple[float, float]
    mu: NonNegative

    def __post_init__(self) -> None:
        for name, (a, b) in (("x", self.x), ("y", self.y)):
            if not b > a:
                raise ValueError(f"{name}: expected [low, high] with high > low, got [{a:g}, {b:g}]")

    def contains(self, x: float, y: float) -> bool:
        return self.x[0] <= x <= self.x[1] and self.y[0] <= y <= self.y[1]


@dataclass(frozen=True)
class Slope:
    """The floor tilted by ``degrees`` (0 ≤ · < 30), rising towards ``heading`` (degrees,
    counter-clockwise from world x): gravity gets a component down the slope."""

    degrees: Annotated[float, msgspec.Meta(ge=0.0, lt=30.0)] = 0.0
    heading: float = 0.0


@dataclass(frozen=True)
class Payload:
    """A point-like load fixed to the chassis: ``mass`` (kg) at ``offset`` (m, chassis frame:
    x forward, y left, z up from the axle midpoint)."""

    mass: NonNegative = 0.0
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class MujocoOptions:
    """The MuJoCo robot and its world (every field optional; defaults: the nominal Pioneer
    3-DX on a flat floor, publishing its true planar pose)."""

    #: ``p3dx``, ``turtlebot`` or a path to an MJCF file following docs/physics.md's names
    model: str = "p3dx"
    #: physics step (s; None: the model file's); a tick is round(T / timestep) steps
    timestep: Annotated[float, msgspec.Meta(gt=0.0, le=0.01)] | None = None
    #: the floor's wheel–floor friction coefficient outside every region
    floor_mu: NonNegative = 1.0
    #: floor regions with their own μ (an ice patch: ``{ x = [1, 2], y = [-1, 1], mu = 0.05 }``);
    #: a later region wins where two overlap
    friction: tuple[FrictionRegion, ...] = ()
    slope: Slope = field(default_factory=Slope)
    payload: Payload = field(default_factory=Payload)
    #: the model's wheels are this many times the radius the controller's kinematics (inverse
    #: kinematics, odometry) assume
    wheel_radius_scale: Annotated[float, msgspec.Meta(ge=0.5, le=2.0)] = 1.0
    #: motor torque limit per wheel (N·m); None: the model's
    torque_limit: Positive | None = None
    #: the published pose: ``truth`` (the chassis' planar pose) or ``wheels`` (integrated
    #: wheel-angle odometry; the truth then goes on the ``truth`` key)
    odometry: Odometry = "truth"

    def __post_init__(self) -> None:
        model_path(self.model)  # a name or an existing file

    @property
    def path(self) -> Path:
        return model_path(self.model)

    def gravity(self, g: float = 9.81) -> tuple[float, float, float]:
        """Gravity in the world frame for the slope (the floor stays the plane z = 0)."""
        a, h = math.radians(self.slope.degrees), math.radians(self.slope.heading)
        return (-g * math.sin(a) * math.cos(h), -g * math.sin(a) * math.sin(h), -g * math.cos(a))


def model_path(model: str) -> Path:
    """The MJCF file of ``model`` (a name of :data:`MODELS` or a path)."""
    if model in MODELS:
        return MODELS_DIR / MODELS[model]
    p = Path(model)
    if not p.is_file():
        raise ValueError(f"model: one of {tuple(MODELS)} or an MJCF file, got {model!r}")
    return p.resolve()


def parse_options(options: dict[str, Any] | Any | None) -> MujocoOptions:
    """``backend_options`` as :class:`MujocoOptions` (``ValueError("field: why")``).  The
    model itself is checked by :func:`zentrack.physics.mujoco_plant.check_model` (it compiles
    it, so it needs mujoco: the scenario's validation calls both)."""
    return convert(dict(options or {}), MujocoOptions, what="option")


__all__ = ["MODELS", "FrictionRegion", "MujocoOptions", "Payload", "Slope", "parse_options"]
