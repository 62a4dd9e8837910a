"""Velocity limiting (pure).  Per-channel clipping by default; curvature-preserving scaling.
Acceleration limiting (optional, after the velocity limits): a ramp from the last applied twist."""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass
from typing import Annotated, Literal, NamedTuple

import msgspec

LimitMode = Literal["clip", "scale"]
LIMIT_MODES: tuple[str, ...] = typing.get_args(LimitMode)
#: an applied command's flags: a velocity limit (v, ω), an acceleration limit (v, ω) changed it
SAT_FLAGS = ("sat_v", "sat_w", "sat_dv", "sat_dw")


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


#: a Pioneer 3-DX's rotational acceleration and deceleration (ARCOS/ARIA: 100 °/s²), rad/s²
PIONEER_ROT_ACCEL = math.radians(100.0)
#: a change within this fraction of a tick's step is the whole step (so a ramp to zero ends
#: after ⌈|v|/(d·T)⌉ ticks, not one more for the rounding of v − d·T − d·T − …)
RAMP_RTOL = 1e-9


@dataclass(frozen=True)
class AccelParams:
    """Acceleration limits of the base, applied after the velocity limits: per tick of period
    T the applied v changes by at most ``dv``·T (m/s², when |v| grows) or ``dv_decel``·T (when
    it shrinks; None: ``dv``), ω by ``dw``·T or ``dw_decel``·T (rad/s²).  The defaults are a
    Pioneer 3-DX's own (ARCOS/ARIA: TransAccel = TransDecel = 300 mm/s², RotAccel = RotDecel
    = 100 °/s²)."""

    dv: Annotated[float, msgspec.Meta(gt=0.0)] = 0.3
    dw: Annotated[float, msgspec.Meta(gt=0.0)] = PIONEER_ROT_ACCEL
    dv_decel: Annotated[float, msgspec.Meta(gt=0.0)] | None = None
    dw_decel: Annotated[float, msgspec.Meta(gt=0.0)] | None = None

    def decel(self) -> tuple[float, float]:
        """(v, ω) deceleration limits."""
        dv = self.dv if self.dv_decel is None else self.dv_decel
        dw = self.dw if self.dw_decel is None else self.dw_decel
        return dv, dw


class Ramped(NamedTuple):
    v: float
    w: float
    sat_dv: bool
    sat_dw: bool


def ramp_to(prev: float, target: float, up: float, down: float, T: float) -> float:
    """The value nearest ``target`` a base reaches from ``prev`` in T: |x| grows by at most
    ``up``·T and shrinks by at most ``down``·T; crossing zero, it stops first (after
    |prev|/down) and speeds up the other way in the time left."""
    s = 1.0 if prev > 0.0 or (prev == 0.0 and target >= 0.0) else -1.0
    a, b = s * prev, s * target  # a ≥ 0: speed in the direction of motion
    hi, lo = a + up * T, a - down * T
    if lo < 0.0 and up != down:
        lo = -up * (T - a / down)
    if b > hi and b - hi > RAMP_RTOL * up * T:
        return s * hi
    if b < lo and lo - b > RAMP_RTOL * max(up, down) * T:
        return s * lo
    return target


def ramp(v: float, w: float, prev: tuple[float, float], p: AccelParams, T: float) -> Ramped:
    """The twist (v, w) — already velocity-limited, finite — as far as the acceleration limits
    let the base go from ``prev`` (the twist it applied last tick) in one tick."""
    dv, dw = p.decel()
    rv = ramp_to(prev[0], v, p.dv, dv, T)
    rw = ramp_to(prev[1], w, p.dw, dw, T)
    return Ramped(rv, rw, rv != v, rw != w)
