"""Velocity limiting (pure).  Per-channel clipping by default; curvature-preserving scaling."""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass
from typing import Annotated, Literal, NamedTuple

import msgspec

LimitMode = Literal["clip", "scale"]
LIMIT_MODES: tuple[str, ...] = typing.get_args(LimitMode)


@dataclass(frozen=True)
class LimitParams:
    """|v| ≤ v_max (m/s), |ω| ≤ w_max (rad/s); mode ``clip`` or ``scale``.  The ranges are
    the annotations', checked where a table becomes one (control/config.py)."""

    v_max: Annotated[float, msgspec.Meta(gt=0.0)] = 1.0
    w_max: Annotated[float, msgspec.Meta(gt=0.0)] = 0.6
    mode: LimitMode = "clip"


class Limited(NamedTuple):
    v: float
    w: float
    sat_v: bool
    sat_w: bool

    @property
    def saturated(self) -> bool:
        return self.sat_v or self.sat_w


def limit(v: float, w: float, p: LimitParams) -> Limited:
    """Limit a twist.  Non-finite input gives zero twist (flagged as saturated)."""
    if not (math.isfinite(v) and math.isfinite(w)):
        return Limited(0.0, 0.0, True, True)
    if p.mode == "scale":
        f = 1.0
        if abs(v) > p.v_max:
            f = min(f, p.v_max / abs(v))
        if abs(w) > p.w_max:
            f = min(f, p.w_max / abs(w))
        if f < 1.0:
            # the clip only removes the last-bit rounding of v·f, w·f (37·(0.6/37) > 0.6)
            vs = min(max(v * f, -p.v_max), p.v_max)
            ws = min(max(w * f, -p.w_max), p.w_max)
            return Limited(vs, ws, v != 0.0, w != 0.0)
        return Limited(v, w, False, False)
    vl = min(max(v, -p.v_max), p.v_max)
    wl = min(max(w, -p.w_max), p.w_max)
    return Limited(vl, wl, vl != v, wl != w)
