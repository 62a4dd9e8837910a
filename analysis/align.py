"""A log's messages aligned on one robot's ticks (pure numpy): :func:`to_result` turns a
:class:`~zentrack.analysis.log.RunLog` into the same :class:`~zentrack.control.simulate.SimResult`
arrays as an in-process run — Pose seq k ↔ Reference ``pose_seq`` k ↔ Twist/ControllerState
``pose_seq`` k ↔ Applied ``pose_seq`` k (by stamp where ``pose_seq`` is absent) — so that one
metrics function serves both; the robot's Events, its late answers.
"""

from __future__ import annotations

import math
from itertools import repeat
from operator import is_, methodcaller
from typing import Any

import numpy as np

from zentrack.analysis.log import Channel, RobotLog, RunLog
from zentrack.control.limits import SAT_FLAGS
from zentrack.control.simulate import SimResult

# ---------------------------------------------------------------------------------------------
# alignment
# ---------------------------------------------------------------------------------------------


def align_seq(ticks: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """For each tick, the index of the (last) message whose key equals it, or -1."""
    if len(keys) == 0:
        return np.full(len(ticks), -1, dtype=np.int64)
    order = np.argsort(keys, kind="stable")
    sk = keys[order]
    pos = np.searchsorted(sk, ticks, side="right") - 1
    pc = np.clip(pos, 0, None)
    ok = (pos >= 0) & (sk[pc] == ticks)
    return np.where(ok, order[pc], -1)


def align_stamp(t: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    """For each time, the index of the latest message stamped at or before it, or -1."""
    if len(stamps) == 0:
        return np.full(len(t), -1, dtype=np.int64)
    order = np.argsort(stamps, kind="stable")
    pos = np.searchsorted(stamps[order], t + 1e-9, side="right") - 1
    return np.where(pos >= 0, order[np.clip(pos, 0, None)], -1)


def _index(ch: Channel | None, ticks: np.ndarray, t: np.ndarray) -> np.ndarray:
    if ch is None or not ch.msgs:
        return np.full(len(ticks), -1, dtype=np.int64)
    if ch.has("pose_seq"):
        return align_seq(ticks, ch.col("pose_seq", np.int64))
    return align_stamp(t, ch.col("stamp"))


def _take(values: np.ndarray, idx: np.ndarray, fill: Any = math.nan) -> np.ndarray:
    out = np.full(len(idx), fill, dtype=values.dtype if values.dtype != np.int64 else float)
    ok = idx >= 0
    out[ok] = values[idx[ok]]
    return out


def tick_grid(
    log: RunLog, pose: Channel, from_start: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ticks, t, index of the Pose at each tick or -1)``.

    When the robot numbers its poses by tick (seq k stamped k·T, as the zentrack sim does),
    the grid is every tick up to the last one, so ticks without a pose (drop-outs, missed
    deadlines) are there too — exactly the in-process run's ticks.  It starts at tick 0 when
    ``from_start`` (the log holds the robot's ``start`` Event), else at the first pose.
    Otherwise the grid is the poses received."""
    seqs = pose.col("seq", np.int64)
    stamps = pose.col("stamp")
    order = np.argsort(seqs, kind="stable")
    s = seqs[order]
    keep = np.ones(len(s), dtype=bool)  # a pose seen twice (a restarted robot): keep the last
    keep[:-1] = s[1:] != s[:-1]
    order, s = order[keep], s[keep]
    T = log.T()
    by_tick = len(s) > 0 and s[0] >= 0 and bool(np.allclose(stamps[order], s * T, atol=1e-6))
    if not by_tick or s[-1] - s[0] > 10 * len(s) + 1000:
        return s, stamps[order], order
    k0 = 0 if from_start else int(s[0])
    grid = np.arange(k0, int(s[-1]) + 1, dtype=np.int64)
    idx = np.full(len(grid), -1, dtype=np.int64)
    idx[s - k0] = order
    t = grid * T
    t[s - k0] = stamps[order]
    return grid, t, idx


def robot_started_in_log(r: RobotLog) -> bool:
    """True when the log holds the robot's ``start`` Event (the sim/bridge puts it before
    tick 0), i.e. the log covers the run from its first tick."""
    if r.event is None:
        return False
    return any(
        m.kind == "start" and m.source.split("/", 1)[0] in ("sim", "bridge")  # type: ignore[attr-defined]
        for m in r.event.msgs
    )


def _ffill(values: np.ndarray, have: np.ndarray, initial: float) -> np.ndarray:
    """Hold the last value over the ticks without one (``initial`` before the first)."""
    pos = np.where(have, np.arange(len(have)), -1)
    np.maximum.accumulate(pos, out=pos)
    out = np.where(pos >= 0, values[np.clip(pos, 0, None)], initial)
    return out.astype(float)


def to_result(log: RunLog, robot: str) -> SimResult:
    """One robot's messages as :class:`SimResult` arrays on its ticks.

    Ticks without a Pose have NaN pose, reference and controller arrays; the applied command
    is held over ticks without an Applied message (zero before the first one: the robot
    starts at rest), as the robot does — the in-process run records the same."""
    r = log.robots[robot]
    if r.pose is None or not r.pose.msgs:
        raise ValueError(f"{log.path}: robot {robot!r} has no Pose messages")
    a = log.a(robot)
    ticks, t, pi = tick_grid(log, r.pose, robot_started_in_log(r))
    n = len(ticks)
    pose = {k: _take(r.pose.col(k), pi) for k in ("x", "y", "theta", "v", "w")}
    h = {
        "x": pose["x"] + a * np.cos(pose["theta"]),
        "y": pose["y"] + a * np.sin(pose["theta"]),
    }
    has_pose = pi >= 0
    ri = np.where(has_pose, _index(r.reference, ticks, t), -1)
    ref: dict[str, np.ndarray] = {}
    for k in ("t", "x", "y", "vx", "vy", "theta", "v", "w"):
        col = r.reference.col(k) if r.reference else np.empty(0)
        ref[k] = _take(col, ri)
    shape = ""
    if r.reference and r.reference.msgs:
        shape = r.reference.msgs[0].shape  # type: ignore[attr-defined]

    names = sorted(set(r.cmd) | set(r.state))
    cmd: dict[str, dict[str, np.ndarray]] = {}
    extra: dict[str, dict[str, np.ndarray]] = {}
    nan = np.full(n, math.nan)
    for c in names:
        tw, st = r.cmd.get(c), r.state.get(c)
        ci = np.where(has_pose, _index(tw, ticks, t), -1)
        si = np.where(has_pose, _index(st, ticks, t), -1)
        row = {
            "v": _take(tw.col("v"), ci) if tw else nan.copy(),
            "w": _take(tw.col("w"), ci) if tw else nan.copy(),
        }
        for k in ("ex", "ey", "kx", "ky"):
            row[k] = _take(st.col(k), si) if st else nan.copy()
        cmd[c] = row
        extra[c] = {}
        if st:
            extras = st.values("extra")
            for ek in sorted(set().union(*extras)):
                vals = np.fromiter(
                    map(methodcaller("get", ek, math.nan), extras), dtype=float, count=len(extras)
                )
                extra[c][ek] = _take(vals, si)

    ap = r.applied
    ai = _index(ap, ticks, t) if ap else np.full(n, -1, dtype=np.int64)
    have = ai >= 0
    applied: dict[str, np.ndarray] = {}
    for k in ("v", "w"):
        applied[k] = _ffill(_take(ap.col(k), ai), have, 0.0) if ap else np.zeros(n)
    for flag in SAT_FLAGS:
        applied[flag] = (
            _take(ap.col(flag, bool, False), ai, False) if ap else np.zeros(n, dtype=bool)
        )
    source, selected, current = _sources(ap, ai, has_pose, names[0] if names else "")
    res = SimResult(
        robot=robot,
        t=t,
        pose=pose,
        h=h,
        ref=ref,
        cmd=cmd,
        extra=extra,
        applied=applied,
        source=source,
        selected=selected or [current],
        trajectory=shape,
        supervisor=None,  # type: ignore[arg-type]
        final_states={},
        accel=log.accel(robot),
    )
    res.late = late_answers(r, ticks, ai, selected)  # type: ignore[attr-defined]
    return res


def _sources(
    ap: Channel | None, ai: np.ndarray, has_pose: np.ndarray, fallback: str
) -> tuple[list[str], list[str], str]:
    """Per tick: the Applied's source (``controller``; "dropout" without a pose, "missing"
    without an Applied) and the selected controller (the Applied's ``selected``, else its
    source; held over ticks without one; before the first one, the first one known, else
    ``fallback``), and the selection at the last tick."""
    n = len(ai)
    have = ai >= 0
    if ap is None or not have.any():
        gone = np.where(has_pose, "missing", "dropout").tolist()
        return gone, [fallback] * n, fallback
    src = ap.col("controller", object)
    sel = ap.col("selected", object, None)
    cur = np.where(np.fromiter(map(is_, sel, repeat(None)), bool, len(sel)), src, sel)
    first = str(cur[ai[np.argmax(have)]])
    initial = first or fallback
    at = np.clip(ai, 0, None)
    source = np.where(have, src[at], np.where(has_pose, "missing", "dropout"))
    pos = np.where(have, np.arange(n), -1)
    np.maximum.accumulate(pos, out=pos)
    chosen = np.where(pos >= 0, cur[at[np.clip(pos, 0, None)]], initial)
    selected: list[str] = chosen.tolist()
    return source.tolist(), selected, selected[-1] if selected else initial


def late_answers(r: RobotLog, ticks: np.ndarray, ai: np.ndarray, selected: list[str]) -> int:
    """Ticks whose selected controller's answer the robot did not have for its decision:
    from the robot's own record when it has one (``Applied.cmd_seq``: the tick the applied
    command answered — late unless it is this tick's answer from the selected controller),
    else (a log from before cmd_seq) an answer missing or logged after the robot's Applied.
    The record is exact on any links; the logger's clock orders two processes' samples only
    when both pass one router (with peer links each comes on its own socket)."""
    if r.applied is None:
        return 0
    has = ai >= 0
    sel = np.asarray(selected, dtype=object)[has]
    tk = ticks[has]
    cmd_seq = r.applied.col("cmd_seq", np.int64, -1)
    if np.any(cmd_seq >= 0):
        used = r.applied.col("controller", object, "")[ai[has]]
        return int(np.count_nonzero((cmd_seq[ai[has]] != tk) | (used != sel)))
    a_time = r.applied.times()
    at = a_time[ai[has]]
    late = 0
    for c in set(selected):
        mask = sel == c
        tw = r.cmd.get(c)
        if tw is None or not tw.msgs:
            late += int(np.count_nonzero(mask))
            continue
        idx = align_seq(tk[mask], tw.col("pose_seq", np.int64))
        ct = tw.times()
        ok = idx >= 0
        answer = np.where(ok, ct[np.clip(idx, 0, None)], np.iinfo(np.int64).max)
        late += int(np.count_nonzero(answer > at[mask]))
    return late


def events(log: RunLog, robot: str) -> list[Any]:
    """A robot's Events in stamp order."""
    ch = log.robots[robot].event
    if ch is None:
        return []
    return sorted(ch.msgs, key=lambda m: m.stamp)
