"""What a launch writes into its run folder besides the log (docs/runtime.md "Run folder"):
``scenario.json`` / ``metadata.json`` at the start, ``router.json`` once the router is ready
(its endpoint, for the live tools' ``--run``), ``summaries.json`` at the end and
``result.json`` — the machine-readable state of the run, rewritten atomically at "go", as each
robot finishes and at the end.  Pure records of the launcher's state, and one atomic writer.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
from collections.abc import Iterable
from datetime import datetime
from pathlib import Path
from typing import Any

from zentrack.components.liverun import RUN_ROUTER
from zentrack.deploy.launch.supervise import Child
from zentrack.messages.logfile import McapLog, parse_piece_name, run_metadata

#: what a launch writes into its run folder besides the log files (``run.mcap``, its pieces
#: and a restarted logger's files)
RUN_RECORDS = (
    "scenario.toml",
    "scenario.json",
    "metadata.json",
    "launch.log",
    "summaries.json",
    "result.json",
    RUN_ROUTER,
)
#: what is made from a run in its folder afterwards: ``zentrack analyze``'s default output,
#: the demo's report, a secure run's credentials (if its launcher could not remove them)
RUN_OUTPUTS = ("analysis", "report", "security")


def write_json(path: Path, doc: Any, atomic: bool = False) -> None:
    """``doc`` as indented JSON; ``atomic``: through a temporary file (a reader never sees
    half a file); an unwritable folder is not an error of the run."""
    text = json.dumps(doc, indent=2) + "\n"
    with contextlib.suppress(OSError):
        if not atomic:
            path.write_text(text)
            return
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text)
        os.replace(tmp, path)


def metadata(
    resolved: dict[str, Any], source: Path | None, args: Any, host: str, run_dir: Path
) -> dict[str, Any]:
    """``metadata.json`` (also the MCAP's metadata record): the resolved scenario and how
    the run was asked for."""
    return {
        "scenario": resolved,
        "scenario_file": str(source) if source else None,
        "overrides": list(args.overrides),
        "timing": resolved.get("timing"),
        "host": host or None,
        "started": datetime.now().astimezone().isoformat(timespec="seconds"),
        "argv": list(args.argv),
        "run_dir": str(run_dir),
    }


def router_record(endpoint: str, listen: Iterable[str], secure: bool) -> dict[str, Any]:
    """``router.json``, written once the run's router is ready: where the live tools
    (select, echo, hz, top, view) connect with ``--run DIR`` (components/liverun.py)."""
    return {"endpoint": endpoint, "listen": list(listen), "secure": secure}


def write_record(path: Path, prefix: str, host: str, samples: list[tuple[str, bytes]]) -> bool:
    """A host's record the logger never took (deploy/launch/launcher.py): an MCAP file of the run's
    layout (``zentrack analyze`` reads it), log time = when it is written.  False when the
    file could not be written."""
    try:
        log = McapLog(str(path), prefix=prefix, metadata=run_metadata(prefix, f"record-{host}", None))
        for key, payload in samples:
            log.write(time.time_ns(), key, payload)
        log.close({"host": host, "record": True})
    except OSError:
        return False
    return True


def child_record(c: Child) -> dict[str, Any]:
    return {
        "label": c.label,
        "kind": c.kind,
        "robot": c.robot,
        "robots": list(c.robots),
        "host": c.host,
        "remote": c.remote,
        "pid": c.pid,
        "rc": c.rc,
        "restarts": c.restarts,
        "restart_log": [list(x) for x in c.restart_log],
        "failed": c.failed,
    }


def summary_rows(children: Iterable[Child]) -> list[dict[str, Any]]:
    """``summaries.json``: every child's summary lines, with its label, rc and restarts."""
    return [
        {"label": c.label, "rc": c.rc, "restarts": c.restarts, **s}
        for c in children
        for s in c.summaries
    ]


def previous_run(run_dir: Path) -> list[str]:
    """The names in ``run_dir`` that a launch or its analysis wrote (its records, its log
    files, :data:`RUN_OUTPUTS`): a folder a launch must not silently write over."""
    if not run_dir.is_dir():
        return []
    return sorted(
        p.name
        for p in run_dir.iterdir()
        if p.name in RUN_RECORDS
        or p.name in RUN_OUTPUTS
        or (p.is_file() and parse_piece_name(p.name) is not None)
    )


def clear_run(run_dir: Path) -> list[str]:
    """Remove :func:`previous_run`'s names from ``run_dir`` (nothing else in it); returns them."""
    names = previous_run(run_dir)
    for name in names:
        p = run_dir / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()
    return names


__all__ = [
    "RUN_OUTPUTS",
    "RUN_RECORDS",
    "child_record",
    "clear_run",
    "metadata",
    "previous_run",
    "router_record",
    "summary_rows",
    "write_json",
    "write_record",
]
