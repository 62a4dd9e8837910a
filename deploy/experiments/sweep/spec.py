"""The sweep file, typed: :class:`SweepDef` and its axes, loaded from TOML (with ``base = …``
inheritance and ``--set`` overrides) and checked field by field (:class:`SweepError` names the
field).  What a sweep file holds is the package doc (``zentrack sweep --help``)."""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, TypeVar

import msgspec

from zentrack.config.backends import backends
from zentrack.config.scenario import ScenarioError, apply_override, merge_tables, read_toml
from zentrack.control.config import ConfigError, convert

_SLUG = re.compile(r"[^A-Za-z0-9_-]+")
_NAME_OK = re.compile(r"^[A-Za-z0-9_-]+$")
_T = TypeVar("_T")

#: what the sweep sets itself in each launch's scenario
OWN_SCENARIO_FIELDS = ("robots", "seed", "timing", "duration", "T", "name")
#: the keys of a ``[[plants]]`` entry that make it a world: the robot's backend (one that
#: steps its own plant, e.g. ``mujoco``) and its ``backend_options``; the entry's other keys
#: are the analytic plant's fields (``[robots.plant]``)
WORLD_KEYS = ("backend", "backend_options")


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


# ---------------------------------------------------------------------------------------------
# the file's tables, typed (msgspec, control/config.py: the keys are the TOML keys)
# ---------------------------------------------------------------------------------------------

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
    """A sweep file's tables, typed; :func:`parse_sweep` makes the :class:`SweepDef` of it."""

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


def robot_fields(fields: dict[str, Any]) -> dict[str, Any]:
    """The robot-table part of a plant variant (of a sweep or a tune): ``plant`` (its analytic
    fields) and, for a world, ``backend`` and ``backend_options``."""
    out = {k: copy.deepcopy(fields[k]) for k in WORLD_KEYS if k in fields}
    out["plant"] = {k: copy.deepcopy(v) for k, v in fields.items() if k not in WORLD_KEYS}
    return out


def check_world(key: str, fields: dict[str, Any]) -> None:
    """A plant variant naming a world (``backend = "mujoco"``, ``backend_options = {…}``):
    a backend that steps its own plant, options it accepts, no analytic plant fields beside.
    Raises ``ValueError`` naming the field under ``key`` (``plants[2].backend_options.slope``)."""
    if "backend" not in fields:
        if "backend_options" in fields:
            raise ValueError(f"{key}.backend_options: given without a backend")
        return
    name = fields["backend"]
    known = backends()
    if not isinstance(name, str) or name not in known:
        raise ValueError(f"{key}.backend: one of {tuple(sorted(known))}, got {name!r}")
    if not known[name].steppable:
        raise ValueError(f"{key}.backend: {name!r} drives a real robot; a sweep needs lockstep")
    if name == "sim" and "backend_options" in fields:
        raise ValueError(f"{key}.backend_options: the sim backend has none (its plant's fields)")
    opts = fields.get("backend_options", {})
    if not isinstance(opts, dict):
        raise ValueError(f"{key}.backend_options: expected a table, got {opts!r}")
    if name != "sim":
        extra = sorted(k for k in fields if k not in WORLD_KEYS)
        if extra:
            raise ValueError(
                f"{key}.{extra[0]}: the {name!r} backend steps its own plant "
                "(backend_options); the analytic plant's fields have no effect there"
            )
        try:
            known[name].options(opts)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{key}.backend_options.{e}") from None


def _controllers(items: tuple[ControllerItem, ...] | None) -> tuple[ControllerVariant, ...]:
    if items is None:
        raise SweepError("controllers: at least one [[controllers]] table is needed")
    out = []
    for c in items:
        label = c.label or _label_of(c.law, c.params)
        out.append(ControllerVariant(label, c.name or slug(label), c.law, copy.deepcopy(c.params)))
    _names("controllers", [c.label for c in out], [c.name for c in out])
    return tuple(out)


def _plants(items: tuple[dict[str, Any], ...]) -> tuple[Variant, ...]:
    out = _variants("plants", items)
    for i, v in enumerate(out):
        try:
            check_world(f"plants[{i}]", v.fields)
        except ValueError as e:
            raise SweepError(str(e)) from None
    return out


# ---------------------------------------------------------------------------------------------
# parse and load
# ---------------------------------------------------------------------------------------------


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
        plants=_plants(f.plants),
        offsets=_variants("offsets", f.offsets, OffsetItem),
    )


def deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` on ``base`` (tables merged, anything else replaced), sharing nothing with
    either: the scenario loader's merge, copied."""
    return copy.deepcopy(merge_tables(base, over))


def _read_doc(path: Path, seen: tuple[Path, ...]) -> dict[str, Any]:
    doc = read_toml(path, SweepError, "no such sweep file")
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
    return deep_merge(bdoc, doc)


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


__all__ = [
    "OWN_SCENARIO_FIELDS",
    "WORLD_KEYS",
    "ControllerVariant",
    "SweepDef",
    "SweepError",
    "Thresholds",
    "Variant",
    "check_world",
    "deep_merge",
    "load_sweep",
    "parse_sweep",
    "robot_fields",
    "slug",
]
