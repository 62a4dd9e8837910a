"""Plant identification from a log (pure numpy; the CLI is ``deploy/identify_cmd.py``;
docs/replay.md "Identification").

Input: one robot's Applied commands (what the robot executed — after selection, deadman and
limits; held over ticks without one, as the robot holds them) and its measured velocities
(Pose ``v``, ``w``: the odometry twist).  The model, per axis (v and ω), with one command delay
of ``d`` whole ticks shared by both::

    y[k+1] = a·y[k] + b·u[k−d] (+ c·z[k])       a = exp(−T/τ), K = b/(1 − a)

the exact zero-order-hold discretisation of a first-order lag τ ẏ = −y + K u (``dynamic``;
τ = θ1/θ4 for v and θ2/θ6 for ω, K = gain/θ4 and gain/θ6), or ``y[k+1] = K·u[k−d]``
(``kinematic``: τ = 0).  The cross terms of the Martins model enter as ``z = ω²`` (v: c = θ3·b)
and ``z = u·ω`` (ω: c = −θ5·b); they are kept when their t-statistic exceeds
:data:`T_STAT` (else reported as not identifiable from the log and written as 0).

Fit: for every candidate delay, linear least squares of the equation error
(``numpy.linalg.lstsq``); the delay with the smallest normalised residual wins.  Then, for the
dynamic model, the pole and gain of each axis by **output error** — the parameters whose
*simulated* velocity (driven by the logged commands alone) best fits the measured one: a grid
over the pole refined by golden-section search, the gain and the initial value linear given the
pole.  Hand-written because scipy is not installed here (nor a dependency) and the problem is
one-dimensional once the linear parameters are eliminated; numpy does the work vectorised.

Noise: odometry noise on x, y, θ does not enter the fit (it uses the reported velocities, not
differentiated poses).  Noise on the reported v, ω biases the equation-error fit (its regressor
y[k] is noisy: τ comes out short — 0.14 s for 0.26 s at σ = 0.05 m/s on a 12 s lemniscate);
the output-error fit has no noisy regressor and is consistent under white measurement noise
(0.27 s there; Ljung, *System Identification*, 2nd ed., 1999, §7.3 and §8).  Instrumental
variables were tried and dropped: the v command of a tracking run is too smooth to be a strong
instrument (0.33–0.40 s in the same case).  The cross terms are judged on the least-squares fit.

:func:`drift` re-simulates the log's commands through a plant (``control/plant.py``, noise
off) from the first logged pose: the pose drift against the logged poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from zentrack.analysis.align import to_result
from zentrack.analysis.log import RunLog
from zentrack.analysis.replay import ReplayError, pick_robot
from zentrack.control.kinematics import BasePose
from zentrack.control.plant import MAX_SUBSTEPS, PlantParams, plant_init, plant_step

#: a cross term is kept when |estimate| / standard error exceeds this
T_STAT = 3.0
#: default largest command delay tried (ticks)
MAX_DELAY = 10
#: below this fraction of T a time constant is taken as 0 (the kinematic model): a lag of
#: τ < 0.1·T leaves less than e⁻¹⁰ of a step after one tick — not seen at the tick rate
TAU_ZERO = 0.1


class IdentifyError(ReplayError):
    """A log the plant cannot be identified from; the message says why."""


@dataclass
class Axis:
    """The fit of one velocity axis."""

    name: str
    gain: float
    tau: float
    a: float
    b: float
    #: the cross term's coefficient c, its standard error, and whether it is kept
    cross: float = 0.0
    cross_se: float = math.nan
    cross_kept: bool = False
    #: one-step-ahead (equation error) and simulated (output error) residual RMS
    residual: float = math.nan
    sim_residual: float = math.nan
    method: str = "least squares"

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class Identification:
    robot: str
    model: str
    T: float
    delay_ticks: int
    v: Axis
    w: Axis
    samples: int
    #: normalised residual of every candidate delay
    delays: dict[int, float]
    theta3: float | None = None
    theta5: float | None = None
    notes: list[str] = field(default_factory=list)
    drift: dict[str, float] = field(default_factory=dict)
    drift_nominal: dict[str, float] = field(default_factory=dict)

    def plant(self) -> PlantParams:
        """The identified plant as a plant table's :class:`PlantParams` (noise, slip and
        drop-outs off: they are not identified)."""
        tv, tw = self.v.tau, self.w.tau
        if self.model == "kinematic" or max(tv, tw) < TAU_ZERO * self.T:
            return PlantParams(
                model="kinematic",
                gain_v=_gain(self.v.gain),
                gain_w=_gain(self.w.gain),
                delay_ticks=self.delay_ticks,
            )
        floor = TAU_ZERO * self.T
        tv, tw = max(tv, floor), max(tw, floor)
        # RK4 is stable for h/τ < 2.78: keep h ≤ τ/3
        substeps = min(MAX_SUBSTEPS, max(10, math.ceil(3.0 * self.T / min(tv, tw))))
        t4, t6 = 1.0 / self.v.gain, 1.0 / self.w.gain
        theta = (tv * t4, tw * t6, self.theta3 or 0.0, t4, self.theta5 or 0.0, t6)
        return PlantParams(
            model="dynamic", theta=theta, substeps=substeps, delay_ticks=self.delay_ticks
        )

    def plant_table(self) -> dict[str, Any]:
        """The plant as a TOML table (``[robots.plant]``; a sweep's ``[[plants]]`` entry with a
        ``label`` added): the fields that differ from the defaults."""
        p = self.plant()
        base = PlantParams()
        out: dict[str, Any] = {"model": p.model}
        for k in ("theta", "substeps", "gain_v", "gain_w", "delay_ticks"):
            val = getattr(p, k)
            if val != getattr(base, k):
                out[k] = [float(x) for x in val] if k == "theta" else val
        return out

    def as_dict(self) -> dict[str, Any]:
        return {
            "robot": self.robot,
            "model": self.model,
            "T": self.T,
            "delay_ticks": self.delay_ticks,
            "gain_v": self.v.gain,
            "gain_w": self.w.gain,
            "tau_v": self.v.tau,
            "tau_w": self.w.tau,
            "theta3": self.theta3,
            "theta5": self.theta5,
            "v": self.v.as_dict(),
            "w": self.w.as_dict(),
            "samples": self.samples,
            "delays": {str(k): v for k, v in self.delays.items()},
            "drift": self.drift,
            "drift_nominal": self.drift_nominal,
            "plant": self.plant_table(),
            "notes": self.notes,
        }


def _gain(g: float) -> float:
    return float(min(max(g, 1e-6), 10.0))


# ---------------------------------------------------------------------------------------------
# the data of a log
# ---------------------------------------------------------------------------------------------


@dataclass
class Series:
    """One robot's ticks: applied command u, measured velocity y, measured pose."""

    T: float
    u_v: np.ndarray
    u_w: np.ndarray
    y_v: np.ndarray
    y_w: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray


def series(log: RunLog, robot: str | None = None) -> tuple[str, Series]:
    robot = pick_robot(log, robot)
    r = log.robots[robot]
    if r.applied is None or not r.applied.msgs:
        raise IdentifyError(
            f"{log.path}: robot {robot!r} has no Applied messages: what the robot executed is "
            "needed to identify its plant"
        )
    res = to_result(log, robot)
    s = Series(
        log.T(),
        np.asarray(res.applied["v"], float),
        np.asarray(res.applied["w"], float),
        np.asarray(res.pose["v"], float),
        np.asarray(res.pose["w"], float),
        np.asarray(res.pose["x"], float),
        np.asarray(res.pose["y"], float),
        np.asarray(res.pose["theta"], float),
    )
    for name, y, u in (("v", s.y_v, s.u_v), ("w", s.y_w, s.u_w)):
        yf = y[np.isfinite(y)]
        if len(yf) < 10:
            raise IdentifyError(f"{log.path}: robot {robot!r}: fewer than 10 poses")
        if not np.any(yf != 0.0) and np.any(u != 0.0):
            raise IdentifyError(
                f"{log.path}: robot {robot!r}: the poses carry no measured velocity {name} "
                "(all zero while commands are not): nothing to fit"
            )
    return robot, s


# ---------------------------------------------------------------------------------------------
# fitting
# ---------------------------------------------------------------------------------------------


def _delayed(u: np.ndarray, d: int) -> np.ndarray:
    """u[k − d] (zero before the run: the robot's delay line starts with zero commands)."""
    if d == 0:
        return u.copy()
    return np.concatenate((np.zeros(d), u[:-d]))


@dataclass
class _Fit:
    coef: np.ndarray
    se: np.ndarray
    sse: float
    rows: np.ndarray


def _lstsq(X: np.ndarray, target: np.ndarray) -> _Fit:
    ok = np.all(np.isfinite(X), axis=1) & np.isfinite(target)
    Xo, yo = X[ok], target[ok]
    coef, *_ = np.linalg.lstsq(Xo, yo, rcond=None)
    res = yo - Xo @ coef
    sse = float(res @ res)
    dof = max(1, len(yo) - X.shape[1])
    try:
        cov = (sse / dof) * np.linalg.inv(Xo.T @ Xo)
        se = np.sqrt(np.abs(np.diag(cov)))
    except np.linalg.LinAlgError:
        se = np.full(X.shape[1], math.inf)
    return _Fit(coef, se, sse, ok)


def _regressors(
    s: Series, d: int, model: str, yv: np.ndarray, yw: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The regressor matrices of v and ω (rows k = 0 … n−2), from the velocities yv, yw (the
    measured ones)."""
    uv, uw = _delayed(s.u_v, d)[:-1], _delayed(s.u_w, d)[:-1]
    if model == "kinematic":
        return uv[:, None], uw[:, None]
    v0, w0 = yv[:-1], yw[:-1]
    return (
        np.column_stack((v0, uv, w0 * w0)),
        np.column_stack((w0, uw, v0 * w0)),
    )


def _simulate(
    s: Series, d: int, model: str, cv: np.ndarray, cw: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The velocities the fitted model gives under the logged commands (noise-free)."""
    n = len(s.u_v)
    uv, uw = _delayed(s.u_v, d), _delayed(s.u_w, d)
    v, w = np.zeros(n), np.zeros(n)
    first = int(np.argmax(np.isfinite(s.y_v) & np.isfinite(s.y_w)))
    v[: first + 1], w[: first + 1] = np.nan_to_num(s.y_v[first]), np.nan_to_num(s.y_w[first])
    for k in range(first, n - 1):
        if model == "kinematic":
            v[k + 1], w[k + 1] = cv[0] * uv[k], cw[0] * uw[k]
        else:
            v[k + 1] = cv[0] * v[k] + cv[1] * uv[k] + cv[2] * w[k] * w[k]
            w[k + 1] = cw[0] * w[k] + cw[1] * uw[k] + cw[2] * v[k] * w[k]
        if not (abs(v[k + 1]) < 1e6 and abs(w[k + 1]) < 1e6):
            v[k + 1 :], w[k + 1 :] = np.nan, np.nan
            break
    return v, w


def _rms(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a * a))) if len(a) else math.nan


def _sim_error(s: Series, sim: tuple[np.ndarray, np.ndarray]) -> tuple[float, float]:
    return _rms(sim[0] - s.y_v), _rms(sim[1] - s.y_w)


def fit(s: Series, model: str = "dynamic", max_delay: int = MAX_DELAY) -> dict[str, Any]:
    """The fit of both axes: delay, coefficients, residuals (see the module docstring)."""
    if model not in ("dynamic", "kinematic"):
        raise IdentifyError(f"--model: expected kinematic or dynamic, got {model!r}")
    n = len(s.u_v)
    max_delay = max(0, min(max_delay, n // 4))
    tv, tw = s.y_v[1:], s.y_w[1:]
    var_v = float(np.nanvar(tv)) or 1.0
    var_w = float(np.nanvar(tw)) or 1.0
    score: dict[int, float] = {}
    fits: dict[int, tuple[_Fit, _Fit]] = {}
    for d in range(max_delay + 1):
        Xv, Xw = _regressors(s, d, model, s.y_v, s.y_w)
        fv, fw = _lstsq(Xv, tv), _lstsq(Xw, tw)
        score[d] = fv.sse / (var_v * max(1, fv.rows.sum())) + fw.sse / (
            var_w * max(1, fw.rows.sum())
        )
        fits[d] = (fv, fw)
    d = min(score, key=lambda k: score[k])
    fv, fw = fits[d]
    cv, cw = fv.coef.copy(), fw.coef.copy()
    method = "least squares"
    if model == "dynamic":
        # output error: unbiased under noise on the measured velocities, where the equation
        # error's regressor y[k] is noisy (its τ comes out short)
        for c, se, y, u in ((cv, fv.se, s.y_v, s.u_v), (cw, fw.se, s.y_w, s.u_w)):
            c[0], c[1] = output_error(y, _delayed(u, d))
            if not abs(c[2]) > T_STAT * se[2]:
                c[2] = 0.0  # not identifiable: left out of the simulated model
        method = "output error"
    sim = _simulate(s, d, model, cv, cw)
    err = _sim_error(s, sim)
    return {
        "delay": d,
        "score": score,
        "cv": cv,
        "cw": cw,
        "se_v": fv.se,
        "se_w": fw.se,
        "ls_v": fv.coef,
        "ls_w": fw.coef,
        "res_v": math.sqrt(fv.sse / max(1, fv.rows.sum())),
        "res_w": math.sqrt(fw.sse / max(1, fw.rows.sum())),
        "sim_v": err[0],
        "sim_w": err[1],
        "samples": int(min(fv.rows.sum(), fw.rows.sum())),
        "method": method,
    }


def _oe_sse(y: np.ndarray, u: np.ndarray, poles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each pole a: the least-squares b (and initial value) of y[k] ≈ aᵏ·y0 + b·g[k],
    g[k+1] = a·g[k] + u[k], and its sum of squared errors (vectorised over the poles)."""
    n = len(y)
    g = np.zeros((n, len(poles)))
    for k in range(n - 1):
        g[k + 1] = poles * g[k] + u[k]
    decay = poles[None, :] ** np.arange(n, dtype=float)[:, None]
    ok = np.isfinite(y)
    yo, go, do = y[ok], g[ok], decay[ok]
    # 2×2 normal equations per pole: columns (decay, g)
    s_dd = np.einsum("ij,ij->j", do, do)
    s_dg = np.einsum("ij,ij->j", do, go)
    s_gg = np.einsum("ij,ij->j", go, go)
    r_d = do.T @ yo
    r_g = go.T @ yo
    det = s_dd * s_gg - s_dg * s_dg
    with np.errstate(divide="ignore", invalid="ignore"):
        y0 = np.where(det > 0, (s_gg * r_d - s_dg * r_g) / det, 0.0)
        b = np.where(det > 0, (s_dd * r_g - s_dg * r_d) / det, r_g / np.maximum(s_gg, 1e-300))
    resid = yo[:, None] - do * y0[None, :] - go * b[None, :]
    return np.einsum("ij,ij->j", resid, resid), b


def output_error(y: np.ndarray, u: np.ndarray) -> tuple[float, float]:
    """(a, b) of y[k+1] = a·y[k] + b·u[k] minimising the *simulated* output's squared error
    against the measured y (the initial value fitted too): a grid over the pole a ∈ [0, 1),
    refined by golden-section search around the best; b is linear given a (closed form)."""
    grid = np.linspace(0.0, 0.999, 111)
    sse, _ = _oe_sse(y, u, grid)
    i = int(np.argmin(sse))
    lo, hi = grid[max(0, i - 1)], grid[min(len(grid) - 1, i + 1)]
    phi = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(40):
        a1, a2 = hi - phi * (hi - lo), lo + phi * (hi - lo)
        e, _ = _oe_sse(y, u, np.array([a1, a2]))
        if e[0] < e[1]:
            hi = a2
        else:
            lo = a1
    a = 0.5 * (lo + hi)
    _, b = _oe_sse(y, u, np.array([a]))
    return float(a), float(b[0])


def _axis(
    name: str, coef: np.ndarray, ls: np.ndarray, se: np.ndarray, T: float, model: str
) -> Axis:
    if model == "kinematic":
        return Axis(name, float(coef[0]), 0.0, 0.0, float(coef[0]))
    a, b = float(coef[0]), float(coef[1])
    if a >= 1.0:
        raise IdentifyError(
            f"{name}: the fitted pole is {a:.4g} ≥ 1 (not a stable first-order lag): the log "
            "does not excite the plant enough, or the model does not fit"
        )
    tau = -T / math.log(a) if a > 0.0 else 0.0
    if tau < TAU_ZERO * T:
        tau = 0.0
    gain = b / (1.0 - a)
    c, sc = float(ls[2]), float(se[2])
    kept = bool(abs(c) > T_STAT * sc) if math.isfinite(sc) else False
    return Axis(name, gain, tau, a, b, cross=c, cross_se=sc, cross_kept=kept)


def identify(
    log: RunLog, robot: str | None = None, model: str = "dynamic", max_delay: int = MAX_DELAY
) -> Identification:
    """Identify one robot's plant from its log (delay, gains, time constants, cross terms),
    with the residuals and the pose drift of the identified plant (and of the nominal one)."""
    robot, s = series(log, robot)
    f = fit(s, model, max_delay)
    v = _axis("v", f["cv"], f["ls_v"], f["se_v"], s.T, model)
    w = _axis("w", f["cw"], f["ls_w"], f["se_w"], s.T, model)
    v.residual, w.residual = f["res_v"], f["res_w"]
    v.sim_residual, w.sim_residual = f["sim_v"], f["sim_w"]
    v.method = w.method = f["method"]
    notes: list[str] = []
    th3 = th5 = None
    if model == "dynamic":
        # a cross term only means something on an axis with a lag
        th3 = v.cross / v.b if v.cross_kept and v.b and v.tau > 0 else None
        th5 = -w.cross / w.b if w.cross_kept and w.b and w.tau > 0 else None
        for nm, ax, val in (("θ3", v, th3), ("θ5", w, th5)):
            if val is None and ax.tau > 0:
                notes.append(
                    f"{nm}: not identifiable from this log (estimate {ax.cross:.3g} ± "
                    f"{ax.cross_se:.2g}, t < {T_STAT:g}); written as 0"
                )
        for ax in (v, w):
            if ax.tau == 0.0:
                notes.append(f"τ_{ax.name} ≈ 0 (pole {ax.a:.2g}): no lag seen at T = {s.T:g} s")
    ident = Identification(
        robot=robot,
        model=model,
        T=s.T,
        delay_ticks=int(f["delay"]),
        v=v,
        w=w,
        samples=f["samples"],
        delays={int(k): float(x) for k, x in f["score"].items()},
        theta3=th3,
        theta5=th5,
        notes=notes,
    )
    ident.drift = drift(s, ident.plant())
    ident.drift_nominal = drift(s, PlantParams())
    return ident


def drift(s: Series, plant: PlantParams) -> dict[str, float]:
    """The pose drift [m] of ``plant`` (noise, slip and drop-outs off) driven by the logged
    commands from the first logged pose, against the logged poses: RMS, max, final."""
    quiet = _quiet(plant)
    first = int(np.argmax(np.isfinite(s.x)))
    st = plant_init(quiet, BasePose(float(s.x[first]), float(s.y[first]), float(s.theta[first])))
    n = len(s.u_v)
    px, py = np.full(n, math.nan), np.full(n, math.nan)
    for k in range(first, n):
        px[k], py[k] = st.pose.x, st.pose.y
        st = plant_step(quiet, st, float(s.u_v[k]), float(s.u_w[k]), s.T)
    d = np.hypot(px - s.x, py - s.y)
    d = d[np.isfinite(d)]
    return {
        "rms": float(np.sqrt(np.mean(d * d))) if len(d) else math.nan,
        "max": float(d.max()) if len(d) else math.nan,
        "final": float(d[-1]) if len(d) else math.nan,
    }


def _quiet(p: PlantParams) -> PlantParams:
    from dataclasses import replace

    return replace(p, noise_xy=0.0, noise_theta=0.0, dropout=0.0, slip=0.0, slip_std=0.0)


__all__ = [
    "Axis",
    "Identification",
    "IdentifyError",
    "Series",
    "drift",
    "fit",
    "identify",
    "series",
]
