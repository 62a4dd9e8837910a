"""Reference trajectories for the tracked point h, with analytic derivatives and feed-forward.

Every shape is a pure function of time.  With φ = ω·(t − t0) + phase and ω = 2π/period:

- ``circle``:      x = cx + r·cos φ,          y = cy + r·sin φ
- ``lemniscate``:  x = cx + ax·sin φ,         y = cy + ay·sin 2φ      (Gerono)
- ``lissajous``:   x = cx + ax·cos(p·φ),      y = cy + ay·sin(q·φ)

The feed-forward is the unicycle that moves along the curve: θd = atan2(ẏd, ẋd),
vd = ‖ḣd‖, ωd = (ẋd ÿd − ẏd ẍd)/‖ḣd‖² (0 where the curve stops).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Annotated, Any, NamedTuple

import msgspec

from zentrack.control.config import convert
from zentrack.control.registry import TRAJECTORIES_GROUP, merged


class RefSample(NamedTuple):
    """One sample of the reference: position/velocity/acceleration of h plus feed-forward."""

    t: float
    x: float
    y: float
    vx: float
    vy: float
    ax: float
    ay: float
    theta: float
    v: float
    w: float


@dataclass(frozen=True)
class TrajectoryParams:
    """A reference curve.  Sizes not used by a shape are ignored.

    Defaults are the spec's: circle r = 1 m, period 25 s; Gerono lemniscate 1.5 × 0.75 m,
    period 40 s; Lissajous 1 × 2 m with p = 3, q = 2, period 90 s.  Use :func:`default_trajectory`
    to get the shape's own default period and sizes.
    """

    shape: str = "circle"
    period: Annotated[float, msgspec.Meta(gt=0.0)] = 25.0
    cx: float = 0.0
    cy: float = 0.0
    r: float = 1.0
    ax: float = 1.5
    ay: float = 0.75
    p: int = 3
    q: int = 2
    phase: float = 0.0
    t0: float = 0.0

    def __post_init__(self) -> None:
        """The shape must be registered (built in, or a plugin's: not a fixed Literal); the
        ranges of the numbers are their annotations' (control/config.py)."""
        known = shapes()
        if self.shape not in known:
            raise ValueError(
                f"trajectory.shape: unknown shape {self.shape!r}; one of {sorted(known)}"
            )


#: per-shape defaults that differ from the dataclass defaults
SHAPE_DEFAULTS: dict[str, dict[str, float]] = {
    "circle": {"period": 25.0, "r": 1.0},
    "lemniscate": {"period": 40.0, "ax": 1.5, "ay": 0.75},
    "lissajous": {"period": 90.0, "ax": 1.0, "ay": 2.0, "p": 3, "q": 2},
}


def default_trajectory(shape: str, **overrides: float) -> TrajectoryParams:
    """The spec's default trajectory of a shape, with overrides."""
    known = shapes()
    if shape not in known:
        raise ValueError(f"trajectory.shape: unknown shape {shape!r}; one of {sorted(known)}")
    values: dict[str, Any] = {**known[shape].defaults, **overrides}
    return convert({"shape": shape, **values}, TrajectoryParams, at="trajectory")


_Pva = tuple[float, float, float, float, float, float]


def _circle(p: TrajectoryParams, phi: float, om: float) -> _Pva:
    c, s = math.cos(phi), math.sin(phi)
    r = p.r
    return (r * c, r * s, -r * om * s, r * om * c, -r * om * om * c, -r * om * om * s)


def _lemniscate(p: TrajectoryParams, phi: float, om: float) -> _Pva:
    s1, c1 = math.sin(phi), math.cos(phi)
    s2, c2 = math.sin(2 * phi), math.cos(2 * phi)
    return (
        p.ax * s1,
        p.ay * s2,
        p.ax * om * c1,
        2 * p.ay * om * c2,
        -p.ax * om * om * s1,
        -4 * p.ay * om * om * s2,
    )


def _lissajous(p: TrajectoryParams, phi: float, om: float) -> _Pva:
    a, b = p.p, p.q
    return (
        p.ax * math.cos(a * phi),
        p.ay * math.sin(b * phi),
        -p.ax * a * om * math.sin(a * phi),
        p.ay * b * om * math.cos(b * phi),
        -p.ax * a * a * om * om * math.cos(a * phi),
        -p.ay * b * b * om * om * math.sin(b * phi),
    )


#: a curve: (params, φ, ω) → (x, y, ẋ, ẏ, ẍ, ÿ) of h relative to (cx, cy)
CurveFn = Callable[[TrajectoryParams, float, float], _Pva]


@dataclass(frozen=True)
class Shape:
    """A trajectory shape: its curve and the defaults of :class:`TrajectoryParams` it wants
    (what a plugin's ``zentrack.trajectories`` entry point gives; docs/extending.md)."""

    name: str
    curve: CurveFn
    defaults: dict[str, float]
    doc: str = ""


#: the built-in curves (:func:`shapes` adds the installed plugins')
SHAPES: dict[str, CurveFn] = {
    "circle": _circle,
    "lemniscate": _lemniscate,
    "lissajous": _lissajous,
}


@functools.cache
def shapes() -> Mapping[str, Shape]:
    """Every shape by name: the built-in ones and those of installed plugins (read once per
    process, on first use)."""
    return MappingProxyType(merged(TRAJECTORIES_GROUP, _BUILTIN, Shape, "shape"))


_BUILTIN: dict[str, Shape] = {
    name: Shape(name, fn, SHAPE_DEFAULTS[name]) for name, fn in SHAPES.items()
}


def sample(p: TrajectoryParams, t: float) -> RefSample:
    """The reference at time t (pure)."""
    om = 2.0 * math.pi / p.period
    phi = om * (t - p.t0) + p.phase
    x, y, vx, vy, ax, ay = shapes()[p.shape].curve(p, phi, om)
    sp2 = vx * vx + vy * vy
    v = math.sqrt(sp2)
    if v > 1e-9:
        theta = math.atan2(vy, vx)
        w = (vx * ay - vy * ax) / sp2
    else:
        theta = math.atan2(ay, ax) if (ax or ay) else 0.0
        w = 0.0
    return RefSample(t, p.cx + x, p.cy + y, vx, vy, ax, ay, theta, v, w)
