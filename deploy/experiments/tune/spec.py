"""The tune file, typed: :class:`TuneFile` (its tables) → :class:`TuneDef` (checked, with the
cells of the objective), loaded from TOML with ``--set`` overrides; :class:`TuneError` names
the field."""

from __future__ import annotations

import copy
import typing
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from zentrack.config.scenario import (
    ControllerScenario,
    RobotScenario,
    ScenarioError,
    apply_override,
    load_scenario,
    merge_tables,
    read_toml,
)
from zentrack.control.config import ConfigError, convert
from zentrack.control.laws import get_law, make_params
from zentrack.deploy.experiments.sweep.spec import check_world, robot_fields

Positive = Annotated[float, msgspec.Meta(gt=0)]
NonNegative = Annotated[float, msgspec.Meta(ge=0)]
NonEmpty = msgspec.Meta(min_length=1)
Aggregate = Literal["mean", "worst"]

#: search names that stand for two law parameters tuned as one (kx = ky = k) — unless the law
#: has a parameter of that very name (a plugin's ``k0``), which is then the one searched
ALIASES: dict[str, tuple[str, str]] = {"k": ("kx", "ky"), "k0": ("kx0", "ky0")}


def searched(law: str, key: str) -> tuple[str, ...]:
    """The law parameters the search name ``key`` sets: itself if the law has it, else its
    alias's pair (:data:`ALIASES`), else itself (then refused as unknown)."""
    own = {f.name for f in fields(get_law(law).params_type)}
    return (key,) if key in own else ALIASES.get(key, (key,))


class TuneError(ValueError):
    """A tune file that cannot run; the message names the field."""


@dataclass(frozen=True)
class Dimension:
    """One searched parameter: uniform in [low, high], or log-uniform (``log = true``)."""

    low: float
    high: float
    log: bool = False

    def __post_init__(self) -> None:
        if not self.high > self.low:
            raise ValueError(f"high: must be > low ({self.low:g}), got {self.high!r}")
        if self.log and not self.low > 0:
            raise ValueError(f"low: must be > 0 on a log scale, got {self.low!r}")


@dataclass(frozen=True)
class ControllerTable:
    """The tuned controller: its law, name, and the parameters it keeps fixed."""

    law: str
    name: str = ""
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Penalties:
    """Added to each cell's IAE: ``saturation`` × the fraction of ticks where a velocity limit
    changed the command, ``tv`` × the total variation of the applied command (TV of v + TV of
    ω, analysis/metrics.py)."""

    saturation: NonNegative = 0.0
    tv: NonNegative = 0.0


@dataclass(frozen=True)
class TuneFile:
    """A tune file's tables (the TOML keys are these names)."""

    name: str = "tune"
    description: str = ""
    duration: Positive = 25.0
    T: Positive = 0.1
    seeds: int | Annotated[tuple[int, ...], NonEmpty] = (0,)
    #: how the cells' objectives become the trial's: their mean, or the worst (largest)
    aggregate: Aggregate = "mean"
    #: trials (``--trials``), the sampler's seed (``--seed``)
    trials: Annotated[int, msgspec.Meta(ge=1)] = 50
    seed: int = 0
    #: trials asked of the sampler at a time, evaluated together, told in order
    batch: Annotated[int, msgspec.Meta(ge=1, le=256)] = 4
    controller: ControllerTable | None = None
    search: dict[str, Dimension] = field(default_factory=dict)
    penalties: Penalties = field(default_factory=Penalties)
    #: a robot table merged under every cell (start, safety, a …), as a scenario's [defaults]
    defaults: dict[str, Any] = field(default_factory=dict)
    plants: Annotated[tuple[dict[str, Any], ...], NonEmpty] = ({"label": "nominal"},)
    trajectories: Annotated[tuple[dict[str, Any], ...], NonEmpty] = (
        {"label": "circle", "shape": "circle"},
    )


@dataclass(frozen=True)
class Cell:
    """One run of the objective: a robot (plant, trajectory, start, safety) with no
    controller yet, a seed, and the labels of its plant and trajectory."""

    plant: str
    trajectory: str
    seed: int
    robot: RobotScenario
    T: float
    duration: float


@dataclass(frozen=True)
class TuneDef:
    name: str
    description: str
    law: str
    controller: str
    fixed: dict[str, Any]
    search: dict[str, Dimension]
    aggregate: Aggregate
    penalties: Penalties
    trials: int
    seed: int
    batch: int
    cells: tuple[Cell, ...]

    def law_params(self, values: dict[str, float]) -> dict[str, Any]:
        """The controller's parameters for the searched ``values`` (aliases expanded)."""
        out = dict(self.fixed)
        for k, v in values.items():
            for name in searched(self.law, k):
                out[name] = float(v)
        return out

    def controller_table(self, values: dict[str, float]) -> dict[str, Any]:
        """The controller with these values, as a ``[[controllers]]`` table of a sweep."""
        return {"name": self.controller, "law": self.law, "params": self.law_params(values)}


def _label(table: dict[str, Any], key: str, i: int) -> tuple[str, dict[str, Any]]:
    item = dict(table)
    label = item.pop("label", None)
    item.pop("name", None)
    if label is not None and not isinstance(label, str):
        raise TuneError(f"{key}[{i}].label: expected a string, got {label!r}")
    return label or ",".join(f"{k}={v}" for k, v in item.items()) or f"{key}{i}", item


def _check_search(law: str, fixed: dict[str, Any], search: dict[str, Dimension]) -> None:
    hints = typing.get_type_hints(get_law(law).params_type)  # Annotated[float, …] → float
    numbers = sorted(f.name for f in fields(get_law(law).params_type) if hints[f.name] is float)
    if not search:
        raise TuneError("search: at least one parameter to search ([search.<name>])")
    for key, dim in search.items():
        for name in searched(law, key):
            if name not in numbers:
                known = numbers
                raise TuneError(
                    f"search.{key}: not a number parameter of law {law!r} "
                    f"(its numbers: {known}; k stands for kx = ky, k0 for kx0 = ky0)"
                )
            if name in fixed:
                raise TuneError(f"search.{key}: {name} is also given in controller.params")
        for end in ("low", "high"):
            try:
                make_params(law, {**fixed, **dict.fromkeys(searched(law, key), getattr(dim, end))})
            except ValueError as e:
                raise TuneError(f"search.{key}.{end}: {e}") from None


def parse_tune(doc: dict[str, Any], name: str = "tune") -> TuneDef:
    """Type and check a tune document (a parsed TOML table); the cells are typed with the
    scenario loader (a bad plant fails naming ``plants[1].gain_v`` or
    ``plants[1].events[0].set.gain_v``)."""
    try:
        f = convert({"name": name, **doc}, TuneFile)
    except ConfigError as e:
        raise TuneError(str(e)) from None
    if f.controller is None:
        raise TuneError("controller: missing (a [controller] table with its law)")
    try:
        get_law(f.controller.law)
        make_params(f.controller.law, f.controller.params)
    except ValueError as e:
        raise TuneError(
            f"controller.{'law' if 'unknown control law' in str(e) else 'params'}: {e}"
        ) from None
    _check_search(f.controller.law, f.controller.params, f.search)
    seeds = (f.seeds,) if isinstance(f.seeds, int) else f.seeds
    if len(set(seeds)) != len(seeds):
        raise TuneError(f"seeds: duplicates in {list(seeds)}")
    cname = f.controller.name or f.controller.law
    plants = [_label(p, "plants", i) for i, p in enumerate(f.plants)]
    trajs = [_label(t, "trajectories", i) for i, t in enumerate(f.trajectories)]
    cells: list[Cell] = []
    for key, items in (("plants", plants), ("trajectories", trajs)):
        labels = [lab for lab, _ in items]
        for i, lab in enumerate(labels):
            if labels.index(lab) != i:
                raise TuneError(f"{key}[{i}].label: duplicate label {lab!r}")
    robots: dict[tuple[int, int], RobotScenario] = {}
    for i, (_, plant) in enumerate(plants):
        try:  # a world: backend = "mujoco" with its backend_options (the sweeps' plant axis)
            check_world(f"plants[{i}]", plant)
        except ValueError as e:
            raise TuneError(str(e)) from None
        for j, (_, traj) in enumerate(trajs):
            table = merge_tables(
                copy.deepcopy(f.defaults),
                {
                    "name": "tune",
                    **robot_fields(plant),
                    "trajectory": copy.deepcopy(traj),
                    "controllers": [{"name": cname, "law": f.controller.law}],
                },
            )
            try:
                sc = load_scenario({"T": f.T, "duration": f.duration, "robots": [table]})
            except ScenarioError as e:
                msg = str(e)
                for part, where in (
                    ("plant", f"plants[{i}]"),
                    ("trajectory", f"trajectories[{j}]"),
                ):
                    msg = msg.replace(f"robots[0].{part}", where)
                raise TuneError(msg.replace("robots[0]", "defaults")) from None
            robots[i, j] = replace(sc.robots[0], controllers=())
    for (i, j), robot in robots.items():
        for s in seeds:
            cells.append(Cell(plants[i][0], trajs[j][0], s, robot, f.T, f.duration))
    return TuneDef(
        name=f.name,
        description=f.description,
        law=f.controller.law,
        controller=cname,
        fixed=dict(f.controller.params),
        search=dict(f.search),
        aggregate=f.aggregate,
        penalties=f.penalties,
        trials=f.trials,
        seed=f.seed,
        batch=f.batch,
        cells=tuple(cells),
    )


def load_tune(
    source: str | Path | dict[str, Any], overrides: list[str] | tuple[str, ...] = ()
) -> tuple[TuneDef, dict[str, Any]]:
    """Load a tune file (a TOML path or a parsed table), apply ``--set`` overrides, type it.
    Returns the definition and the raw (overridden) document."""
    if isinstance(source, dict):
        doc = copy.deepcopy(source)
        name = str(doc.get("name", "tune"))
    else:
        path = Path(source)
        doc = read_toml(path, TuneError, "no such tune file")
        name = str(doc.get("name", path.stem))
    for ov in overrides:
        try:
            apply_override(doc, ov)
        except ScenarioError as e:
            raise TuneError(str(e)) from None
    return parse_tune(doc, name), doc


def controller_scenario(td: TuneDef, values: dict[str, float]) -> ControllerScenario:
    return ControllerScenario(td.controller, td.law, td.law_params(values))


__all__ = [
    "ALIASES",
    "Cell",
    "Dimension",
    "Penalties",
    "TuneDef",
    "TuneError",
    "controller_scenario",
    "load_tune",
    "parse_tune",
    "searched",
]
