"""Tracking control laws behind one interface, registered by name.

Every law is a pure function ``step(params, state, pose, ref) -> (LawOutput, state)`` with an
explicit, immutable state, so a log can be replayed through it.  :class:`Controller` wraps a
law with ``reset()`` / ``step(pose, ref)`` for the processes and the in-process simulation.

Laws (see ``docs/control.md`` for the equations and the derivation of ``mit``):

- ``fixed``: eq. (6) of the paper with constant gains kx, ky.
- ``paper``: eq. (6) + the MIT rule exactly as printed, eqs. (7)–(11); guards only where a
  value would become non-finite, each counted in the state.
- ``mit``:   eq. (6) + a well-posed, error-based, normalised MIT rule with gain projection.
- ``fl``:    the feedback-linearisation law of eqs. (12)–(13), applied at the axle midpoint.
- ``gainadapt``: eq. (6) divided by actuator gains identified online from the measured motion.

Why one file of ~620 lines: every built-in law sits beside the one registry (:data:`LAWS`) and
the eq. (6) they share; a law in a module of its own would import eq. (6) from here while the
registry imported the law back.  A law of one's own is a plugin (docs/extending.md).
"""

from __future__ import annotations

import functools
import math
import sys
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Annotated, Any, NamedTuple

import msgspec

from zentrack.control.config import convert
from zentrack.control.kinematics import A_DEFAULT, T_DEFAULT, BasePose, point_h, wrap_angle
from zentrack.control.limits import LimitParams, limit
from zentrack.control.registry import LAWS_GROUP, merged
from zentrack.control.trajectories import RefSample


class PoseIn(NamedTuple):
    """What a controller sees of the robot: base pose and measured velocities."""

    x: float
    y: float
    theta: float
    v: float = 0.0
    w: float = 0.0


class RefIn(NamedTuple):
    """What a controller sees of the reference (the wire Reference's fields)."""

    t: float
    x: float
    y: float
    vx: float
    vy: float
    theta: float
    v: float
    w: float

    @classmethod
    def from_sample(cls, s: RefSample) -> RefIn:
        return cls(s.t, s.x, s.y, s.vx, s.vy, s.theta, s.v, s.w)


class LawOutput(NamedTuple):
    v: float
    w: float
    ex: float
    ey: float
    kx: float
    ky: float
    extra: dict[str, float]


# ---------------------------------------------------------------------------------------------
# eq. (6): the kinematic tracking controller of point h
# ---------------------------------------------------------------------------------------------


def eq6(
    theta: float,
    ex: float,
    ey: float,
    vxd: float,
    vyd: float,
    kx: float,
    ky: float,
    ix: float,
    iy: float,
    a: float,
) -> tuple[float, float]:
    """[v; ω] = J⁻¹(θ)·[ẋd + Ix tanh(kx x̃/Ix); ẏd + Iy tanh(ky ỹ/Iy)]."""
    ux = vxd + ix * math.tanh(kx * ex / ix)
    uy = vyd + iy * math.tanh(ky * ey / iy)
    c, s = math.cos(theta), math.sin(theta)
    return c * ux + s * uy, (-s * ux + c * uy) / a


def _h_errors(pose: PoseIn, ref: RefIn, a: float) -> tuple[float, float, float, float]:
    hx, hy = point_h(BasePose(pose.x, pose.y, pose.theta), a)
    return ref.x - hx, ref.y - hy, hx, hy


# ---------------------------------------------------------------------------------------------
# fixed
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FixedParams:
    kx: float = 0.1
    ky: float = 0.1
    ix: float = 25.0
    iy: float = 25.0
    a: float = A_DEFAULT


@dataclass(frozen=True)
class EmptyState:
    pass


def fixed_init(p: FixedParams) -> EmptyState:
    return EmptyState()


def fixed_step(
    p: FixedParams, s: EmptyState, pose: PoseIn, ref: RefIn
) -> tuple[LawOutput, EmptyState]:
    ex, ey, _, _ = _h_errors(pose, ref, p.a)
    v, w = eq6(pose.theta, ex, ey, ref.vx, ref.vy, p.kx, p.ky, p.ix, p.iy, p.a)
    return LawOutput(v, w, ex, ey, p.kx, p.ky, {}), s


# ---------------------------------------------------------------------------------------------
# paper: MIT rule exactly as printed (eqs. 7-11)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PaperParams:
    """Parameters of the printed law (Section III of the paper)."""

    kx0: float = 0.1
    ky0: float = 0.1
    ix: float = 25.0
    iy: float = 25.0
    a: float = A_DEFAULT
    a1: float = 10.0
    a2: float = 10.0
    b1: float = 1.0
    b2: float = 1.0
    gamma_x: float = 0.98
    gamma_y: float = 0.98
    T: float = T_DEFAULT
    #: guard: |l| is clipped to 1 − atanh_margin before atanh (needs |l| < 1)
    atanh_margin: float = 1e-12
    #: guard: |k| is kept ≥ k_floor inside 1/k² (k = 0 would divide by zero)
    k_floor: float = 1e-9


@dataclass(frozen=True)
class PaperState:
    kx: float
    ky: float
    xm: float | None = None
    ym: float | None = None
    guard_atanh: int = 0
    guard_k_floor: int = 0
    guard_nonfinite: int = 0


def paper_init(p: PaperParams) -> PaperState:
    return PaperState(kx=p.kx0, ky=p.ky0)


def _paper_axis(
    k: float,
    e: float,
    pos: float,
    m: float,
    d: float,
    big_i: float,
    gamma: float,
    T: float,
    margin: float,
    k_floor: float,
) -> tuple[float, int, int, int]:
    """One axis of eq. (10)-(11): k(t+1) = k(t) − T γ e ∂e/∂k, ∂e/∂k = −(I/k²) atanh(l)."""
    g_atanh = g_floor = g_nonfinite = 0
    lv = (pos - m - 2.0 * d) / big_i
    lim = 1.0 - margin
    if not abs(lv) < lim:
        lv = math.copysign(lim, lv)
        g_atanh = 1
    kk = k
    if abs(kk) < k_floor:
        kk = math.copysign(k_floor, kk) if kk != 0.0 else k_floor
        g_floor = 1
    de_dk = -(big_i / (kk * kk)) * math.atanh(lv)
    k_new = k - T * gamma * e * de_dk
    if not math.isfinite(k_new):
        k_new = k
        g_nonfinite = 1
    return k_new, g_atanh, g_floor, g_nonfinite


def paper_step(
    p: PaperParams, s: PaperState, pose: PoseIn, ref: RefIn
) -> tuple[LawOutput, PaperState]:
    ex_t, ey_t, hx, hy = _h_errors(pose, ref, p.a)
    # control with the gains in use at this sample (eq. 6)
    v, w = eq6(pose.theta, ex_t, ey_t, ref.vx, ref.vy, s.kx, s.ky, p.ix, p.iy, p.a)
    # reference model (9), started at the plant's first output, exact ZOH discretisation
    xm = hx if s.xm is None else s.xm
    ym = hy if s.ym is None else s.ym
    # MRAC reading of the undefined e: ex = x − xm (model-following error of h)
    emx, emy = hx - xm, hy - ym
    kx, gx1, gx2, gx3 = _paper_axis(
        s.kx, emx, hx, xm, ref.x, p.ix, p.gamma_x, p.T, p.atanh_margin, p.k_floor
    )
    ky, gy1, gy2, gy3 = _paper_axis(
        s.ky, emy, hy, ym, ref.y, p.iy, p.gamma_y, p.T, p.atanh_margin, p.k_floor
    )
    fx, fy = math.exp(-p.a1 * p.T), math.exp(-p.a2 * p.T)
    xm_next = fx * xm + (1.0 - fx) * (p.b1 / p.a1) * ref.x
    ym_next = fy * ym + (1.0 - fy) * (p.b2 / p.a2) * ref.y
    ns = PaperState(
        kx=kx,
        ky=ky,
        xm=xm_next,
        ym=ym_next,
        guard_atanh=s.guard_atanh + gx1 + gy1,
        guard_k_floor=s.guard_k_floor + gx2 + gy2,
        guard_nonfinite=s.guard_nonfinite + gx3 + gy3,
    )
    extra = {
        "xm": xm,
        "ym": ym,
        "emx": emx,
        "emy": emy,
        "guard_atanh": float(ns.guard_atanh),
        "guard_k_floor": float(ns.guard_k_floor),
        "guard_nonfinite": float(ns.guard_nonfinite),
    }
    return LawOutput(v, w, ex_t, ey_t, s.kx, s.ky, extra), ns


# ---------------------------------------------------------------------------------------------
# mit: well-posed MIT rule (error-based, normalised, projected) - derivation in docs/control.md
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MitParams:
    """Error-model MIT rule.

    Reference model of the tracking error: ėm = −am·em (em starts at the first error).
    Sensitivity of the closed loop ė = −I tanh(k e / I):  ṡ = −sech²(k e/I)·(e + k s), s = ∂e/∂k.
    Normalised MIT rule: k̇ = −γ ε s / (α + s²), ε = e − em; k projected onto [k_min, k_max].
    """

    kx0: float = 0.1
    ky0: float = 0.1
    ix: float = 25.0
    iy: float = 25.0
    a: float = A_DEFAULT
    am: float = 1.0
    gamma: float = 2.0
    alpha: float = 0.01
    k_min: Annotated[float, msgspec.Meta(gt=0.0)] = 0.1
    k_max: float = 5.0
    T: float = T_DEFAULT
    #: do not adapt on a sample where the velocity limits would change the command
    freeze_when_saturated: bool = True
    v_max: float = LimitParams.v_max
    w_max: float = LimitParams.w_max

    def __post_init__(self) -> None:
        """The rules across fields (the ranges of single fields are their annotations')."""
        if not 0.0 < self.k_min <= self.k_max:
            raise ValueError(
                f"mit.k_min/k_max: need 0 < k_min <= k_max, got {self.k_min}, {self.k_max}"
            )
        if not self.k_max < 2.0 / self.T:
            raise ValueError(
                f"mit.k_max: must be below the sampling limit 2/T = {2.0 / self.T:g}, got {self.k_max}"
            )
        if not self.k_min <= self.kx0 <= self.k_max or not self.k_min <= self.ky0 <= self.k_max:
            raise ValueError("mit.kx0/ky0: initial gains must lie in [k_min, k_max]")


@dataclass(frozen=True)
class MitState:
    kx: float
    ky: float
    emx: float | None = None
    emy: float | None = None
    sx: float = 0.0
    sy: float = 0.0
    projected: int = 0
    frozen: int = 0


def mit_init(p: MitParams) -> MitState:
    return MitState(kx=p.kx0, ky=p.ky0)


def _mit_axis(
    k: float, e: float, em: float, sens: float, big_i: float, p: MitParams, adapt: bool
) -> tuple[float, float, float, int]:
    u = k * e / big_i
    sech2 = 1.0 / math.cosh(u) ** 2 if abs(u) < 350.0 else 0.0
    sens_next = sens + p.T * (-sech2 * (e + k * sens))
    em_next = em * math.exp(-p.am * p.T)
    if not adapt:
        return k, sens_next, em_next, 0
    eps = e - em
    k_new = k - p.T * p.gamma * eps * sens / (p.alpha + sens * sens)
    projected = 0
    if k_new > p.k_max:
        k_new, projected = p.k_max, 1
    elif k_new < p.k_min:
        k_new, projected = p.k_min, 1
    return k_new, sens_next, em_next, projected


def mit_step(p: MitParams, s: MitState, pose: PoseIn, ref: RefIn) -> tuple[LawOutput, MitState]:
    ex, ey, _, _ = _h_errors(pose, ref, p.a)
    v, w = eq6(pose.theta, ex, ey, ref.vx, ref.vy, s.kx, s.ky, p.ix, p.iy, p.a)
    emx = ex if s.emx is None else s.emx
    emy = ey if s.emy is None else s.emy
    adapt = True
    if p.freeze_when_saturated:
        lim = limit(v, w, LimitParams(v_max=p.v_max, w_max=p.w_max))
        adapt = not (lim.sat_v or lim.sat_w)
    kx, sx, emx_n, px = _mit_axis(s.kx, ex, emx, s.sx, p.ix, p, adapt)
    ky, sy, emy_n, py = _mit_axis(s.ky, ey, emy, s.sy, p.iy, p, adapt)
    ns = MitState(
        kx=kx,
        ky=ky,
        emx=emx_n,
        emy=emy_n,
        sx=sx,
        sy=sy,
        projected=s.projected + px + py,
        frozen=s.frozen + (0 if adapt else 1),
    )
    extra = {
        "emx": emx,
        "emy": emy,
        "sx": s.sx,
        "sy": s.sy,
        "projected": float(ns.projected),
        "frozen": float(ns.frozen),
    }
    return LawOutput(v, w, ex, ey, s.kx, s.ky, extra), ns


# ---------------------------------------------------------------------------------------------
# gainadapt: eq. (6) with an estimated actuator gain (certainty equivalence) - docs/control.md
# ---------------------------------------------------------------------------------------------

Positive = Annotated[float, msgspec.Meta(gt=0.0)]


@dataclass(frozen=True)
class GainAdaptParams:
    """eq. (6) divided by estimated actuator gains ĝv, ĝw (certainty equivalence):

        [v; ω] = diag(1/ĝv, 1/ĝw)·J⁻¹(θ)·[ẋd + Ix tanh(kx x̃/Ix); ẏd + Iy tanh(ky ỹ/Iy)]

    ĝ is identified from the measured motion of the base over the last tick against the
    command that caused it (the limited command of ``delay_ticks`` + 1 ticks ago), with the
    normalised gradient law ĝ ← ĝ + μ·ε·φ/(δ + φ²) − σ·(ĝ − ĝ0), ε = y − ĝ·φ, projected onto
    [g_min, g_max].  Derivation and assumptions: docs/control.md, ``gainadapt``."""

    kx: Positive = 1.0
    ky: Positive = 1.0
    ix: Positive = 25.0
    iy: Positive = 25.0
    a: Positive = A_DEFAULT
    #: initial estimates (and the point σ leaks towards)
    gv0: Positive = 1.0
    gw0: Positive = 1.0
    #: projection range of ĝv, ĝw
    g_min: Positive = 0.25
    g_max: Positive = 4.0
    #: step of the normalised gradient law; the Lyapunov decrease needs 0 < μ < 2
    mu: Annotated[float, msgspec.Meta(gt=0.0, lt=2.0)] = 0.1
    #: normalisation of the v (m²/s²) and ω (rad²/s²) updates: the law is dead below ~√δ
    delta_v: Positive = 0.01
    delta_w: Positive = 0.01
    #: time constant (s) of the first-order low-pass applied alike to the measured motion y
    #: and to the regressor φ (keeps y = g·φ; removes what an actuator lag distorts); 0: none
    tau_f: Annotated[float, msgspec.Meta(ge=0.0)] = 1.0
    #: σ-modification (leakage towards ĝ0) per tick; 0: none
    sigma: Annotated[float, msgspec.Meta(ge=0.0, lt=1.0)] = 0.0
    #: the command delay assumed by the estimator (aligns the regressor; control is not changed)
    delay_ticks: Annotated[int, msgspec.Meta(ge=0, le=1000)] = 0
    T: Positive = T_DEFAULT
    v_max: Positive = LimitParams.v_max
    w_max: Positive = LimitParams.w_max

    def __post_init__(self) -> None:
        """The rules across fields (the ranges of single fields are their annotations')."""
        if not self.g_min <= self.g_max:
            raise ValueError(
                f"gainadapt.g_min/g_max: need g_min <= g_max, got {self.g_min}, {self.g_max}"
            )
        for name in ("gv0", "gw0"):
            if not self.g_min <= getattr(self, name) <= self.g_max:
                raise ValueError(f"gainadapt.{name}: must lie in [g_min, g_max]")


@dataclass(frozen=True)
class GainAdaptState:
    gv: float
    gw: float
    #: the base pose measured at the last call (None: none, or it was not finite)
    prev: tuple[float, float, float] | None = None
    #: the reference time ``ref.t`` of that call: the regression needs the two poses one tick
    #: (T) apart, and a tick without a pose (a drop-out) does not call the law
    prev_t: float | None = None
    #: the last ``delay_ticks`` + 1 limited commands (v, ω), oldest first
    past: tuple[tuple[float, float], ...] = ()
    #: filtered (y_v, y_ω, φ_v, φ_ω); None before the first measurement
    filt: tuple[float, float, float, float] | None = None
    updates: int = 0
    projected: int = 0
    #: ticks whose measurement or regression was not finite (no update)
    skipped: int = 0


def gainadapt_init(p: GainAdaptParams) -> GainAdaptState:
    return GainAdaptState(gv=p.gv0, gw=p.gw0)


def measured_motion(
    prev: tuple[float, float, float], pose: PoseIn, T: float
) -> tuple[float, float]:
    """(arc length / T, heading change / T) of the base between two measured poses: the
    inverse of the exact arc (``kinematics.integrate_arc``) - the chord along the mid heading
    times (Δθ/2)/sin(Δθ/2).  Built from differences only: invariant to translation."""
    dth = wrap_angle(pose.theta - prev[2])
    mid = prev[2] + 0.5 * dth
    chord = (pose.x - prev[0]) * math.cos(mid) + (pose.y - prev[1]) * math.sin(mid)
    half = 0.5 * dth
    corr = 1.0 + half * half / 6.0 if abs(half) < 1e-4 else half / math.sin(half)
    return chord * corr / T, dth / T


def _gain_update(
    g: float, y: float, phi: float, delta: float, g0: float, p: GainAdaptParams
) -> tuple[float, int]:
    """One normalised-gradient step on ε = y − ĝφ, with σ-leakage and projection."""
    g_new = g + p.mu * (y - g * phi) * phi / (delta + phi * phi) - p.sigma * (g - g0)
    if g_new > p.g_max:
        return p.g_max, 1
    if g_new < p.g_min:
        return p.g_min, 1
    return g_new, 0


def gainadapt_step(
    p: GainAdaptParams, s: GainAdaptState, pose: PoseIn, ref: RefIn
) -> tuple[LawOutput, GainAdaptState]:
    gv, gw = s.gv, s.gw
    updates, projected, skipped = s.updates, s.projected, s.skipped
    filt = s.filt
    past = s.past
    # the last call one tick ago (within T/2)?  After a drop-out the previous pose is older
    # and the commands in between were not seen: no update, and the command history restarts
    gap = math.inf if s.prev_t is None else ref.t - s.prev_t
    one_tick = abs(gap - p.T) <= 0.5 * p.T
    if s.prev is not None and not one_tick:
        skipped += 1
        past = ()
    # 1. identification from the motion over the last tick (the command d + 1 ticks ago)
    elif s.prev is not None and len(past) == p.delay_ticks + 1:
        raw = (*measured_motion(s.prev, pose, p.T), *past[0])
        if all(math.isfinite(z) for z in raw):
            if filt is None:
                filt = raw
            else:
                c = p.T / (p.tau_f + p.T)
                filt = tuple(f + c * (r - f) for f, r in zip(filt, raw, strict=True))  # type: ignore[assignment]
            yv, yw, phv, phw = filt
            gv, pv = _gain_update(gv, yv, phv, p.delta_v, p.gv0, p)
            gw, pw = _gain_update(gw, yw, phw, p.delta_w, p.gw0, p)
            updates, projected = updates + 1, projected + pv + pw
        else:
            skipped += 1
    # 2. control: eq. (6) with the fixed gains, divided by the estimated actuator gains
    ex, ey, _, _ = _h_errors(pose, ref, p.a)
    v0, w0 = eq6(pose.theta, ex, ey, ref.vx, ref.vy, p.kx, p.ky, p.ix, p.iy, p.a)
    v, w = v0 / gv, w0 / gw
    lim = limit(v, w, LimitParams(v_max=p.v_max, w_max=p.w_max))
    finite = all(math.isfinite(z) for z in pose[:3])
    ns = GainAdaptState(
        gv=gv,
        gw=gw,
        prev=(pose.x, pose.y, pose.theta) if finite else None,
        prev_t=ref.t if math.isfinite(ref.t) else None,
        past=(*past, (lim.v, lim.w))[-(p.delay_ticks + 1) :],
        filt=filt,
        updates=updates,
        projected=projected,
        skipped=skipped,
    )
    extra = {
        "gv": gv,
        "gw": gw,
        "updates": float(updates),
        "projected": float(projected),
        "skipped": float(skipped),
    }
    return LawOutput(v, w, ex, ey, p.kx, p.ky, extra), ns


# ---------------------------------------------------------------------------------------------
# fl: feedback linearisation (eqs. 12-13), at the axle midpoint
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FlParams:
    """eqs. (12)-(13).  Applied at the axle midpoint: the base reference is the point
    ``hd − a·(cos θd, sin θd)``, so that h = hd when the base is on it with heading θd."""

    zeta: Annotated[float, msgspec.Meta(gt=0.0, lt=1.0)] = 0.7
    b: Annotated[float, msgspec.Meta(gt=0.0)] = 10.0
    a: float = A_DEFAULT


def fl_init(p: FlParams) -> EmptyState:
    return EmptyState()


def fl_step(p: FlParams, s: EmptyState, pose: PoseIn, ref: RefIn) -> tuple[LawOutput, EmptyState]:
    ex, ey, _, _ = _h_errors(pose, ref, p.a)
    xd = ref.x - p.a * math.cos(ref.theta)
    yd = ref.y - p.a * math.sin(ref.theta)
    dx, dy = xd - pose.x, yd - pose.y
    c, sn = math.cos(pose.theta), math.sin(pose.theta)
    eth = wrap_angle(ref.theta - pose.theta)
    vd, wd = ref.v, ref.w
    k1 = k3 = 2.0 * p.zeta * math.sqrt(wd * wd + p.b * vd * vd)
    k2 = p.b * abs(vd)
    sign_vd = (vd > 0) - (vd < 0)
    v = vd * math.cos(eth) + k1 * (dx * c + dy * sn)
    w = wd + k2 * sign_vd * (dy * c - dx * sn) + k3 * eth
    return LawOutput(v, w, ex, ey, k1, k2, {"k1": k1, "k2": k2, "k3": k3, "etheta": eth}), s


# ---------------------------------------------------------------------------------------------
# registry and the stateful wrapper
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Law:
    name: str
    params_type: type
    init: Callable[[Any], Any]
    step: Callable[[Any, Any, PoseIn, RefIn], tuple[LawOutput, Any]]
    doc: str = ""


#: the built-in laws; :func:`laws` adds the installed plugins' (entry points ``zentrack.laws``)
LAWS: dict[str, Law] = {
    "fixed": Law("fixed", FixedParams, fixed_init, fixed_step, "eq. (6), constant gains"),
    "paper": Law("paper", PaperParams, paper_init, paper_step, "eq. (6) + MIT rule as printed"),
    "mit": Law("mit", MitParams, mit_init, mit_step, "eq. (6) + well-posed normalised MIT rule"),
    "fl": Law("fl", FlParams, fl_init, fl_step, "feedback linearisation, eqs. (12)-(13)"),
    "gainadapt": Law(
        "gainadapt",
        GainAdaptParams,
        gainadapt_init,
        gainadapt_step,
        "eq. (6) / identified actuator gains (certainty equivalence, normalised gradient)",
    ),
}


@functools.cache
def laws() -> Mapping[str, Law]:
    """Every law by name: the built-in ones and those of installed plugins
    (control/registry.py, docs/extending.md; read once per process, on first use)."""
    return types.MappingProxyType(merged(LAWS_GROUP, LAWS, Law, "law"))


def get_law(name: str) -> Law:
    known = laws()
    try:
        return known[name]
    except KeyError:
        raise ValueError(f"unknown control law {name!r}; registered: {sorted(known)}") from None


def make_params(law: str, values: dict[str, Any] | None = None) -> Any:
    """A law's parameter dataclass from a plain dict, typed by its annotations
    (:func:`zentrack.control.config.convert`); a :class:`ConfigError` names the law and the
    parameter: ``fixed.kx: expected a number, got 'high'``, ``fixed.kz: unknown parameter``."""
    return convert(dict(values or {}), get_law(law).params_type, "parameter", at=law)


def finite_answer(out: LawOutput) -> bool:
    """Whether an answer's command, errors and gains are all finite (its extras may not be:
    they are only a record, and the processes drop the non-finite ones)."""
    return all(math.isfinite(x) for x in (out.v, out.w, out.ex, out.ey, out.kx, out.ky))


def finite_state(state: Any) -> bool:
    """Whether every number a law's state holds is finite: floats, in dataclass fields,
    tuples, lists, dict values and numpy float arrays, at any depth (what it cannot look into
    — ints, strings, None, other objects — counts as finite)."""
    if isinstance(state, float):
        return math.isfinite(state)
    if isinstance(state, (int, str, bytes)) or state is None:
        return True
    np = sys.modules.get("numpy")  # an array exists only where numpy is loaded: no import here
    if np is not None and isinstance(state, np.ndarray):
        return state.dtype.kind not in "fc" or bool(np.isfinite(state).all())
    if is_dataclass(state) and not isinstance(state, type):
        return all(finite_state(getattr(state, f.name)) for f in fields(state))
    if isinstance(state, (tuple, list)):
        return all(finite_state(x) for x in state)
    if isinstance(state, Mapping):
        return all(finite_state(x) for x in state.values())
    return True


def guarded_step(
    law: Law, params: Any, state: Any, pose: PoseIn, ref: RefIn
) -> tuple[LawOutput, Any, bool]:
    """One step of ``law`` under the rule every law (built-in or plugin) runs by, in every
    caller (the controller process, ``zentrack simulate``, replay): a step whose answer or
    new state is not finite does not replace the state — the previous one stays, so a single
    tick of extreme but valid inputs (its errors overflow) costs that tick only, instead of
    poisoning the law for the rest of the run.  Returns (answer, state to go on from,
    whether the new state was taken)."""
    out, new = law.step(params, state, pose, ref)
    if finite_answer(out) and finite_state(new):
        return out, new, True
    return out, state, False


@dataclass
class Controller:
    """A law with its parameters and current state: ``reset()`` and ``step(pose, ref)``
    (:func:`guarded_step`'s rule; ``kept``: how many steps left the state as it was)."""

    law: Law
    params: Any
    state: Any = field(init=False)
    kept: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.reset()

    @classmethod
    def create(cls, law: str, params: Any = None) -> Controller:
        lw = get_law(law)
        if params is None or isinstance(params, dict):
            params = make_params(law, params)
        return cls(lw, params)

    def reset(self) -> None:
        self.state = self.law.init(self.params)

    def step(self, pose: PoseIn, ref: RefIn) -> LawOutput:
        out, self.state, taken = guarded_step(self.law, self.params, self.state, pose, ref)
        self.kept += not taken
        return out

    def with_params(self, **changes: Any) -> Controller:
        return Controller(self.law, replace(self.params, **changes))
