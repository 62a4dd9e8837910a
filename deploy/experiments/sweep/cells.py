"""A grid point run in process: the row of one cell without Zenoh or subprocesses.

:func:`run_cells` builds the scenario table the launcher would get (``grid.scenario_doc`` of
the cells' launch, typed by the scenario loader), runs each robot with the control core
(``control.simulate.simulate_robot``, the one tick a launched robot also runs:
``control/robot.py``) and makes the row the way a launched cell's row is made
(``rows.measured_row`` and ``rows.judge``: the same columns, the same status rules).  The
only difference a launched row can show is the harness (timeouts, lost messages), which an
in-process run cannot have, so those columns are 0 and the row's ``inproc_dev`` is NaN (there
is no second run to compare with — see ``crosscheck``).

With a ``log`` folder each cell's run is also written as the MCAP log the logger would have
written (``analysis.simlog.sim_messages`` into ``messages.logfile.McapLog``), so ``zentrack
analyze`` and ``zentrack study`` can read it like a launched log.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from zentrack.analysis.metrics import extra_metrics, result_row
from zentrack.analysis.simlog import sim_messages
from zentrack.config.scenario import load_scenario, scenario_to_dict
from zentrack.deploy.experiments.simulate_cmd import simulate_one
from zentrack.deploy.experiments.sweep.grid import Case, Launch, scenario_doc
from zentrack.deploy.experiments.sweep.rows import failed_row, judge, measured_row, relative
from zentrack.deploy.experiments.sweep.spec import SweepDef
from zentrack.messages.logfile import McapLog
from zentrack.messages.wire import encode


def cells_log(out: Path, launch: str, robot: str) -> Path:
    """Where an in-process cell's log goes (``--logs``): ``cells/<launch>/<robot>.mcap``."""
    return out / "cells" / launch / f"{robot}.mcap"


def run_cells(
    sw: SweepDef, launch: str, seed: int, cases: list[Case], out: Path | None = None
) -> list[dict[str, Any]]:
    """The rows of ``cases`` (cells of one launch of the plan), in process; with ``out``,
    each cell's log is written under ``out`` (see :func:`cells_log`)."""
    sc = load_scenario(scenario_doc(sw, Launch(launch, seed, list(cases))))
    by_name = {r.name: r for r in sc.robots}
    rows = []
    for c in cases:
        try:
            res = simulate_one(sc, by_name[c.robot])
            ar = {**result_row(res), **extra_metrics(res), "seq_gaps": 0, "rejected": 0}
            log = ""
            if out is not None:
                path = cells_log(out, launch, c.robot)
                write_log(sc, res, path)
                log = relative(path, out)
            row = measured_row(c, ar, res, log)
            row["inproc_dev"] = math.nan
            rows.append(judge(row, [], sw.status, []))
        except Exception as e:  # one broken cell fails that cell only, not its batch
            row = failed_row(c, f"in process: {type(e).__name__}: {e}", Path(), Path())
            row["log"] = ""
            rows.append(row)
    return rows


def write_log(sc: Any, res: Any, path: Path) -> None:
    """One in-process robot's run as the logger's MCAP file (written to a temporary name,
    then renamed: a task run again rewrites it whole)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    doc = scenario_to_dict(sc)
    doc["robots"] = [r for r in doc["robots"] if r.get("name") == res.robot]
    meta = {"scenario": json.dumps({"scenario": doc})}
    log = McapLog(str(tmp), prefix=sc.prefix, metadata=meta, flush_interval=None)
    laws = {c.name: c.law for r in sc.robots if r.name == res.robot for c in r.controllers}
    for ns, key, msg in sim_messages(res, sc.prefix, laws):
        log.write(ns, key, encode(msg))
    log.close()
    os.replace(tmp, path)


__all__ = ["cells_log", "run_cells", "write_log"]
