"""Plant identification from a log (pure numpy; the CLI is ``deploy/tools/identify_cmd.py``;
docs/replay.md "Identification").

Input: one robot's Applied commands (what the robot executed — after selection, deadman and
limits; held over ticks without one, as the robot holds them) and its measured velocities
(Pose ``v``, ``w``: the odometry twist).  The model, per axis (v and ω), with one command delay
of D = d + δ ticks shared by both (d whole, 0 ≤ δ < 1)::

    y[k+1] = a·y[k] + b0·u[k−d] + b1·u[k−d−1] (+ c·z[k])      a = exp(−T/τ)

the exact discretisation of a first-order lag τ ẏ = −y + K u whose zero-order-hold input takes
effect δ·T into the tick (:func:`taps`: b0 = K(1 − α), b1 = K(α − a), α = a^(1−δ); derivation
in docs/replay.md) (``dynamic``; τ = θ1/θ4 for v and θ2/θ6 for ω, K = gain/θ4 and gain/θ6), or
``y[k+1] = K·u[k−d]`` (``kinematic``: τ = 0, whole ticks — without a lag the velocities do not
show a sub-tick delay).  The cross terms of the Martins model enter as ``z = ω²`` (v: c = θ3·b)
and ``z = u·ω`` (ω: c = −θ5·b), b = b0 + b1; they are kept when their t-statistic exceeds
:data:`T_STAT` (else reported as not identifiable from the log and written as 0).

Fit: for every whole d, linear least squares of the equation error (``numpy.linalg.lstsq``);
the d with the smallest normalised residual brackets the delay.  Then, for the dynamic model,
the poles, the shared delay D and the gains by **output error** — the parameters whose
*simulated* velocities (driven by the logged commands alone) best fit the measured ones: a grid
over (pole, delay) zoomed around the best, the gain and the initial value linear given them
(:func:`output_error`).  Hand-written because scipy is not installed here (nor a dependency)
and the problem is small once the linear parameters are eliminated; numpy does the work
vectorised.  :func:`misfit` then asks whether the simulated residual still follows the
commands (the model does not fit: a warning).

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
from zentrack.analysis.replay import ReplayError, distance, logged_truth, pick_robot
from zentrack.control.kinematics import BasePose
from zentrack.control.plant import MAX_SUBSTEPS, PlantParams, plant_init, plant_step

#: a cross term is kept when |estimate| / standard error exceeds this
T_STAT = 3.0
#: default largest command delay tried (ticks)
MAX_DELAY = 10
#: below this fraction of T a time constant is taken as 0 (the kinematic model): a lag of
#: τ < 0.1·T leaves less than e⁻¹⁰ of a step after one tick — not seen at the tick rate
TAU_ZERO = 0.1
#: a fitted delay within this of a whole number of ticks is taken as whole (no note)
DELAY_WHOLE = 0.05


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
    #: normalised least-squares residual of every whole-tick bracket: d ticks for the
    #: kinematic model, d to d + 1 ticks for the dynamic one
    delays: dict[int, float]
    #: the fitted delay (ticks; fractional for the dynamic model; ``delay_ticks`` is the
    #: nearest whole tick, what the plant simulates)
    delay: float = 0.0
    theta3: float | None = None
    theta5: float | None = None
    notes: list[str] = field(default_factory=list)
    #: what says the identification is not to be trusted (:func:`misfit`)
    warnings: list[str] = field(default_factory=list)
    #: the residual–command test of each axis (:func:`misfit`)
    misfit: dict[str, dict[str, float]] = field(default_factory=dict)
    drift: dict[str, float] = field(default_factory=dict)
    drift_nominal: dict[str, float] = field(default_factory=dict)
    #: the plant table's whole-tick fit when the fitted delay is sub-tick
    #: (:func:`whole_tick_fit`: delay_ticks, tau_v, tau_w, gain_v, gain_w, sim_v, sim_w)
    whole: dict[str, float] = field(default_factory=dict)
    #: the identified plant's drift against the logged ground truth (a physics robot whose
    #: pose is its wheel odometry: the ``truth`` key); {} for a log without it
    drift_truth: dict[str, float] = field(default_factory=dict)

    def plant(self) -> PlantParams:
        """The identified plant as a plant table's :class:`PlantParams` (noise, slip and
        drop-outs off: they are not identified)."""
        tv, tw = self.v.tau, self.w.tau
        gv, gw = self.v.gain, self.w.gain
        if self.whole:  # a sub-tick delay: the whole-tick refit
            tv, tw = self.whole["tau_v"], self.whole["tau_w"]
            gv, gw = self.whole["gain_v"], self.whole["gain_w"]
        if self.model == "kinematic" or max(tv, tw) < TAU_ZERO * self.T:
            return PlantParams(
                model="kinematic",
                gain_v=_gain(gv),
                gain_w=_gain(gw),
                delay_ticks=self.delay_ticks,
            )
        floor = TAU_ZERO * self.T
        tv, tw = max(tv, floor), max(tw, floor)
        # RK4 is stable for h/τ < 2.78: keep h ≤ τ/3
        substeps = min(MAX_SUBSTEPS, max(10, math.ceil(3.0 * self.T / min(tv, tw))))
        t4, t6 = 1.0 / gv, 1.0 / gw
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
            "delay": self.delay,
            "delay_s": self.delay * self.T,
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
            "drift_truth": self.drift_truth,
            "whole": self.whole,
            "plant": self.plant_table(),
            "notes": self.notes,
            "warnings": self.warnings,
            "misfit": self.misfit,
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
    #: the logged ground truth x, y on the same ticks (the ``truth`` key), if the log has it
    truth: dict[str, np.ndarray] | None = None
    #: the ticks' times [s] (the log's tick grid)
    t: np.ndarray | None = None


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
        logged_truth(log, robot),
        np.asarray(res.t, float),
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
    if d >= len(u):
        return np.zeros(len(u))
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
    measured ones): the dynamic model's two input taps u[k−d], u[k−d−1] (a delay of d to d+1
    ticks), then the cross term; the kinematic model's one tap."""
    uv, uw = _delayed(s.u_v, d)[:-1], _delayed(s.u_w, d)[:-1]
    if model == "kinematic":
        return uv[:, None], uw[:, None]
    uv1, uw1 = _delayed(s.u_v, d + 1)[:-1], _delayed(s.u_w, d + 1)[:-1]
    v0, w0 = yv[:-1], yw[:-1]
    return (
        np.column_stack((v0, uv, uv1, w0 * w0)),
        np.column_stack((w0, uw, uw1, v0 * w0)),
    )


def taps(a: float, gain: float, delay: float) -> tuple[int, float, float]:
    """``(d, b0, b1)`` of y[k+1] = a·y[k] + b0·u[k−d] + b1·u[k−d−1]: the exact discretisation
    of τ ẏ = −y + K u (a = exp(−T/τ)) under a zero-order-hold input applied ``delay`` ticks
    late, d = ⌊delay⌋ and δ = delay − d:  b0 = K(1 − α), b1 = K(α − a), α = a^(1−δ) =
    exp(−(1−δ)T/τ)  (docs/replay.md "Identification")."""
    d = math.floor(delay + 1e-12)
    delta = min(max(delay - d, 0.0), 1.0)
    alpha = a ** (1.0 - delta) if a > 0.0 else float(delta >= 1.0)
    return d, gain * (1.0 - alpha), gain * (alpha - a)


def _simulate(
    s: Series, d: int, coef: list[tuple[float, float, float, float]]
) -> tuple[np.ndarray, np.ndarray]:
    """The velocities the fitted model gives under the logged commands (noise-free):
    ``coef`` per axis (a, b0, b1, c) of y[k+1] = a·y[k] + b0·u[k−d] + b1·u[k−d−1] + c·z[k]."""
    n = len(s.u_v)
    (av, bv0, bv1, cv), (aw, bw0, bw1, cw) = coef
    uv0, uw0 = _delayed(s.u_v, d), _delayed(s.u_w, d)
    uv1, uw1 = _delayed(s.u_v, d + 1), _delayed(s.u_w, d + 1)
    v, w = np.zeros(n), np.zeros(n)
    first = int(np.argmax(np.isfinite(s.y_v) & np.isfinite(s.y_w)))
    v[: first + 1], w[: first + 1] = np.nan_to_num(s.y_v[first]), np.nan_to_num(s.y_w[first])
    for k in range(first, n - 1):
        v[k + 1] = av * v[k] + bv0 * uv0[k] + bv1 * uv1[k] + cv * w[k] * w[k]
        w[k + 1] = aw * w[k] + bw0 * uw0[k] + bw1 * uw1[k] + cw * v[k] * w[k]
        if not (abs(v[k + 1]) < 1e6 and abs(w[k + 1]) < 1e6):
            v[k + 1 :], w[k + 1 :] = np.nan, np.nan
            break
    return v, w


def _rms(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a * a))) if len(a) else math.nan


def check_max_delay(max_delay: int) -> None:
    if max_delay < 0:
        raise IdentifyError(f"--max-delay: must be ≥ 0 ticks, got {max_delay}")


def fit(s: Series, model: str = "dynamic", max_delay: int = MAX_DELAY) -> dict[str, Any]:
    """The fit of both axes: delay, coefficients, residuals (see the module docstring)."""
    if model not in ("dynamic", "kinematic"):
        raise IdentifyError(f"--model: expected kinematic or dynamic, got {model!r}")
    check_max_delay(max_delay)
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
    delay = float(d)
    if model == "kinematic":
        gv, gw = float(fv.coef[0]), float(fw.coef[0])
        coef = [(0.0, gv, 0.0, 0.0), (0.0, gw, 0.0, 0.0)]
        poles, gains, crosses = (0.0, 0.0), (gv, gw), (0.0, 0.0)
        method = "least squares"
    else:
        # output error over the pole of each axis and the delay shared by both (a continuous
        # number of ticks around the least-squares bracket [d, d+1]): unbiased under noise
        # on the measured velocities, where the equation error's regressor y[k] is noisy
        lo, hi = max(0.0, d - 1.0), min(float(max_delay), d + 2.0)
        (av, aw), delay, (gv, gw) = output_error(
            (s.y_v, s.y_w), (s.u_v, s.u_w), (var_v, var_w), lo, hi
        )
        if max(av, aw) < math.exp(-1.0 / TAU_ZERO):
            # no lag seen: the velocity at a tick is the command held since d + δ ticks for
            # any δ < 1 (only a lag shows the sub-tick part): the whole ticks
            delay = float(math.floor(delay + 1e-9))
        poles, gains = (av, aw), (gv, gw)
        cv, cw = (
            float(f.coef[3]) if abs(f.coef[3]) > T_STAT * f.se[3] else 0.0  # not identifiable:
            for f in (fv, fw)  # left out of the simulated model
        )
        crosses = (cv, cw)
        coef = []
        for a, g, c in zip(poles, gains, crosses, strict=True):
            _, b0, b1 = taps(a, g, delay)
            coef.append((a, b0, b1, c))
        method = "output error"
    whole: list[dict[str, float]] = []
    if model == "dynamic" and abs(delay - math.floor(delay + 0.5)) > DELAY_WHOLE:
        whole = whole_tick_fits(s, delay, crosses, (var_v, var_w), max_delay)
    dsim = math.floor(delay + 1e-12)
    sim = _simulate(s, dsim, coef)
    err_v, err_w = sim[0] - s.y_v, sim[1] - s.y_w
    return {
        "delay": delay,
        "whole": d,
        "score": score,
        "poles": poles,
        "gains": gains,
        "cross": crosses,
        "se_v": fv.se,
        "se_w": fw.se,
        "ls_v": fv.coef,
        "ls_w": fw.coef,
        "res_v": math.sqrt(fv.sse / max(1, fv.rows.sum())),
        "res_w": math.sqrt(fw.sse / max(1, fw.rows.sum())),
        "sim_v": _rms(err_v),
        "sim_w": _rms(err_w),
        "misfit_v": misfit(err_v, s.u_v, s.y_v),
        "misfit_w": misfit(err_w, s.u_w, s.y_w),
        "samples": int(min(fv.rows.sum(), fw.rows.sum())),
        "method": method,
        "whole_fits": whole,
    }


def whole_tick_fits(
    s: Series,
    delay: float,
    crosses: tuple[float, float],
    scales: tuple[float, float],
    max_delay: int,
) -> list[dict[str, float]]:
    """The plant simulates whole ticks of delay: for a fitted sub-tick ``delay``, the output
    error refitted (poles and gains) with the delay held at ⌊delay⌋ and at ⌈delay⌉ (a lag
    absorbs part of a sub-tick delay): each candidate that gives stable lags with positive
    gains, with its simulated residuals and their variance-weighted sum (``score``, the fit's
    own criterion); :func:`identify` keeps the lowest."""
    out = []
    for c in sorted({math.floor(delay), math.ceil(delay)}):
        if not 0 <= c <= max_delay:
            continue
        poles, _, gains = output_error(
            (s.y_v, s.y_w), (s.u_v, s.u_w), scales, float(c), float(c)
        )
        if not all(0.0 <= a < 1.0 for a in poles) or not all(g > 0.0 for g in gains):
            continue
        coef = [(a, *taps(a, g, c)[1:], x) for a, g, x in zip(poles, gains, crosses, strict=True)]
        sv, sw = _simulate(s, c, coef)
        rv, rw = _rms(sv - s.y_v), _rms(sw - s.y_w)
        out.append(
            {
                "delay_ticks": c,
                "tau_v": _tau(poles[0], s.T),
                "tau_w": _tau(poles[1], s.T),
                "gain_v": gains[0],
                "gain_w": gains[1],
                "sim_v": rv,
                "sim_w": rw,
                "score": rv * rv / scales[0] + rw * rw / scales[1],
            }
        )
    return out


def _responses(u: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """g[k+1] = a·g[k] + u[k], g[0] = 0, for every pole a (columns)."""
    n = len(u)
    g = np.zeros((n, len(poles)))
    for k in range(n - 1):
        g[k + 1] = poles * g[k] + u[k]
    return g


def _shift(g: np.ndarray, j: int) -> np.ndarray:
    if j == 0:
        return g
    out = np.zeros_like(g)
    out[j:] = g[:-j]
    return out


def _oe_sse(
    y: np.ndarray, u: np.ndarray, poles: np.ndarray, delays: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For each pole a (rows) and delay D (columns, ticks): the least-squares gain K (and
    initial value y0) of y[k] ≈ aᵏ·y0 + K·r[k], r the response of the lag (pole a, unit
    gain) to u applied D ticks late — r = (1−α)·g[k−d] + (α−a)·g[k−d−1] (:func:`taps`),
    g[k+1] = a·g[k] + u[k] — and its sum of squared errors (vectorised over both)."""
    n = len(y)
    g = _responses(u, poles)
    decay = poles[None, :] ** np.arange(n, dtype=float)[:, None]
    ok = np.isfinite(y)
    yo, do = y[ok], decay[ok]
    s_dd, r_d, s_yy = np.einsum("ij,ij->j", do, do), do.T @ yo, float(yo @ yo)
    whole = np.floor(delays + 1e-12).astype(int)
    frac = np.clip(delays - whole, 0.0, 1.0)
    sse = np.full((len(poles), len(delays)), math.inf)
    gain = np.zeros_like(sse)
    for j in np.unique(whole):
        cols = np.flatnonzero(whole == j)
        g0, g1 = _shift(g, int(j))[ok], _shift(g, int(j) + 1)[ok]
        s00, s01, s11 = (np.einsum("ij,ij->j", p, q) for p, q in ((g0, g0), (g0, g1), (g1, g1)))
        s0d, s1d = np.einsum("ij,ij->j", g0, do), np.einsum("ij,ij->j", g1, do)
        s0y, s1y = g0.T @ yo, g1.T @ yo
        a = poles[:, None]
        alpha = a ** (1.0 - frac[cols][None, :])
        w0, w1 = 1.0 - alpha, alpha - a
        c = (slice(None), None)
        s_rr = w0 * w0 * s00[c] + 2.0 * w0 * w1 * s01[c] + w1 * w1 * s11[c]
        s_rd = w0 * s0d[c] + w1 * s1d[c]
        s_ry = w0 * s0y[c] + w1 * s1y[c]
        sdd, rd = s_dd[c], r_d[c]
        det = sdd * s_rr - s_rd * s_rd
        with np.errstate(divide="ignore", invalid="ignore"):
            y0 = np.where(det > 0, (s_rr * rd - s_rd * s_ry) / det, 0.0)
            k = np.where(det > 0, (sdd * s_ry - s_rd * rd) / det, s_ry / np.maximum(s_rr, 1e-300))
        e = s_yy - 2 * y0 * rd - 2 * k * s_ry + y0 * y0 * sdd + 2 * y0 * k * s_rd + k * k * s_rr
        sse[:, cols], gain[:, cols] = np.maximum(e, 0.0), k
    return sse, gain


#: the output-error search: points per grid, and zoom steps
OE_POLES = 111
OE_DELAY_STEP = 0.05
OE_ZOOMS = 7


def output_error(
    ys: tuple[np.ndarray, ...],
    us: tuple[np.ndarray, ...],
    scales: tuple[float, ...],
    lo: float,
    hi: float,
) -> tuple[tuple[float, ...], float, tuple[float, ...]]:
    """The poles a (one per axis), the delay D ∈ [lo, hi] ticks (shared by the axes) and the
    static gains K of y[k] ≈ aᵏ·y0 + K·r[k] (:func:`_oe_sse`) minimising the *simulated*
    outputs' squared errors, each axis's divided by ``scales`` (its variance): a grid over
    (pole, delay) — poles in [0, 1), delays every :data:`OE_DELAY_STEP` ticks — zoomed tenfold
    around the best :data:`OE_ZOOMS` times; K and y0 are linear given (a, D) (closed form)."""
    nd = max(2, round((hi - lo) / OE_DELAY_STEP) + 1)
    delays = np.linspace(lo, hi, nd)
    grids = [np.linspace(0.0, 0.999, OE_POLES) for _ in ys]
    dstep, psteps = (hi - lo) / max(1, nd - 1), [0.999 / (OE_POLES - 1)] * len(ys)
    best_p = [0.0] * len(ys)
    best_d = lo
    for _ in range(OE_ZOOMS + 1):
        sses = [
            _oe_sse(y, u, p, delays)[0] / max(sc, 1e-300)
            for y, u, p, sc in zip(ys, us, grids, scales, strict=True)
        ]
        total = sum(e.min(axis=0) for e in sses)
        q = int(np.argmin(total))
        best_d = float(delays[q])
        best_p = [float(p[int(np.argmin(e[:, q]))]) for p, e in zip(grids, sses, strict=True)]
        delays = np.clip(np.linspace(best_d - dstep, best_d + dstep, 21), lo, hi)
        dstep /= 10.0
        grids = [
            np.clip(np.linspace(a - st, a + st, 21), 0.0, 0.9999)
            for a, st in zip(best_p, psteps, strict=True)
        ]
        psteps = [st / 10.0 for st in psteps]
    gains = tuple(
        float(_oe_sse(y, u, np.array([a]), np.array([best_d]))[1][0, 0])
        for y, u, a in zip(ys, us, best_p, strict=True)
    )
    return tuple(best_p), best_d, gains


#: the residual–command correlation test: lags of the command (ticks), the χ² quantile's
#: standard-normal point (one-sided 0.1 %: z = 3.09), and the least share of the output's
#: RMS the command-explained part of the residual must reach to be reported
MISFIT_LAGS = 10
MISFIT_Z = 3.09
MISFIT_SHARE = 0.01


def misfit(e: np.ndarray, u: np.ndarray, y: np.ndarray) -> dict[str, float]:
    """Whether the simulated residual ``e`` still depends on the commands ``u`` (Ljung,
    *System Identification*, 2nd ed., 1999, §16.6: under a fitting model the residual of an
    output-error fit is independent of past inputs): the least-squares fit of e[k] on
    u[k−1 … k−M] (M = :data:`MISFIT_LAGS`, with a constant); ζ = N·R² is χ²(M) when they are
    independent.  Returns ζ, its 0.1 % critical value (Wilson–Hilferty), the RMS of the part of
    e the commands explain, and that as a share of the output's RMS."""
    X = np.column_stack([np.ones(len(u))] + [_delayed(u, j) for j in range(1, MISFIT_LAGS + 1)])
    ok = np.isfinite(e)
    eo, Xo = e[ok], X[ok]
    N = len(eo)
    out = {"zeta": math.nan, "critical": math.nan, "explained": math.nan, "share": math.nan}
    if N <= 2 * MISFIT_LAGS:
        return out
    eo = eo - eo.mean()
    coef, *_ = np.linalg.lstsq(Xo, eo, rcond=None)
    fit_part = Xo @ coef
    s0 = float(eo @ eo)
    s1 = float(np.sum((eo - fit_part) ** 2))
    M = MISFIT_LAGS
    h = 2.0 / (9.0 * M)
    out["critical"] = M * (1.0 - h + MISFIT_Z * math.sqrt(h)) ** 3
    out["zeta"] = N * (s0 - s1) / s0 if s0 > 0 else 0.0
    out["explained"] = math.sqrt(max(s0 - s1, 0.0) / N)
    out["share"] = out["explained"] / (_rms(y) or 1.0)
    return out


def misfits(f: dict[str, Any]) -> list[str]:
    """The axes whose residual says the model does not fit (:func:`misfit`)."""
    return [
        ax
        for ax in ("v", "w")
        if f[f"misfit_{ax}"]["zeta"] > f[f"misfit_{ax}"]["critical"]
        and f[f"misfit_{ax}"]["share"] > MISFIT_SHARE
    ]


def _axis(
    name: str,
    a: float,
    gain: float,
    ls: np.ndarray,
    se: np.ndarray,
    cross: float,
    T: float,
    model: str,
) -> Axis:
    if not gain > 0.0:
        raise IdentifyError(
            f"{name}: the fitted static gain is {gain:.4g} ≤ 0 (the measured velocity does not "
            "follow the commands: a robot that tipped over, wheels that spin, a sign flip in "
            "the odometry)"
        )
    if model == "kinematic":
        return Axis(name, gain, 0.0, 0.0, gain)
    if a >= 1.0:
        raise IdentifyError(
            f"{name}: the fitted pole is {a:.4g} ≥ 1 (not a stable first-order lag): the log "
            "does not excite the plant enough, or the model does not fit"
        )
    tau = -T / math.log(a) if a > 0.0 else 0.0
    if tau < TAU_ZERO * T:
        tau = 0.0
    b = gain * (1.0 - a)
    c, sc = float(ls[3]), float(se[3])
    kept = bool(abs(c) > T_STAT * sc) if math.isfinite(sc) else False
    return Axis(name, gain, tau, a, b, cross=c, cross_se=sc, cross_kept=kept)


def _tau(a: float, T: float) -> float:
    tau = -T / math.log(a) if a > 0.0 else 0.0
    return tau if tau >= TAU_ZERO * T else 0.0


def identify(
    log: RunLog, robot: str | None = None, model: str = "dynamic", max_delay: int = MAX_DELAY
) -> Identification:
    """Identify one robot's plant from its log (delay, gains, time constants, cross terms),
    with the residuals and the pose drift of the identified plant (and of the nominal one)."""
    robot, s = series(log, robot)
    f = fit(s, model, max_delay)
    (av, aw), (gv, gw), (cv, cw) = f["poles"], f["gains"], f["cross"]
    v = _axis("v", av, gv, f["ls_v"], f["se_v"], cv, s.T, model)
    w = _axis("w", aw, gw, f["ls_w"], f["se_w"], cw, s.T, model)
    v.residual, w.residual = f["res_v"], f["res_w"]
    v.sim_residual, w.sim_residual = f["sim_v"], f["sim_w"]
    v.method = w.method = f["method"]
    notes: list[str] = []
    th3, th5 = _cross_terms(v, w, s.T, notes) if model == "dynamic" else (None, None)
    delay = float(f["delay"])
    whole = math.floor(delay + 0.5)
    if abs(delay - whole) > DELAY_WHOLE and not any(
        math.isfinite(c["score"]) for c in f["whole_fits"]
    ):
        notes.append(
            f"delay {delay:.3g} ticks ({delay * s.T * 1e3:.0f} ms): the plant simulates whole "
            f"ticks, the table says delay_ticks = {whole}"
        )
    warnings = _misfit_warnings(f)
    ident = Identification(
        robot=robot,
        model=model,
        T=s.T,
        delay_ticks=whole,
        v=v,
        w=w,
        samples=f["samples"],
        delays={int(k): float(x) for k, x in f["score"].items()},
        delay=delay,
        theta3=th3,
        theta5=th5,
        notes=notes,
        warnings=warnings,
        misfit={"v": f["misfit_v"], "w": f["misfit_w"]},
    )
    fits = [c for c in f["whole_fits"] if math.isfinite(c["score"])]
    if fits:
        c = min(fits, key=lambda x: x["score"])
        ident.whole, ident.delay_ticks = c, int(c["delay_ticks"])
        others = ", ".join(
            f"{int(o['delay_ticks'])} simulates v {o['sim_v']:.2g}, ω {o['sim_w']:.2g}"
            for o in fits
            if o is not c
        )
        ident.notes.append(
            f"delay {delay:.3g} ticks ({delay * s.T * 1e3:.0f} ms): the plant simulates whole "
            f"ticks; the table is refitted with delay_ticks = {ident.delay_ticks}: τ v "
            f"{c['tau_v']:.3g} s, ω {c['tau_w']:.3g} s, gain v {c['gain_v']:.4g}, ω "
            f"{c['gain_w']:.4g} (simulated residual v {c['sim_v']:.2g}, ω {c['sim_w']:.2g}"
            + (f"; delay_ticks {others}" if others else "")
            + ")"
        )
    ident.drift = drift(s, ident.plant())
    ident.drift_nominal = drift(s, PlantParams())
    if s.truth is not None:
        ident.drift_truth = drift(s, ident.plant(), s.truth)
        ident.notes.append(
            "fitted on the measured pose the controller saw (Pose v, ω: the wheel odometry); "
            "the log's ground truth (truth key) is used only for drift_truth"
        )
    return ident


def _cross_terms(
    v: Axis, w: Axis, T: float, notes: list[str]
) -> tuple[float | None, float | None]:
    """(θ3, θ5) of the dynamic model from the axes' cross terms, None where not identifiable
    (a note says why); a cross term only means something on an axis with a lag."""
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
            notes.append(f"τ_{ax.name} ≈ 0 (pole {ax.a:.2g}): no lag seen at T = {T:g} s")
    return th3, th5


def _misfit_warnings(f: dict[str, Any]) -> list[str]:
    """One warning per axis the identified model does not fit (see :func:`misfits`)."""
    warnings = []
    for name in misfits(f):
        m = f[f"misfit_{name}"]
        warnings.append(
            f"the model does not fit {name}: {100 * m['share']:.2g} % of its RMS in the simulated "
            f"residual follows the commands (ζ = {m['zeta']:.3g} > {m['critical']:.3g}, "
            f"the 0.1 % point of χ²({MISFIT_LAGS})) — not a first-order lag with one delay, "
            "or a larger delay than --max-delay"
        )
    return warnings


def drift(
    s: Series, plant: PlantParams, against: dict[str, np.ndarray] | None = None
) -> dict[str, float]:
    """The pose drift [m] of ``plant`` (noise, slip and drop-outs off) driven by the logged
    commands from the first logged pose, against the logged poses (or ``against``: the
    ground truth's x, y): RMS, max, final."""
    quiet = _quiet(plant)
    first = int(np.argmax(np.isfinite(s.x)))
    st = plant_init(quiet, BasePose(float(s.x[first]), float(s.y[first]), float(s.theta[first])))
    n = len(s.u_v)
    px, py = np.full(n, math.nan), np.full(n, math.nan)
    for k in range(first, n):
        px[k], py[k] = st.pose.x, st.pose.y
        st = plant_step(quiet, st, float(s.u_v[k]), float(s.u_w[k]), s.T)
    ref = against if against is not None else {"x": s.x, "y": s.y}
    return distance(px, py, ref["x"], ref["y"])


def response(s: Series, plant: PlantParams) -> dict[str, np.ndarray]:
    """The velocities ``plant`` (noise, slip and drop-outs off) measures under the logged
    commands from the first logged pose, tick by tick beside the log's (:func:`drift`'s
    run): ``t``, the commands ``u_v``, ``u_w``, the measured ``y_v``, ``y_w`` and the model's
    ``m_v``, ``m_w`` (NaN before the first pose) — the identify figure's numbers."""
    quiet = _quiet(plant)
    first = int(np.argmax(np.isfinite(s.x)))
    st = plant_init(quiet, BasePose(float(s.x[first]), float(s.y[first]), float(s.theta[first])))
    n = len(s.u_v)
    mv, mw = np.full(n, math.nan), np.full(n, math.nan)
    for k in range(first, n):
        mv[k], mw[k] = st.v, st.w
        st = plant_step(quiet, st, float(s.u_v[k]), float(s.u_w[k]), s.T)
    return {
        "t": s.t if s.t is not None else s.T * np.arange(n),
        "u_v": s.u_v,
        "u_w": s.u_w,
        "y_v": s.y_v,
        "y_w": s.y_w,
        "m_v": mv,
        "m_w": mw,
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
    "response",
    "series",
]
