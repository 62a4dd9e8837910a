"""The report of a replay (``zentrack replay --out``): the logged, open-loop and closed-loop
runs side by side — metrics of ``analysis/metrics.py``, ρ over time, the closed loop's distance
from the logged path — as markdown, JSON and a figure (PNG and SVG).  The replay itself is
:mod:`zentrack.analysis.replay` (pure); this module only tabulates and draws it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from zentrack.analysis.align import to_result
from zentrack.analysis.log import RunLog
from zentrack.analysis.metrics import METRIC_NAMES, result_row, tracking_metrics
from zentrack.analysis.plots import plot_replay, save
from zentrack.analysis.replay import (
    OpenLoop,
    distance,
    logged_truth,
    path_error,
    plain,
    robot_spec,
)
from zentrack.analysis.report import jsonable
from zentrack.analysis.table import left_of, markdown, sig
from zentrack.control.limits import limit
from zentrack.control.plant import Plant, PlantParams
from zentrack.control.simulate import SimResult


def _rho(res: SimResult) -> np.ndarray:
    return np.hypot(res.ref["x"] - res.h["x"], res.ref["y"] - res.h["y"])


def open_loop_row(log: RunLog, ol: OpenLoop) -> dict[str, Any]:
    """The metrics of the open-loop replay: ρ is the logged one (the poses are the log's); the
    velocity metrics are of the replayed commands after the robot's velocity limits."""
    res = to_result(log, ol.robot)
    lim = robot_spec(log, ol.robot).safety.limits
    ok = np.isfinite(ol.replay["v"])
    v = np.where(ok, ol.replay["v"], 0.0)
    w = np.where(ok, ol.replay["w"], 0.0)
    lv, lw, sv, sw = (np.empty(len(v)) for _ in range(4))
    for i in range(len(v)):
        out = limit(float(v[i]), float(w[i]), lim)
        lv[i], lw[i], sv[i], sw[i] = out.v, out.w, out.sat_v and ok[i], out.sat_w and ok[i]
    m = tracking_metrics(
        res.t,
        res.ref["x"] - res.h["x"],
        res.ref["y"] - res.h["y"],
        lv[ok],
        lw[ok],
        sv.astype(bool),
        sw.astype(bool),
        ol.replay["kx"],
        ol.replay["ky"],
    )
    return {
        "robot": ol.robot,
        "controller": f"{ol.controller}:{ol.law}",
        "trajectory": res.trajectory,
        **m,
    }


@dataclass
class Report:
    """Logged vs open-loop vs closed-loop, as JSON-able data and Markdown."""

    data: dict[str, Any]

    def markdown(self) -> str:
        d = self.data
        s = d["open_loop"]
        lines = [
            f"# Replay of {d['log']} — robot {s['robot']}, controller {s['controller']}",
            "",
            f"Law replayed: `{s['law']}` (logged: `{s['logged_law']}`), parameters "
            f"{_params_text(s['params'])}.",
            "",
            "## Open loop: the logged poses and references through the law",
            "",
            f"- ticks {s['ticks']}, stepped {s['stepped']}, compared {s['compared']}, "
            f"drop-outs {s['dropouts']}",
            f"- max |Δv| = {sig(s['max_dv'])} m/s, max |Δω| = {sig(s['max_dw'])} rad/s "
            f"(tolerance {s['tol']:g})",
            "- "
            + (
                "commands reproduced on every compared tick"
                if s["reproduced"]
                else f"{s['differing']} tick(s) differ; the first at tick {s['first_diff_tick']} "
                f"(t = {sig(s['first_diff_t'])} s)"
            ),
        ]
        lines += [f"- started at tick {x['tick']} from the {x['from']}" for x in s["starts"]]
        lines += [f"- note: {n}" for n in s["notes"]]
        rows = d["rows"]
        cols = ["run", *METRIC_NAMES]
        lines += ["", "## Metrics", ""]
        lines.append(
            markdown(
                cols,
                [[r["run"], *(sig(r.get(c)) for c in METRIC_NAMES)] for r in rows],
                left_of(1),
            )
        )
        if d.get("closed_loop"):
            c = d["closed_loop"]
            pe = c["path_error"]
            lines += [
                "",
                "## Closed loop",
                "",
                f"Re-simulated from the first logged pose with the {c['plant_source']} plant "
                f"({_params_text(c['plant'])}).",
                "",
                f"Distance from the logged path: RMS {sig(pe['rms'])} m, max {sig(pe['max'])} m, "
                f"final {sig(pe['final'])} m.",
            ]
            pt = c.get("path_error_truth")
            if pt is not None:
                lines += [
                    "",
                    "The logged path is the measured pose the controller saw (wheel odometry); "
                    f"from the logged ground truth (the truth key): RMS {sig(pt['rms'])} m, "
                    f"max {sig(pt['max'])} m, final {sig(pt['final'])} m.",
                ]
        return "\n".join(lines) + "\n"


def _changed(p: Plant) -> dict[str, Any]:
    """The plant's fields that differ from the defaults (the ideal kinematic plant); a
    physics plant: its class."""
    if not isinstance(p, PlantParams):
        return {"plant": type(p).__name__}
    base = plain(PlantParams())
    return {k: v for k, v in plain(p).items() if v != base.get(k)} or {"model": p.model}


def _params_text(p: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {v}" for k, v in p.items()) or "defaults"


def report(
    log: RunLog,
    ol: OpenLoop,
    cl: SimResult | None = None,
    plant: Plant | None = None,
    plant_source: str = "scenario",
) -> Report:
    logged = to_result(log, ol.robot)
    rows = [{"run": "logged", **result_row(logged)}, {"run": "open loop", **open_loop_row(log, ol)}]
    data: dict[str, Any] = {
        "log": str(log.path),
        "open_loop": ol.summary(),
        "rows": rows,
        "series": {
            "t": logged.t.tolist(),
            "rho_logged": _rho(logged).tolist(),
            "dv": ol.dv.tolist(),
            "dw": ol.dw.tolist(),
        },
    }
    if cl is not None:
        rows.append({"run": "closed loop", **result_row(cl)})
        data["series"]["rho_closed"] = _rho(cl).tolist()
        data["closed_loop"] = {
            "plant_source": plant_source,
            "plant": _changed(plant) if plant is not None else {},
            "path_error": path_error(cl, logged),
        }
        truth = logged_truth(log, ol.robot)
        if truth is not None:
            data["closed_loop"]["path_error_truth"] = distance(
                cl.pose["x"], cl.pose["y"], truth["x"], truth["y"]
            )
    return Report(jsonable(data))


def figure(rep: Report, path: Path) -> Path:
    """The replay's figure (:func:`zentrack.analysis.plots.plot_replay`: ρ over time, Δv and
    Δω each on its own axis) as ``path`` (PNG) and the same name's ``.svg``; returns ``path``."""
    path = Path(path)
    save(plot_replay(rep.data), path.with_suffix(""))
    return path.with_suffix(".png")


__all__ = ["Report", "figure", "open_loop_row", "report"]
