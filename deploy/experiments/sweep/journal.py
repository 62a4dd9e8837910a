"""The sweep's journal, ``journal.jsonl`` in the out folder: what has finished, so that a
sweep killed at any point can go on (``--resume OUT``) and lose only the tasks in flight.

Append-only JSON lines, written by the client (never by a worker), each one ``write`` then
``flush`` and ``fsync``: a line is on disk before the next task's result is looked at.  The
first line is the header: the fingerprint of the sweep definition and the run's mode
(through processes or in process, the cross-check fraction, logs, verify, retries); a
resume with another definition or mode is refused (:class:`ResumeError`).  Every other line is
one finished task:
its kind (``cells``: in-process cells; ``check``: a cross-check launch; ``launch``: a launch
of a through-processes sweep), its id, the worker that ran it, its rows (and a launch's
outcome).  A last line cut short by a kill is dropped when the journal is read.

The rows of the table are always the journal's (as decoded from these lines, NaN written as
JSON's ``NaN``), so a resumed sweep's table is the table of an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path
from typing import IO, Any

from zentrack.deploy.experiments.sweep.spec import SweepDef, SweepError

JOURNAL = "journal.jsonl"
VERSION = 1


class ResumeError(SweepError):
    """A journal that this sweep cannot resume."""


def fingerprint(sw: SweepDef) -> str:
    """A hash of the typed definition (every axis, every field)."""
    doc = json.dumps(dataclasses.asdict(sw), sort_keys=True, default=repr)
    return hashlib.sha256(doc.encode()).hexdigest()


def header(sw: SweepDef, mode: dict[str, Any]) -> dict[str, Any]:
    return {
        "kind": "header",
        "version": VERSION,
        "sweep": sw.name,
        "definition": fingerprint(sw),
        "mode": mode,
    }


def _plain(x: Any) -> Any:
    """numpy scalars as Python numbers (json cannot write them)."""
    item = getattr(x, "item", None)
    if callable(item):
        return item()
    raise TypeError(f"{type(x).__name__} is not JSON serializable")


def encode(rec: dict[str, Any]) -> str:
    return json.dumps(rec, default=_plain, separators=(",", ":"))


def read_journal(path: Path) -> tuple[dict[str, Any] | None, list[dict[str, Any]]]:
    """(header, records) of a journal; a line that does not parse (the last one, cut short by
    a kill) ends the journal."""
    head: dict[str, Any] | None = None
    recs: list[dict[str, Any]] = []
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None, []
    for line in text.splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            break
        if not isinstance(rec, dict):
            break
        if rec.get("kind") == "header":
            head = rec
        else:
            recs.append(rec)
    return head, recs


def check_resume(head: dict[str, Any] | None, want: dict[str, Any], path: Path) -> None:
    """Refuse a journal of another sweep definition or mode (naming what differs)."""
    if head is None:
        raise ResumeError(f"--resume: {path} has no journal header (not a sweep folder?)")
    if head.get("version") != want["version"]:
        raise ResumeError(f"--resume: {path} is a journal of version {head.get('version')}")
    if head.get("definition") != want["definition"]:
        raise ResumeError(
            f"--resume: the sweep definition differs from the one journaled in {path} "
            f"(sweep {head.get('sweep')!r}); run it into a new --out folder"
        )
    if head.get("mode") != want["mode"]:
        diff = sorted(
            k
            for k in {*want["mode"], *head.get("mode", {})}
            if want["mode"].get(k) != head.get("mode", {}).get(k)
        )
        was = ", ".join(
            f"{k} {head['mode'].get(k)!r} there, {want['mode'].get(k)!r} now" for k in diff
        )
        raise ResumeError(f"--resume: {path} was run with other options ({was}); give the same")


class Journal:
    """The open journal: :meth:`append` writes one record durably."""

    def __init__(self, path: Path, head: dict[str, Any], resume: bool) -> None:
        self.path = path
        if resume:
            self._truncate_torn_tail()
        self._f: IO[str] = open(path, "a" if resume else "w", encoding="utf-8")  # noqa: SIM115
        if not resume:
            self.append(head)

    def _truncate_torn_tail(self) -> None:
        """Cut a last line without its newline (a kill in the middle of a write)."""
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end != len(data):
            with open(self.path, "r+b") as f:
                f.truncate(end)

    def append(self, rec: dict[str, Any]) -> dict[str, Any]:
        """Write ``rec`` (flush, fsync); returns it as read back (the table's rows are these)."""
        line = encode(rec)
        self._f.write(line + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())
        back: dict[str, Any] = json.loads(line)
        return back

    def close(self) -> None:
        self._f.close()


__all__ = [
    "JOURNAL",
    "Journal",
    "ResumeError",
    "check_resume",
    "fingerprint",
    "header",
    "read_journal",
]
