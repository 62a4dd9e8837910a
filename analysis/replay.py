"""Replay and what-if from a log (pure: a :class:`~zentrack.analysis.log.RunLog` in, arrays and
plain tables out; the CLI is ``deploy/tools/replay_cmd.py``; docs/replay.md).

**Open loop** (:func:`open_loop`): the logged poses and references of one robot, tick by tick,
through a law — the logged controller's own (its parameters from the log's scenario, as the
controller process built them: :func:`~zentrack.control.spec.law_params`) or another one, or
the same one with changed parameters — and its commands diffed tick by tick against the logged
commands of that controller.  The replayed controller steps on exactly the ticks the logged one
answered (a Twist or ControllerState of that tick is in the log): drop-out ticks (no pose) and
ticks it did not answer (realtime staleness, a controller started late, a gap while it was
restarted) are not stepped, as the process did not step.  A controller *process* that started
after tick 0 (``start_at``, a hot-swapped one) or was restarted (its Twist ``seq`` starts at 0
again) begins with the law's initial state at its first answered tick — what a new process
does; a controller whose first logged answer has ``seq`` > 0 (the log does not hold its
start: a logger started late, a piece missing) is seeded from the logged ControllerState of
that tick (:func:`state_from_log`: the state fields the message carries, ``kx``/``ky`` and the
law's extras), else from the initial state (with a note).

**Closed loop** (:func:`closed_loop`): the robot re-simulated from the log's first pose with a
chosen plant (the scenario's, a plant table, an identified one) and law.  The report comparing
the logged, open-loop and closed-loop runs is :mod:`zentrack.analysis.replay_report`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from zentrack.analysis.align import align_seq, robot_started_in_log, tick_grid, to_result
from zentrack.analysis.log import Channel, RunLog
from zentrack.control.config import ConfigError, convert
from zentrack.control.laws import Controller, PoseIn, RefIn, get_law
from zentrack.control.plant import Plant, PlantParams
from zentrack.control.simulate import SimResult, simulate_robot
from zentrack.control.spec import ControllerSpec, RobotSpec, StartParams, law_params, with_plant

#: commands equal to this (absolute, m/s and rad/s) count as reproduced
TOL = 1e-9

_ROBOT_FIELDS = frozenset(f.name for f in fields(RobotSpec))
_CONTROLLER_FIELDS = frozenset(f.name for f in fields(ControllerSpec))


class ReplayError(ValueError):
    """A log that cannot be replayed as asked; the message says why."""


# ---------------------------------------------------------------------------------------------
# what the log says about a robot
# ---------------------------------------------------------------------------------------------


def pick_robot(log: RunLog, robot: str | None) -> str:
    """``robot`` if the log has its poses; without one, the log's only robot."""
    have = sorted(n for n, r in log.robots.items() if r.pose is not None and r.pose.msgs)
    if robot is None:
        if len(have) != 1:
            raise ReplayError(
                f"{log.path}: give --robot (robots with poses in the log: {have or 'none'})"
            )
        return have[0]
    if robot not in have:
        raise ReplayError(f"{log.path}: no robot {robot!r} in the log (robots with poses: {have})")
    return robot


def _robot_table(log: RunLog, robot: str) -> dict[str, Any] | None:
    for r in (log.scenario or {}).get("robots", []) or []:
        if isinstance(r, dict) and r.get("name") == robot:
            return r
    return None


def robot_spec(log: RunLog, robot: str) -> RobotSpec:
    """The robot's specification from the log's scenario table (the resolved scenario the
    launcher recorded; the fields of :class:`RobotSpec` only).  A log without a scenario (a
    bridge log of another tool, say) gives the defaults with the log's ``a``."""
    doc = _robot_table(log, robot)
    if doc is None:
        return RobotSpec(name=robot, a=log.a(robot))
    table = {k: v for k, v in doc.items() if k in _ROBOT_FIELDS}
    table["controllers"] = [
        {k: v for k, v in c.items() if k in _CONTROLLER_FIELDS}
        for c in doc.get("controllers", []) or []
        if isinstance(c, dict)
    ]
    try:
        return convert(table, RobotSpec, at=f"scenario robots.{robot}")
    except (ConfigError, ValueError) as e:
        raise ReplayError(f"{log.path}: the log's scenario does not load: {e}") from None


def logged_law(log: RunLog, robot: str, controller: str) -> str | None:
    """The law a logged controller ran: its ControllerState's ``law``, else the scenario's."""
    st = log.robots[robot].state.get(controller)
    if st is not None:
        for m in st.msgs[:1]:
            law = getattr(m, "law", None)
            if law:
                return str(law)
    for c in robot_spec(log, robot).controllers:
        if c.name == controller:
            return c.law
    return None


def pick_controller(log: RunLog, robot: str, controller: str | None, law: str | None) -> str:
    """The logged controller to diff against: ``controller``; else the only one; else the one
    running ``law``; else the one selected first."""
    r = log.robots[robot]
    names = sorted(set(r.cmd) | set(r.state))
    if not names:
        raise ReplayError(f"{log.path}: robot {robot!r} has no logged controller commands")
    if controller is not None:
        if controller not in r.cmd:
            raise ReplayError(
                f"{log.path}: robot {robot!r} has no commands of controller {controller!r} "
                f"(has {names})"
            )
        return controller
    if len(names) == 1:
        return names[0]
    if law is not None:
        same = [n for n in names if logged_law(log, robot, n) == law]
        if len(same) == 1:
            return same[0]
    sel = to_result(log, robot).selected
    if sel and sel[0] in names:
        return sel[0]
    raise ReplayError(f"{log.path}: robot {robot!r} has several controllers {names}: give one")


def controller_spec(
    log: RunLog, robot: str, controller: str, law: str, overrides: dict[str, Any] | None
) -> ControllerSpec:
    """The replayed controller: the logged entry's parameters when the law is the logged one
    (as the controller process does), then ``overrides``."""
    params: dict[str, Any] = {}
    for c in robot_spec(log, robot).controllers:
        if c.name == controller and c.law == law:
            params = dict(c.params)
    try:
        return ControllerSpec(name=controller, law=law, params={**params, **(overrides or {})})
    except ValueError as e:
        raise ReplayError(str(e)) from None


# ---------------------------------------------------------------------------------------------
# open loop
# ---------------------------------------------------------------------------------------------


@dataclass
class OpenLoop:
    """The replay of one controller over the logged poses and references."""

    robot: str
    controller: str
    law: str
    logged_law: str | None
    params: dict[str, Any]
    tol: float
    t: np.ndarray
    ticks: np.ndarray
    #: the logged commands of ``controller`` (NaN where it did not answer, or the log lost it)
    logged: dict[str, np.ndarray]
    #: the replayed law's outputs (NaN where it was not stepped): v, w, ex, ey, kx, ky
    replay: dict[str, np.ndarray]
    #: where the replayed controller started from its initial state / a logged state
    starts: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    dropouts: int = 0

    @property
    def dv(self) -> np.ndarray:
        return self.replay["v"] - self.logged["v"]

    @property
    def dw(self) -> np.ndarray:
        return self.replay["w"] - self.logged["w"]

    def compared(self) -> np.ndarray:
        return np.isfinite(self.dv) & np.isfinite(self.dw)

    def summary(self) -> dict[str, Any]:
        ok = self.compared()
        dv, dw = np.abs(self.dv[ok]), np.abs(self.dw[ok])
        bad = np.nonzero((np.abs(self.dv) > self.tol) | (np.abs(self.dw) > self.tol))[0]
        first = int(bad[0]) if len(bad) else None
        return {
            "robot": self.robot,
            "controller": self.controller,
            "law": self.law,
            "logged_law": self.logged_law,
            "params": self.params,
            "ticks": len(self.ticks),
            "stepped": int(np.count_nonzero(np.isfinite(self.replay["v"]))),
            "compared": int(np.count_nonzero(ok)),
            "dropouts": self.dropouts,
            "max_dv": float(dv.max()) if len(dv) else math.nan,
            "max_dw": float(dw.max()) if len(dw) else math.nan,
            "tol": self.tol,
            "differing": len(bad),
            "first_diff_tick": None if first is None else int(self.ticks[first]),
            "first_diff_t": None if first is None else float(self.t[first]),
            "reproduced": len(bad) == 0 and bool(ok.any()),
            "starts": self.starts,
            "notes": self.notes,
        }


def state_from_log(ctrl: Controller, msg: Any) -> Any:
    """The law's initial state with every field the logged ControllerState carries for that
    tick (``kx``, ``ky`` and the law's extras of the same name): the built-in laws log the
    state they stepped from (gains in use, the model errors and sensitivities before the
    update), so the replay continues exactly; counters (guards, projections) are logged after
    the step and do not act on the commands."""
    state = ctrl.law.init(ctrl.params)
    try:
        names = {f.name for f in fields(state)}
    except TypeError:  # not a dataclass: nothing to seed
        return state
    known: dict[str, Any] = {"kx": msg.kx, "ky": msg.ky, **(msg.extra or {})}
    changes: dict[str, Any] = {}
    for k in names & set(known):
        cur = getattr(state, k)
        if isinstance(cur, int) and not isinstance(cur, bool):
            continue  # counters: after the step, and without effect on the command
        changes[k] = float(known[k])
    return replace(state, **changes) if changes else state


def _segments(tw: Channel | None, st: Channel | None) -> list[tuple[int, int]]:
    """``(first pose_seq, its Twist seq)`` of each run of the controller process: a new one
    where its Twist seq does not grow (a restarted process counts from 0)."""
    ch = tw if tw is not None and tw.msgs else st
    if ch is None or not ch.msgs:
        return []
    seq = ch.col("seq", np.int64)
    ps = ch.col("pose_seq", np.int64)
    new = np.ones(len(seq), dtype=bool)
    new[1:] = seq[1:] <= seq[:-1]
    return [(int(ps[i]), int(seq[i])) for i in np.nonzero(new)[0]]


def open_loop(
    log: RunLog,
    robot: str | None = None,
    law: str | None = None,
    params: dict[str, Any] | None = None,
    controller: str | None = None,
    tol: float = TOL,
    seed: bool = True,
) -> OpenLoop:
    """Replay ``law`` (default: the logged controller's) over the logged poses and references
    of ``robot`` and diff its commands against the logged ``controller``'s.  ``seed``: a
    controller whose start the log misses continues from its logged state (same law only);
    False: from the law's initial state."""
    robot = pick_robot(log, robot)
    controller = pick_controller(log, robot, controller, law)
    was = logged_law(log, robot, controller)
    law, p = _replay_law(log, robot, controller, law or was, params)
    ctrl = Controller(get_law(law), p)
    r = log.robots[robot]
    assert r.pose is not None
    ticks, t, pi = tick_grid(log, r.pose, robot_started_in_log(r))
    n = len(ticks)
    notes: list[str] = []
    if len(np.unique(r.pose.col("seq", np.int64))) < len(r.pose.msgs):
        notes.append("poses with the same seq (a restarted robot?): the last one of each is used")
    ref_i = _by_tick(r.reference, ticks)
    tw, st = r.cmd.get(controller), r.state.get(controller)
    tw_i, st_i = _by_tick(tw, ticks), _by_tick(st, ticks)
    answered = (tw_i >= 0) | (st_i >= 0)
    logged = {k: _take(tw.col(k), tw_i) if tw else np.full(n, math.nan) for k in ("v", "w")}
    out = {k: np.full(n, math.nan) for k in ("v", "w", "ex", "ey", "kx", "ky")}
    starts = {ps: s for ps, s in _segments(tw, st)}
    starts_done: list[dict[str, Any]] = []
    pcols = [r.pose.col(k) for k in ("x", "y", "theta", "v", "w")]
    rcols = [r.reference.col(k) for k in RefIn._fields] if r.reference else []
    missing_ref = 0
    for i in range(n):
        k = int(ticks[i])
        if k in starts:
            seq0 = starts[k]
            logged_state = st.msgs[st_i[i]] if st is not None and st_i[i] >= 0 else None
            how = _start_controller(ctrl, k, seq0, seed, law, was, logged_state, notes)
            starts_done.append({"tick": k, "t": float(t[i]), "from": how, "twist_seq": seq0})
        if not answered[i]:
            continue
        if pi[i] < 0 or ref_i[i] < 0:
            missing_ref += 1
            continue
        j, q = pi[i], ref_i[i]
        pose = PoseIn(*(float(c[j]) for c in pcols))
        ref = RefIn(*(float(c[q]) for c in rcols))
        o = ctrl.step(pose, ref)
        for key in out:
            out[key][i] = getattr(o, key)
    if missing_ref:
        notes.append(
            f"{missing_ref} answered tick(s) without their pose or reference in the log: not stepped"
        )
    dropouts = int(np.count_nonzero(pi < 0))
    return OpenLoop(
        robot=robot,
        controller=controller,
        law=law,
        logged_law=was,
        params=plain(p),
        tol=tol,
        t=t,
        ticks=ticks,
        logged=logged,
        replay=out,
        starts=starts_done,
        notes=notes,
        dropouts=dropouts,
    )


def _replay_law(
    log: RunLog, robot: str, controller: str, law: str | None, params: dict[str, Any] | None
) -> tuple[str, Any]:
    """(law, its parameters) to replay ``controller`` of ``robot`` with; :class:`ReplayError`
    when the law is unknown or not in the log, or its parameters are bad."""
    if law is None:
        raise ReplayError(
            f"{log.path}: the law of {robot}/{controller} is not in the log: give --law"
        )
    try:
        get_law(law)
    except ValueError as e:
        raise ReplayError(str(e)) from None
    spec = robot_spec(log, robot)
    cspec = controller_spec(log, robot, controller, law, params)
    try:
        return law, law_params(spec, cspec, log.T())
    except (ConfigError, ValueError) as e:
        raise ReplayError(f"{law}: {e}") from None


def _start_controller(
    ctrl: Controller,
    k: int,
    seq0: int,
    seed: bool,
    law: str,
    was: str | None,
    logged_state: Any,
    notes: list[str],
) -> str:
    """Start ``ctrl`` at tick ``k`` (its first Twist ``seq0``): from ``logged_state`` when
    seeding applies, else from the law's initial state (with a note when the log misses the
    start).  Returns where it started from."""
    if seed and seq0 > 0 and law == was and logged_state is not None:
        ctrl.state = state_from_log(ctrl, logged_state)
        return "logged state"
    ctrl.reset()
    if seq0 > 0:
        why = (
            "seeding off"
            if not seed
            else f"law {law} is not the logged {was}"
            if law != was
            else "no logged state at that tick"
        )
        notes.append(
            f"tick {k}: the log does not hold the controller's start (Twist seq "
            f"{seq0}); started from the initial state ({why})"
        )
    return "initial state"


def _by_tick(ch: Channel | None, ticks: np.ndarray) -> np.ndarray:
    if ch is None or not ch.msgs or not ch.has("pose_seq"):
        return np.full(len(ticks), -1, dtype=np.int64)
    return align_seq(ticks, ch.col("pose_seq", np.int64))


def _take(values: np.ndarray, idx: np.ndarray) -> np.ndarray:
    out = np.full(len(idx), math.nan)
    ok = idx >= 0
    out[ok] = values[idx[ok]]
    return out


def plain(p: Any) -> dict[str, Any]:
    """A dataclass's fields as a dict (anything else: empty)."""
    try:
        return {f.name: getattr(p, f.name) for f in fields(p)}
    except TypeError:
        return {}


# ---------------------------------------------------------------------------------------------
# closed loop
# ---------------------------------------------------------------------------------------------


def load_plant_table(doc: dict[str, Any], where: str = "plant") -> PlantParams:
    """A plant table (a ``[robots.plant]`` / sweep ``[[plants]]`` table, or a file holding one
    under ``[plant]``) as :class:`PlantParams`; a sweep variant's ``label``/``name`` dropped."""
    if isinstance(doc.get("plant"), dict):
        doc = doc["plant"]
    table = {k: v for k, v in doc.items() if k not in ("label", "name")}
    try:
        return convert(table, PlantParams, at=where)
    except (ConfigError, ValueError) as e:
        raise ReplayError(str(e)) from None


def closed_loop(
    log: RunLog,
    robot: str | None = None,
    law: str | None = None,
    params: dict[str, Any] | None = None,
    controller: str | None = None,
    plant: Plant | None = None,
) -> SimResult:
    """The robot re-simulated in process from the log's first pose (at its tick, at rest) for
    the log's duration with ``plant`` (default: the scenario's plant table; any
    :class:`~zentrack.control.plant.Plant` — a physics backend's, built by the shell) under
    ``law`` alone (default: the logged controller's, its parameters from the scenario, then
    ``params``)."""
    robot = pick_robot(log, robot)
    controller = pick_controller(log, robot, controller, law)
    law = law or logged_law(log, robot, controller)
    if law is None:
        raise ReplayError(
            f"{log.path}: the law of {robot}/{controller} is not in the log: give --law"
        )
    r = log.robots[robot]
    assert r.pose is not None
    ticks, _, pi = tick_grid(log, r.pose, robot_started_in_log(r))
    if int(ticks[0]) != 0:
        raise ReplayError(
            f"{log.path}: robot {robot!r}'s log starts at tick {int(ticks[0])}, not 0: a closed "
            "loop re-simulates a run from its start"
        )
    spec = robot_spec(log, robot)
    if _robot_table(log, robot) is None:
        raise ReplayError(f"{log.path}: no scenario in the log: the trajectory is unknown")
    first = r.pose.msgs[int(pi[pi >= 0][0])]
    cspec = controller_spec(log, robot, controller, law, params)
    run = replace(
        spec,
        start=StartParams(x=first.x, y=first.y, theta=first.theta),  # type: ignore[attr-defined]
        controllers=(cspec,),
        selected=controller,
        # the chosen law alone: the log's fallback rules and shadow trials name controllers
        # this re-simulation does not run
        fallback=None,
        shadow=None,
    )
    if plant is not None:
        run = with_plant(run, plant)
    T = log.T()
    seed = (log.scenario or {}).get("seed", 0)
    return simulate_robot(run, T=T, duration=float(ticks[-1]) * T, seed=int(seed or 0))


def path_error(a: SimResult, b: SimResult) -> dict[str, float]:
    """Distance between two runs' base positions tick by tick (ticks both have): RMS, max,
    final [m]."""
    return distance(a.pose["x"], a.pose["y"], b.pose["x"], b.pose["y"])


def logged_truth(log: RunLog, robot: str) -> dict[str, np.ndarray] | None:
    """The robot's logged ground truth (the ``truth`` key of a physics robot whose pose is
    its wheel odometry) x, y, theta on its tick grid (:func:`tick_grid`, the grid of
    ``to_result``; NaN where missing); None for a log without it."""
    r = log.robots[robot]
    if r.truth is None or not r.truth.msgs or r.pose is None:
        return None
    ticks, _, _ = tick_grid(log, r.pose, robot_started_in_log(r))
    i = align_seq(ticks, r.truth.col("seq", np.int64))
    return {k: _take(r.truth.col(k), i) for k in ("x", "y", "theta")}


def distance(
    ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray
) -> dict[str, float]:
    """Distance between two paths tick by tick (the ticks both have): RMS, max, final [m]."""
    n = min(len(ax), len(bx))
    d = np.hypot(ax[:n] - bx[:n], ay[:n] - by[:n])
    d = d[np.isfinite(d)]
    if not len(d):
        return {"rms": math.nan, "max": math.nan, "final": math.nan}
    return {"rms": float(np.sqrt(np.mean(d * d))), "max": float(d.max()), "final": float(d[-1])}


__all__ = [
    "TOL",
    "OpenLoop",
    "ReplayError",
    "closed_loop",
    "distance",
    "load_plant_table",
    "logged_truth",
    "open_loop",
    "path_error",
    "pick_robot",
    "plain",
    "robot_spec",
    "state_from_log",
]
