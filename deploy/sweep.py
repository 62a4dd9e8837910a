"""``zentrack sweep SWEEP.toml [--jobs N] [--out DIR] [--set k=v …]``: a grid of lockstep runs.

A sweep file (``deploy/sweeps/*.toml``) names the axes of a grid — controllers × trajectories
× plant variants × offsets (translations of the trajectory) × seeds.  Every grid point is one
robot with one controller.  The robots are packed into launches: one ``zentrack launch
--lockstep`` per group of at most ``robots_per_launch`` robots that share a seed (the seed is
a scenario-level field), so the router, the logger and the launcher start once per launch,
not once per grid point.  Every component still runs as its own process, exactly as in any
other launch.  Up to ``--jobs`` launches (default: the core count) run at once; a progress bar
goes to stderr.

Output folder (default ``runs/sweep-<name>-<YYYYmmdd-HHMMSS>/``)::

    sweep.toml            the sweep definition (copy)           plan.json   every grid point
    scenarios/<id>.toml   the generated scenario of each launch
    launches/<id>/        the launcher's run folder: run.mcap, launch.log, scenario.json …
    results.csv / results.json / results.md   one row per grid point
    sweep.json            timing (wall time, per launch), host, status counts

Each launch's log is analysed with ``zentrack.analysis`` (the same code as ``zentrack
analyze``), and — unless ``--no-verify`` — its scenario is run once more in process
(``control.simulate``, no Zenoh) to check that the processes computed what the control core
computes (``inproc_dev``: the largest absolute difference of any metric).

Status of a row (thresholds in the sweep's ``[status]`` table):

- ``failed``: the harness did not produce a trustworthy run of that robot — no data in the
  log, a component of that robot (or the router/logger) failed, lockstep timeouts (a controller
  answer missing, so the run is not the scenario's deterministic one), or messages missing
  from the log;
- ``diverged``: the error grew — ρ not finite (or a gain not finite), max ρ > ``diverged_max``
  (5 m), or the final ρ larger than the initial ρ(0);
- ``unconverged``: bounded, but not settled: final ρ > ``unconverged_final`` (1 m);
- ``ok``: otherwise.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import csv
import dataclasses
import io
import json
import math
import os
import platform
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import tomllib
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Annotated, Any, TypeVar

import msgspec
import tomli_w

from zentrack.analysis.metrics import METRIC_NAMES
from zentrack.analysis.table import left_in, markdown
from zentrack.control.config import ConfigError, convert
from zentrack.deploy.scenario import ScenarioError, add_set_flag, apply_override, load_scenario

STATUSES = ("ok", "unconverged", "diverged", "failed")
_SLUG = re.compile(r"[^A-Za-z0-9_-]+")
_NAME_OK = re.compile(r"^[A-Za-z0-9_-]+$")
_T = TypeVar("_T")
#: the metric columns of every row: the names of ``zentrack analyze --json`` (one registry)
METRICS = METRIC_NAMES
ID_COLUMNS = (
    "run",
    "controller",
    "law",
    "params",
    "trajectory",
    "offset",
    "plant",
    "seed",
    "status",
    "note",
)
EXTRA_COLUMNS = (
    "rho0",
    "settle_5cm",
    "kx_min",
    "kx_max",
    "ky_min",
    "ky_max",
    "saturated",
    "timeouts",
    "late",
    "lost",
    "rejected",
    "inproc_dev",
    "counters",
    "launch",
    "robot",
    "log",
)
COLUMNS = (*ID_COLUMNS, *METRICS, *EXTRA_COLUMNS)


class SweepError(ValueError):
    """A sweep definition that cannot run; the message names the field."""


# ---------------------------------------------------------------------------------------------
# the definition
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Variant:
    """One value of an axis: a label (table column), a slug (robot names), its fields."""

    label: str
    name: str
    fields: dict[str, Any]


@dataclass(frozen=True)
class ControllerVariant:
    label: str
    name: str
    law: str
    params: dict[str, Any]


@dataclass(frozen=True)
class Thresholds:
    diverged_max: float = 5.0
    unconverged_final: float = 1.0


@dataclass(frozen=True)
class SweepDef:
    name: str
    description: str
    duration: float
    T: float
    seeds: tuple[int, ...]
    robots_per_launch: int
    lockstep_timeout: float
    scenario: dict[str, Any]
    defaults: dict[str, Any]
    status: Thresholds
    controllers: tuple[ControllerVariant, ...]
    trajectories: tuple[Variant, ...]
    plants: tuple[Variant, ...]
    offsets: tuple[Variant, ...]

    @property
    def n_runs(self) -> int:
        return (
            len(self.controllers)
            * len(self.trajectories)
            * len(self.plants)
            * len(self.offsets)
            * len(self.seeds)
        )


Positive = Annotated[float, msgspec.Meta(gt=0)]
NonEmpty = msgspec.Meta(min_length=1)


@dataclass(frozen=True)
class Tagged:
    """What names a variant of an axis (its other keys are the variant's fields)."""

    label: str | None = None
    name: str | None = None


@dataclass(frozen=True)
class ControllerItem:
    law: str
    label: str = ""
    name: str = ""
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class OffsetItem(Tagged):
    dx: float = 0.0
    dy: float = 0.0


@dataclass(frozen=True)
class SweepFile:
    """A sweep file's tables, typed (msgspec, ``control/config.py``: the keys are the TOML
    keys); :func:`parse_sweep` makes the :class:`SweepDef` of it."""

    name: str = "sweep"
    description: str = ""
    duration: Positive = 25.0
    T: Positive = 0.1
    seeds: int | Annotated[tuple[int, ...], NonEmpty] = (0,)
    robots_per_launch: Annotated[int, msgspec.Meta(ge=1)] = 25
    lockstep_timeout: Positive = 10.0
    scenario: dict[str, Any] = field(default_factory=dict)
    defaults: dict[str, Any] = field(default_factory=dict)
    status: Thresholds = field(default_factory=Thresholds)
    controllers: Annotated[tuple[ControllerItem, ...], NonEmpty] | None = None
    trajectories: Annotated[tuple[dict[str, Any], ...], NonEmpty] | None = None
    plants: Annotated[tuple[dict[str, Any], ...], NonEmpty] = ({"label": "nominal"},)
    offsets: Annotated[tuple[dict[str, Any], ...], NonEmpty] = (
        {"label": "0,0", "dx": 0.0, "dy": 0.0},
    )


def slug(text: str) -> str:
    s = _SLUG.sub("_", text).strip("_")
    return s or "x"


def _label_of(law: str, params: dict[str, Any]) -> str:
    if not params:
        return law
    return (
        law
        + " "
        + ",".join(
            f"{k}={params[k]:g}" if _isnum(params[k]) else f"{k}={params[k]}"
            for k in sorted(params)
        )
    )


def _isnum(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _names(key: str, labels: list[str], names: list[str]) -> None:
    for i, (lab, nm) in enumerate(zip(labels, names, strict=True)):
        if not _NAME_OK.match(nm):
            raise SweepError(f"{key}[{i}].name: {nm!r} must match [A-Za-z0-9_-]+")
        if labels.index(lab) != i:
            raise SweepError(f"{key}[{i}].label: duplicate label {lab!r}")
        if names.index(nm) != i:
            raise SweepError(f"{key}[{i}].name: duplicate name {nm!r} (set a distinct name)")


def _typed(doc: Any, tp: type[_T], path: str) -> _T:
    try:
        return convert(doc, tp)
    except ConfigError as e:
        raise SweepError(
            str(ConfigError(f"{path}.{e.path}" if e.path else path, e.reason))
        ) from None


def _variants(
    key: str, items: tuple[dict[str, Any], ...] | None, tp: type[Tagged] = Tagged
) -> tuple[Variant, ...]:
    if items is None:
        raise SweepError(f"{key}: at least one [[{key}]] table is needed")
    out = []
    for i, raw in enumerate(items):
        item = copy.deepcopy(raw)
        tag = {k: item.pop(k) for k in ("label", "name") if k in item}
        tagged = _typed({**tag, **item} if tp is not Tagged else tag, tp, f"{key}[{i}]")
        label = tagged.label
        if label is None:
            label = ",".join(f"{k}={v}" for k, v in item.items()) or key
        out.append(Variant(label, tagged.name or slug(label), item))
    _names(key, [v.label for v in out], [v.name for v in out])
    return tuple(out)


def _controllers(items: tuple[ControllerItem, ...] | None) -> tuple[ControllerVariant, ...]:
    if items is None:
        raise SweepError("controllers: at least one [[controllers]] table is needed")
    out = []
    for c in items:
        label = c.label or _label_of(c.law, c.params)
        out.append(ControllerVariant(label, c.name or slug(label), c.law, copy.deepcopy(c.params)))
    _names("controllers", [c.label for c in out], [c.name for c in out])
    return tuple(out)


#: what the sweep sets itself in each launch's scenario
OWN_SCENARIO_FIELDS = ("robots", "seed", "timing", "duration", "T", "name")


def parse_sweep(doc: dict[str, Any], name: str = "sweep") -> SweepDef:
    """Type and check a sweep document (a parsed TOML table)."""
    try:
        f = convert({"name": name, **doc}, SweepFile)
    except ConfigError as e:
        raise SweepError(str(e)) from None
    seeds = (f.seeds,) if isinstance(f.seeds, int) else f.seeds
    if len(set(seeds)) != len(seeds):
        raise SweepError(f"seeds: duplicates in {list(seeds)}")
    for k in OWN_SCENARIO_FIELDS:
        if k in f.scenario:
            raise SweepError(f"scenario.{k}: set by the sweep itself, not in [scenario]")
    return SweepDef(
        name=f.name,
        description=f.description,
        duration=f.duration,
        T=f.T,
        seeds=seeds,
        robots_per_launch=f.robots_per_launch,
        lockstep_timeout=f.lockstep_timeout,
        scenario=copy.deepcopy(f.scenario),
        defaults=copy.deepcopy(f.defaults),
        status=f.status,
        controllers=_controllers(f.controllers),
        trajectories=_variants("trajectories", f.trajectories),
        plants=_variants("plants", f.plants),
        offsets=_variants("offsets", f.offsets, OffsetItem),
    )


def _read_doc(path: Path, seen: tuple[Path, ...]) -> dict[str, Any]:
    try:
        doc = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SweepError(f"{path}: no such sweep file") from None
    except tomllib.TOMLDecodeError as e:
        raise SweepError(f"{path}: not valid TOML: {e}") from None
    return _with_base(doc, path.parent, (*seen, path.resolve()))


def _with_base(doc: dict[str, Any], folder: Path, seen: tuple[Path, ...]) -> dict[str, Any]:
    """``base = "other.toml"`` (relative to this file): start from that sweep; every field
    given here replaces the base's (tables are merged, arrays of tables replaced whole)."""
    base = doc.pop("base", None)
    if base is None:
        return doc
    if not isinstance(base, str):
        raise SweepError(f"base: expected a file name, got {base!r}")
    bpath = (folder / base).resolve()
    if bpath in seen:
        raise SweepError(f"base: {base} includes itself")
    bdoc = _read_doc(bpath, seen)
    bdoc.pop("name", None)
    return _deep_merge(bdoc, doc)


def load_sweep(
    source: str | Path | dict[str, Any], overrides: list[str] | tuple[str, ...] = ()
) -> tuple[SweepDef, dict[str, Any]]:
    """Load a sweep (a TOML path or a parsed table), apply ``--set`` overrides, type it.
    Returns the definition and the raw (overridden) document."""
    if isinstance(source, dict):
        doc = _with_base(copy.deepcopy(source), Path.cwd(), ())
        name = str(doc.get("name", "sweep"))
    else:
        path = Path(source)
        doc = _read_doc(path, ())
        name = str(doc.get("name", path.stem))
    for ov in overrides:
        try:
            apply_override(doc, ov)
        except ScenarioError as e:
            raise SweepError(str(e)) from None
    return parse_sweep(doc, name), doc


# ---------------------------------------------------------------------------------------------
# the plan: grid points → robots → launches
# ---------------------------------------------------------------------------------------------


@dataclass
class Case:
    """One grid point: one robot with one controller in one launch."""

    run: int
    controller: ControllerVariant
    trajectory: Variant
    plant: Variant
    offset: Variant
    seed: int
    robot: str
    launch: str = ""

    def ident(self) -> dict[str, Any]:
        return {
            "run": self.run,
            "controller": self.controller.label,
            "law": self.controller.law,
            "params": json.dumps(self.controller.params, sort_keys=True),
            "trajectory": self.trajectory.label,
            "offset": self.offset.label,
            "plant": self.plant.label,
            "seed": self.seed,
        }


@dataclass
class Launch:
    id: str
    seed: int
    cases: list[Case]

    @property
    def n(self) -> int:
        return len(self.cases)


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def robot_table(sw: SweepDef, c: Case) -> dict[str, Any]:
    """The ``[[robots]]`` table of one grid point (the sweep's ``defaults`` merged under)."""
    traj = dict(c.trajectory.fields)
    dx = float(c.offset.fields.get("dx", 0.0))
    dy = float(c.offset.fields.get("dy", 0.0))
    if dx or dy:
        traj["cx"] = float(traj.get("cx", 0.0)) + dx
        traj["cy"] = float(traj.get("cy", 0.0)) + dy
    own = {
        "name": c.robot,
        "trajectory": traj,
        "plant": dict(c.plant.fields),
        "controllers": [
            {"name": c.controller.name, "law": c.controller.law, "params": c.controller.params}
        ],
    }
    return _deep_merge(sw.defaults, own)


def plan(sw: SweepDef) -> list[Launch]:
    """Every grid point, packed into launches (per seed, at most ``robots_per_launch`` each,
    balanced; trajectory-major order so that a launch mostly holds one trajectory)."""
    multi_offset = len(sw.offsets) > 1
    launches: list[Launch] = []
    run = 0
    for seed in sw.seeds:
        cases: list[Case] = []
        for t in sw.trajectories:
            for o in sw.offsets:
                for p in sw.plants:
                    for c in sw.controllers:
                        parts = [t.name, *([o.name] if multi_offset else []), p.name, c.name]
                        cases.append(Case(run, c, t, p, o, seed, "-".join(parts)))
                        run += 1
        n_l = max(1, math.ceil(len(cases) / sw.robots_per_launch))
        size = math.ceil(len(cases) / n_l)
        for j in range(n_l):
            chunk = cases[j * size : (j + 1) * size]
            if not chunk:
                continue
            lid = f"s{seed}-{j + 1:02d}" if n_l > 1 else f"s{seed}"
            for case in chunk:
                case.launch = lid
            launches.append(Launch(lid, seed, chunk))
    return launches


def scenario_doc(sw: SweepDef, launch: Launch) -> dict[str, Any]:
    """The scenario table of one launch."""
    doc: dict[str, Any] = {
        "name": f"{sw.name}-{launch.id}",
        "description": f"sweep {sw.name}, launch {launch.id}: {launch.n} robots",
        "duration": sw.duration,
        "T": sw.T,
        "timing": "lockstep",
        "seed": launch.seed,
        "lockstep_timeout": sw.lockstep_timeout,
        **copy.deepcopy(sw.scenario),
    }
    doc["robots"] = [robot_table(sw, c) for c in launch.cases]
    return doc


def check_plan(sw: SweepDef, launches: list[Launch]) -> None:
    """Type every generated scenario with the scenario loader before anything starts."""
    for lc in launches:
        try:
            load_scenario(scenario_doc(sw, lc))
        except ScenarioError as e:
            raise SweepError(f"launch {lc.id}: {e}") from None


# ---------------------------------------------------------------------------------------------
# TOML output (the launcher takes a TOML file)
# ---------------------------------------------------------------------------------------------


def _check_finite(v: Any) -> None:
    if isinstance(v, float) and not math.isfinite(v):
        raise SweepError(f"cannot write a non-finite number ({v}) to a scenario")
    if isinstance(v, dict):
        for x in v.values():
            _check_finite(x)
    elif isinstance(v, list | tuple):
        for x in v:
            _check_finite(x)


def to_toml(doc: dict[str, Any]) -> str:
    """A table as TOML (``tomli-w``; ``tomllib`` reads it back to the same table).  A scenario
    never holds a non-finite number: refused here, with the sweep's own error."""
    _check_finite(doc)
    try:
        return tomli_w.dumps(doc)
    except TypeError as e:
        raise SweepError(f"cannot write to a scenario: {e}") from None


# ---------------------------------------------------------------------------------------------
# running the launches
# ---------------------------------------------------------------------------------------------


@dataclass
class LaunchOutcome:
    id: str
    robots: int
    rc: int | None = None
    attempts: int = 0
    wall_s: float = 0.0
    ticks_s: float | None = None
    failures: list[str] = field(default_factory=list)
    error: str | None = None
    #: earlier attempts that failed: rc, failure lines, where their run folder was kept
    retried: list[dict[str, Any]] = field(default_factory=list)


class Progress:
    """A progress bar on stderr: grid points done (robots whose sim exited), launches done."""

    def __init__(self, total: int, launches: int, enabled: bool = True) -> None:
        self.total = total
        self.launches = launches
        self.done_launches = 0
        self.done: dict[str, int] = {}
        self.t0 = time.monotonic()
        self.enabled = enabled
        self.tty = enabled and sys.stderr.isatty()
        self._lock = threading.Lock()
        self._last = ""

    def count(self) -> int:
        return sum(self.done.values())

    def set(self, launch: str, n: int) -> None:
        with self._lock:
            self.done[launch] = max(self.done.get(launch, 0), n)

    def launch_done(self, launch: str, n: int, note: str = "") -> None:
        with self._lock:
            self.done[launch] = n
            self.done_launches += 1
        if self.enabled and not self.tty:
            self._emit(self.render(note), newline=True)
        else:
            self.draw()

    def render(self, note: str = "") -> str:
        n = min(self.count(), self.total)
        el = time.monotonic() - self.t0
        frac = n / self.total if self.total else 1.0
        width = 28
        fill = round(frac * width)
        eta = f"ETA {_mmss(el / frac - el)}" if 0 < frac < 1 else ""
        bar = "#" * fill + "." * (width - fill)
        s = (
            f"sweep [{bar}] {n}/{self.total} runs, {self.done_launches}/{self.launches} "
            f"launches, {_mmss(el)} {eta}"
        )
        return s + (f"  {note}" if note else "")

    def draw(self) -> None:
        if self.tty:
            s = self.render()
            if s != self._last:
                self._last = s
                self._emit("\r" + s.ljust(100), newline=False)

    def close(self) -> None:
        if self.tty:
            self._emit("\r" + self.render().ljust(100), newline=True)

    @staticmethod
    def _emit(s: str, newline: bool) -> None:
        with contextlib.suppress(Exception):
            sys.stderr.write(s + ("\n" if newline else ""))
            sys.stderr.flush()


def _mmss(s: float) -> str:
    s = max(0.0, s)
    return f"{int(s // 60):02d}:{int(s % 60):02d}"


def read_result(run_dir: Path) -> tuple[int, float | None, list[str]]:
    """(robots done, seconds of ticking, failures) from a launch's ``result.json`` (written by
    the launcher at "go", as robots finish and at the end; zeros before it exists)."""
    try:
        res = json.loads((run_dir / "result.json").read_text())
    except (OSError, ValueError):
        return 0, None, []
    return len(res.get("robots_done", [])), res.get("run_s"), list(res.get("failures", []))


class Runner:
    """Runs the launches (``zentrack launch`` subprocesses), ``jobs`` at a time."""

    def __init__(
        self,
        sw: SweepDef,
        launches: list[Launch],
        out: Path,
        jobs: int,
        progress: Progress,
        retries: int = 1,
        verify: bool = True,
        log_level: str = "WARNING",
    ) -> None:
        self.sw = sw
        self.launches = launches
        self.out = out
        self.jobs = max(1, jobs)
        self.progress = progress
        self.retries = retries
        self.verify = verify
        self.log_level = log_level
        self.stopping = threading.Event()
        self._procs: dict[str, subprocess.Popen] = {}
        self._lock = threading.Lock()
        self.outcomes: dict[str, LaunchOutcome] = {}
        self.rows: dict[str, list[dict[str, Any]]] = {}

    # -- one launch --------------------------------------------------------------------------

    def scenario_path(self, lc: Launch) -> Path:
        return self.out / "scenarios" / f"{lc.id}.toml"

    def run_dir(self, lc: Launch) -> Path:
        return self.out / "launches" / lc.id

    def _launch_once(self, lc: Launch, oc: LaunchOutcome) -> int:
        rd = self.run_dir(lc)
        if rd.exists():
            shutil.rmtree(rd)  # a stale folder from an earlier sweep into the same --out
        rd.mkdir(parents=True)
        argv = [
            sys.executable,
            "-m",
            "zentrack",
            "launch",
            str(self.scenario_path(lc)),
            "--lockstep",
            "--out",
            str(rd),
            "--quiet",
            "--log-level",
            self.log_level,
            "--ready-timeout",
            "180",
        ]
        with open(rd / "launcher.out", "w", encoding="utf-8") as f:
            proc = subprocess.Popen(
                argv,
                stdin=subprocess.DEVNULL,
                stdout=f,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )
            with self._lock:
                self._procs[lc.id] = proc
            if self.stopping.is_set():
                self._interrupt(proc)
            while True:
                try:
                    rc = proc.wait(timeout=0.5)
                    break
                except subprocess.TimeoutExpired:
                    n, _, _ = read_result(rd)
                    self.progress.set(lc.id, n)
                    self.progress.draw()
            with self._lock:
                self._procs.pop(lc.id, None)
        _, oc.ticks_s, oc.failures = read_result(rd)
        return rc

    def do_launch(self, lc: Launch) -> LaunchOutcome:
        oc = LaunchOutcome(lc.id, lc.n)
        self.outcomes[lc.id] = oc
        t0 = time.monotonic()
        try:
            while not self.stopping.is_set() and oc.attempts <= self.retries:
                oc.attempts += 1
                oc.rc = self._launch_once(lc, oc)
                if oc.rc == 0 or self.stopping.is_set() or oc.attempts > self.retries:
                    break
                # keep the failed attempt's folder (its launch.log says why), then retry
                kept = self.run_dir(lc).with_name(f"{lc.id}.attempt{oc.attempts}")
                if kept.exists():
                    shutil.rmtree(kept)
                self.run_dir(lc).rename(kept)
                oc.retried.append(
                    {"rc": oc.rc, "failures": list(oc.failures), "folder": _rel(kept, self.out)}
                )
            oc.wall_s = time.monotonic() - t0
            if oc.rc is not None:
                self.rows[lc.id] = analyze_launch(
                    self.sw,
                    lc,
                    self.run_dir(lc),
                    oc,
                    self.out,
                    self.verify,
                    self.scenario_path(lc),
                )
        except Exception as e:  # a broken launch or log must not stop the sweep
            oc.error = f"{type(e).__name__}: {e}"
            oc.wall_s = time.monotonic() - t0
            self.rows[lc.id] = [
                failed_row(c, f"sweep: {oc.error}", self.run_dir(lc), self.out) for c in lc.cases
            ]
        note = f"{lc.id}: exit {oc.rc}, {oc.wall_s:.1f} s" + (
            f" ({oc.attempts} attempts)" if oc.attempts > 1 else ""
        )
        self.progress.launch_done(lc.id, lc.n, note)
        return oc

    # -- all of them --------------------------------------------------------------------------

    def _interrupt(self, proc: subprocess.Popen) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGINT)  # the launcher stops its children in order

    def stop(self) -> None:
        self.stopping.set()
        with self._lock:
            procs = list(self._procs.values())
        for p in procs:
            self._interrupt(p)

    def run(self) -> None:
        (self.out / "scenarios").mkdir(parents=True, exist_ok=True)
        for lc in self.launches:
            self.scenario_path(lc).write_text(to_toml(scenario_doc(self.sw, lc)))
        pending = list(self.launches)
        futures: set[Future] = set()
        with ThreadPoolExecutor(max_workers=self.jobs, thread_name_prefix="launch") as ex:
            while pending or futures:
                while pending and len(futures) < self.jobs and not self.stopping.is_set():
                    futures.add(ex.submit(self.do_launch, pending.pop(0)))
                if not futures:
                    break
                done, futures = wait(futures, timeout=0.5, return_when=FIRST_COMPLETED)
                for f in done:
                    f.result()
                self.progress.draw()
        for lc in pending:  # never started (interrupted)
            self.outcomes[lc.id] = LaunchOutcome(lc.id, lc.n, error="not started (interrupted)")
            self.rows[lc.id] = [
                failed_row(c, "not started (interrupted)", self.run_dir(lc), self.out)
                for c in lc.cases
            ]


# ---------------------------------------------------------------------------------------------
# analysis of a launch → rows
# ---------------------------------------------------------------------------------------------


def _rel(p: Path, base: Path) -> str:
    try:
        return str(p.resolve().relative_to(base.resolve()))
    except ValueError:
        return str(p)


def failed_row(c: Case, note: str, run_dir: Path, out: Path) -> dict[str, Any]:
    row: dict[str, Any] = {**c.ident(), "status": "failed", "note": note}
    for k in (*METRICS, *EXTRA_COLUMNS):
        row[k] = math.nan
    row.update(
        counters="",
        launch=c.launch,
        robot=c.robot,
        log=_rel(run_dir / "run.mcap", out),
        inproc_dev=math.nan,
    )
    return row


def _last_finite(a: Any) -> float:
    import numpy as np

    a = np.asarray(a, dtype=float)
    ok = np.nonzero(np.isfinite(a))[0]
    return float(a[ok[-1]]) if len(ok) else math.nan


def classify(row: dict[str, Any], th: Thresholds) -> tuple[str, str]:
    """(status, reason) of an analysed row (see the module doc)."""
    vals = [row.get(k) for k in ("iae", "max", "final", "rms", "kx", "ky")]
    if any(not isinstance(v, int | float) or not math.isfinite(v) for v in vals):
        return "diverged", "non-finite error or gain"
    if row["max"] > th.diverged_max:
        return "diverged", f"max ρ {row['max']:.3g} m > {th.diverged_max:g} m"
    rho0 = row.get("rho0", math.nan)
    if isinstance(rho0, float) and math.isfinite(rho0) and row["final"] > rho0:
        return "diverged", f"final ρ {row['final']:.3g} m > ρ(0) {rho0:.3g} m"
    if row["final"] > th.unconverged_final:
        return "unconverged", f"final ρ {row['final']:.3g} m > {th.unconverged_final:g} m"
    return "ok", ""


def _robot_failures(failures: list[str], robot: str) -> list[str]:
    return [f for f in failures if f.startswith(f"{robot}/")]


def _global_failures(failures: list[str], robots: set[str]) -> list[str]:
    return [f for f in failures if f.split("/", 1)[0] not in robots]


def analyze_launch(
    sw: SweepDef,
    lc: Launch,
    run_dir: Path,
    oc: LaunchOutcome,
    out: Path,
    verify: bool,
    scenario_file: Path | None = None,
) -> list[dict[str, Any]]:
    """One row per grid point of a launch, from its log (and the in-process check)."""
    import numpy as np

    from zentrack.analysis.log import read_log
    from zentrack.analysis.report import run_rows

    mcap = run_dir / "run.mcap"
    robots = {c.robot for c in lc.cases}
    glob = _global_failures(oc.failures, robots)
    if oc.rc not in (0, None) and (oc.rc >= 128 or not oc.failures):
        # interrupted, or a failure the launcher did not pin on a component: trust no row
        glob.append(f"launch exit {oc.rc}" + (" (interrupted)" if oc.rc >= 128 else ""))
    n_expected = round(sw.duration / sw.T) + 1
    if not mcap.exists():
        why = "; ".join(oc.failures) or f"launch exit {oc.rc}"
        return [failed_row(c, f"no log ({why})", run_dir, out) for c in lc.cases]
    try:
        log = read_log(mcap)
        arows, results = run_rows(log)
    except Exception as e:
        return [
            failed_row(c, f"log unreadable: {type(e).__name__}: {e}", run_dir, out)
            for c in lc.cases
        ]
    by_robot = {r["robot"]: (r, res) for r, res in zip(arows, results, strict=True)}
    inproc: dict[str, dict[str, Any]] = {}
    if verify and scenario_file is not None:
        inproc = _inprocess(scenario_file)
    rows = []
    for c in lc.cases:
        if c.robot not in by_robot:
            rows.append(failed_row(c, "robot has no data in the log", run_dir, out))
            continue
        ar, res = by_robot[c.robot]
        ex = res.ref["x"] - res.h["x"]
        ey = res.ref["y"] - res.h["y"]
        rho = np.hypot(ex, ey)
        fin = np.nonzero(np.isfinite(rho))[0]
        row: dict[str, Any] = {**c.ident()}
        for k in METRICS:
            row[k] = ar.get(k, math.nan)
        ctl = c.controller.name
        kx = res.cmd.get(ctl, {}).get("kx", np.array([math.nan]))
        ky = res.cmd.get(ctl, {}).get("ky", np.array([math.nan]))
        counters = {
            k: _last_finite(v)
            for k, v in sorted(res.extra.get(ctl, {}).items())
            if k.startswith("guard_") or k in ("frozen", "projected")
        }
        row.update(
            rho0=float(rho[fin[0]]) if len(fin) else math.nan,
            settle_5cm=ar.get("settle_5cm", math.nan),
            kx_min=float(np.nanmin(kx)) if np.isfinite(kx).any() else math.nan,
            kx_max=float(np.nanmax(kx)) if np.isfinite(kx).any() else math.nan,
            ky_min=float(np.nanmin(ky)) if np.isfinite(ky).any() else math.nan,
            ky_max=float(np.nanmax(ky)) if np.isfinite(ky).any() else math.nan,
            saturated=ar.get("saturated", 0),
            timeouts=ar.get("timeouts", 0),
            late=ar.get("late", 0),
            lost=ar.get("lost", 0),
            rejected=ar.get("rejected", 0),
            counters=";".join(
                f"{k}={int(v) if math.isfinite(v) else v}" for k, v in counters.items()
            ),
            launch=c.launch,
            robot=c.robot,
            log=_rel(mcap, out),
        )
        ip = inproc.get(c.robot)
        if ip is None:
            row["inproc_dev"] = math.nan
        else:
            row["inproc_dev"] = _max_dev(row, ip)
        n_got = int(np.count_nonzero(np.isfinite(res.t)))
        harness = [
            *glob,
            *_robot_failures(oc.failures, c.robot),
            *([f"run cut short ({n_got} of {n_expected} ticks)"] if n_got < n_expected else []),
            *([f"{row['timeouts']} lockstep timeouts"] if row["timeouts"] else []),
            *([f"{row['lost']} messages missing from the log"] if row["lost"] else []),
        ]
        if harness:
            row["status"], row["note"] = "failed", "; ".join(harness)
        else:
            row["status"], row["note"] = classify(row, sw.status)
        notes = [row["note"]] if row["note"] else []
        if isinstance(row["inproc_dev"], float) and row["inproc_dev"] > 1e-6:
            notes.append(f"differs from the in-process run by {row['inproc_dev']:.3g}")
        if oc.retried:
            why = "; ".join(
                f"exit {a['rc']}" + (f": {', '.join(a['failures'])}" if a["failures"] else "")
                for a in oc.retried
            )
            notes.append(f"launch retried ({why}; see {oc.retried[0]['folder']})")
        row["note"] = "; ".join(notes)
        rows.append(row)
    return rows


def _inprocess(scenario_file: Path) -> dict[str, dict[str, Any]]:
    from zentrack.deploy.simulate_cmd import result_metrics, simulate_scenario

    try:
        sc = load_scenario(scenario_file)
        return {m["robot"]: m for m in (result_metrics(r) for r in simulate_scenario(sc))}
    except Exception:
        return {}


def _max_dev(row: dict[str, Any], ip: dict[str, Any]) -> float:
    dev = 0.0
    for k in METRICS:
        a, b = row.get(k), ip.get(k)
        if not isinstance(a, int | float) or not isinstance(b, int | float):
            continue
        fa, fb = math.isfinite(a), math.isfinite(b)
        if fa != fb:
            return math.inf
        if fa:
            dev = max(dev, abs(float(a) - float(b)))
    return dev


# ---------------------------------------------------------------------------------------------
# tables
# ---------------------------------------------------------------------------------------------


def _jsonable(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    return x


def fmt(v: Any) -> str:
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return ""
        if not math.isfinite(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:.4g}"
    return "" if v is None else str(v)


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([_csv_cell(r.get(k)) for k in COLUMNS])


def _csv_cell(v: Any) -> Any:
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return "" if v is None else v


def md_table(rows: list[dict[str, Any]], columns: list[str] | tuple[str, ...]) -> str:
    text_cols = {
        "controller",
        "law",
        "params",
        "trajectory",
        "offset",
        "plant",
        "status",
        "note",
        "counters",
        "launch",
        "robot",
        "log",
    }

    def cell(v: Any) -> str:
        return fmt(v).replace("|", "\\|")

    cols = list(columns)
    cells = [[cell(r.get(c)) for c in cols] for r in rows]
    return markdown(cols, cells, left_in(cols, text_cols))


def status_counts(rows: list[dict[str, Any]]) -> dict[str, int]:
    return {s: sum(1 for r in rows if r["status"] == s) for s in STATUSES}


def render_md(sw: SweepDef, rows: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    counts = status_counts(rows)
    lines = [
        f"# Sweep `{sw.name}`",
        "",
        sw.description or "",
        "",
        f"- grid: {len(sw.controllers)} controllers × {len(sw.trajectories)} trajectories × "
        f"{len(sw.plants)} plants × {len(sw.offsets)} offsets × {len(sw.seeds)} seeds = "
        f"{len(rows)} runs in {meta['launches']} launches ({meta['jobs']} at a time), "
        f"lockstep, {sw.duration:g} s of T = {sw.T:g} s each",
        f"- wall time: {meta['wall_s']:.1f} s on {meta['host']} ({meta['cpu_count']} cores)",
        "- status: " + ", ".join(f"{k} {v}" for k, v in counts.items()),
        f"- in-process check: largest metric difference {fmt(meta.get('inproc_dev_max'))}",
        "",
        "Status: `failed` = the harness did not produce a trustworthy run (no data, a component"
        " failed, lockstep timeouts, messages lost); `diverged` = ρ or a gain not finite, max ρ >"
        f" {sw.status.diverged_max:g} m, or final ρ > ρ(0); `unconverged` = bounded but final ρ >"
        f" {sw.status.unconverged_final:g} m; `ok` otherwise.",
        "",
    ]
    by_ctl: dict[str, dict[str, int]] = {}
    for r in rows:
        d = by_ctl.setdefault(r["controller"], dict.fromkeys(STATUSES, 0))
        d[r["status"]] += 1
    lines += [
        "| controller | " + " | ".join(STATUSES) + " |",
        "|---|" + "---:|" * len(STATUSES),
    ]
    for ctl, d in by_ctl.items():
        lines.append(f"| {ctl} | " + " | ".join(str(d[s]) for s in STATUSES) + " |")
    cols = [
        "run",
        "controller",
        "trajectory",
        "offset",
        "plant",
        "seed",
        "status",
        "iae",
        "rms",
        "max",
        "final",
        "tv_v",
        "tv_w",
        "sat_v",
        "sat_w",
        "kx",
        "ky",
        "inproc_dev",
        "note",
        "log",
        "robot",
    ]
    lines += ["", "## Runs", "", md_table(rows, cols), ""]
    return "\n".join(lines)


def write_outputs(
    sw: SweepDef, rows: list[dict[str, Any]], out: Path, meta: dict[str, Any]
) -> None:
    write_csv(rows, out / "results.csv")
    (out / "results.json").write_text(json.dumps(_jsonable(rows), indent=1) + "\n")
    (out / "results.md").write_text(render_md(sw, rows, meta))
    (out / "sweep.json").write_text(json.dumps(_jsonable(meta), indent=2) + "\n")


def load_results(folder: str | Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The rows and the meta of a finished sweep folder (``None`` numbers become NaN)."""
    folder = Path(folder)
    rows = json.loads((folder / "results.json").read_text())
    meta = json.loads((folder / "sweep.json").read_text())
    for r in rows:
        for k in (*METRICS, *EXTRA_COLUMNS):
            if k in r and r[k] is None and k not in ("counters", "launch", "robot", "log"):
                r[k] = math.nan
    return rows, meta


# ---------------------------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------------------------


@dataclass
class SweepResult:
    rows: list[dict[str, Any]]
    meta: dict[str, Any]
    out: Path
    interrupted: bool = False


def run_sweep(
    sw: SweepDef,
    out: Path,
    jobs: int | None = None,
    progress: bool = True,
    verify: bool = True,
    retries: int = 1,
    source: Path | None = None,
    raw: dict[str, Any] | None = None,
    argv: list[str] | None = None,
) -> SweepResult:
    """Plan, run and analyse a sweep into ``out``; returns the rows and the meta.

    Installs SIGINT/SIGTERM handlers when called from the main thread: an interrupt stops
    every running launch in order (the launcher's own shutdown) and writes what was done."""
    launches = plan(sw)
    check_plan(sw, launches)
    out.mkdir(parents=True, exist_ok=True)
    if source is not None:
        shutil.copyfile(source, out / "sweep.toml")
    elif raw is not None:
        (out / "sweep.toml").write_text(
            "# the sweep definition as run (overrides applied)\n" + to_toml(raw)
        )
    plan_rows = [
        {**c.ident(), "robot": c.robot, "launch": c.launch} for lc in launches for c in lc.cases
    ]
    (out / "plan.json").write_text(json.dumps(plan_rows, indent=1) + "\n")
    jobs = jobs or os.cpu_count() or 1
    prog = Progress(sw.n_runs, len(launches), enabled=progress)
    runner = Runner(sw, launches, out, jobs, prog, retries=retries, verify=verify)
    started = datetime.now().astimezone()
    t0 = time.monotonic()
    old: dict[int, Any] = {}
    interrupted = threading.Event()
    if threading.current_thread() is threading.main_thread():

        def on_signal(signum: int, frame: Any) -> None:
            interrupted.set()
            runner.stop()

        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        runner.run()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        prog.close()
    wall = time.monotonic() - t0
    rows = [r for lc in launches for r in runner.rows.get(lc.id, [])]
    rows.sort(key=lambda r: r["run"])
    devs = [
        r["inproc_dev"]
        for r in rows
        if isinstance(r.get("inproc_dev"), float) and not math.isnan(r["inproc_dev"])
    ]
    from zentrack import __version__

    meta = {
        "name": sw.name,
        "description": sw.description,
        "command": argv,
        "started": started.isoformat(timespec="seconds"),
        "wall_s": wall,
        "jobs": jobs,
        "cpu_count": os.cpu_count(),
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "zentrack_version": __version__,
        "runs": len(rows),
        "launches": len(launches),
        "interrupted": interrupted.is_set(),
        "status": status_counts(rows),
        "inproc_dev_max": max(devs) if devs else None,
        "inproc_checked": len(devs),
        "definition": {
            "duration": sw.duration,
            "T": sw.T,
            "seeds": list(sw.seeds),
            "robots_per_launch": sw.robots_per_launch,
            "lockstep_timeout": sw.lockstep_timeout,
            "status": dataclasses.asdict(sw.status),
            "controllers": [dataclasses.asdict(c) for c in sw.controllers],
            "trajectories": [dataclasses.asdict(v) for v in sw.trajectories],
            "plants": [dataclasses.asdict(v) for v in sw.plants],
            "offsets": [dataclasses.asdict(v) for v in sw.offsets],
            "defaults": sw.defaults,
            "scenario": sw.scenario,
        },
        "launch_stats": [
            dataclasses.asdict(runner.outcomes[lc.id])
            for lc in launches
            if lc.id in runner.outcomes
        ],
    }
    write_outputs(sw, rows, out, meta)
    return SweepResult(rows, meta, out, interrupted.is_set())


def summary_text(res: SweepResult) -> str:
    m = res.meta
    counts = m["status"]
    stats = m["launch_stats"]
    walls = [s["wall_s"] for s in stats if s.get("wall_s")]
    ticks = [s["ticks_s"] for s in stats if s.get("ticks_s")]
    lines = [
        f"zentrack sweep {m['name']}: {m['runs']} runs in {m['launches']} launches, "
        f"{m['jobs']} at a time: {m['wall_s']:.1f} s wall"
        + (" (INTERRUPTED: the rows of unfinished launches are failed)" if res.interrupted else ""),
        "  status: " + ", ".join(f"{k} {v}" for k, v in counts.items()),
    ]
    if walls:
        lines.append(
            f"  per launch: {sum(walls) / len(walls):.1f} s wall on average "
            f"(of which ticking {sum(ticks) / max(1, len(ticks)):.1f} s; the rest is process "
            f"start-up and shutdown)"
        )
    if m.get("inproc_dev_max") is not None:
        lines.append(
            f"  in-process check: {m['inproc_checked']} runs, largest metric difference "
            f"{m['inproc_dev_max']:.3g}"
        )
    bad = [r for r in res.rows if r["status"] in ("diverged", "failed")]
    for r in bad[:12]:
        lines.append(
            f"  {r['status']:9s} {r['controller']} / {r['trajectory']} / {r['offset']} / "
            f"{r['plant']} / seed {r['seed']}: {r['note']}"
        )
    if len(bad) > 12:
        lines.append(f"  … {len(bad) - 12} more diverged/failed rows in results.md")
    lines += [
        f"  table: {res.out / 'results.csv'} (.json, .md)",
        f"  logs:  {res.out / 'launches'}/<launch>/run.mcap",
    ]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="zentrack sweep",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("sweep", help="sweep TOML file, e.g. deploy/sweeps/paper.toml")
    ap.add_argument(
        "--jobs", "-j", type=int, default=None, help="launches at once (default: core count)"
    )
    ap.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="sweep folder (default runs/sweep-<name>-<YYYYmmdd-HHMMSS>/)",
    )
    add_set_flag(ap, "a field of the sweep file", "duration=10 or seeds=[0]")
    ap.add_argument(
        "--no-verify",
        action="store_true",
        help="skip the in-process re-run of each launch (inproc_dev column)",
    )
    ap.add_argument(
        "--retries",
        type=int,
        default=1,
        help="re-run a launch whose launcher exits non-zero (default 1)",
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    ap.add_argument(
        "--plan", action="store_true", help="print the launches and their robots, run nothing"
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    try:
        sw, raw = load_sweep(args.sweep, args.overrides)
        launches = plan(sw)
        check_plan(sw, launches)
    except SweepError as e:
        print(f"zentrack sweep: {e}", file=sys.stderr)
        return 2
    if args.plan:
        buf = io.StringIO()
        print(f"sweep {sw.name}: {sw.n_runs} runs in {len(launches)} launches", file=buf)
        for lc in launches:
            print(
                f"  {lc.id}: seed {lc.seed}, {lc.n} robots: "
                + ", ".join(c.robot for c in lc.cases),
                file=buf,
            )
        print(buf.getvalue(), end="")
        return 0
    out = Path(args.out or f"runs/sweep-{sw.name}-{datetime.now().strftime('%Y%m%d-%H%M%S')}")
    src = None if args.overrides else Path(args.sweep)
    res = run_sweep(
        sw,
        out,
        jobs=args.jobs,
        progress=not args.no_progress,
        verify=not args.no_verify,
        retries=args.retries,
        source=src,
        raw=raw,
        argv=["zentrack", "sweep", *argv],
    )
    print(summary_text(res))
    if res.interrupted:
        return 130
    return 1 if res.meta["status"]["failed"] else 0


__all__ = [
    "COLUMNS",
    "METRICS",
    "STATUSES",
    "Case",
    "Launch",
    "SweepDef",
    "SweepError",
    "Thresholds",
    "classify",
    "load_results",
    "load_sweep",
    "main",
    "parse_sweep",
    "plan",
    "run_sweep",
    "scenario_doc",
    "to_toml",
]
