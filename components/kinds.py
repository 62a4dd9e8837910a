"""Component kinds: a process type as data, and the config every component process is run with.

A **component kind** (:class:`ComponentKind`) is a name, its config type (a frozen
``msgspec.Struct`` with field descriptions), its ``run(config) -> exit status`` and its planner
entry (``plan(scenario, planner)``: adds the processes of that kind a launch starts through
``planner.component(...)``, or None for the kinds deploy/planner.py places itself: the
trajectory, the controllers and the logger belong to the robot groups and the run).  :data:`KINDS` lists the built-in
ones; a package adds one through the ``zentrack.components`` entry point group (as a law or a
backend: control/registry.py).  Adding a kind is one file plus one entry (docs/extending.md
"A new component kind").

Each ``main`` is flags -> config -> ``run(config)``; nothing below ``main`` sees an argparse
Namespace.  A launched child gets its config as ONE argument, ``--config-json JSON`` (the
config as a JSON object: :func:`config_argv`), never re-serialised flags; ``zentrack node
KIND --config-json JSON`` runs any registered kind.  The Zenoh side every config holds is
:class:`~zentrack.components.common.SessionConfig`.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import msgspec

from zentrack.control.config import ConfigError, convert
from zentrack.options import Parser, examples, fail

C = TypeVar("C")

#: the one argument a launched component gets: its config as a JSON object
CONFIG_FLAG = "--config-json"


def default_of(cls: type, name: str) -> Any:
    """A config field's default: the flag that sets it shows the same one (one place)."""
    for f in msgspec.structs.fields(cls):
        if f.name == name:
            return f.default
    raise KeyError(name)


def encode_config(config: Any) -> str:
    """A config as the one JSON argument a launched child gets (``--config-json``)."""
    return msgspec.json.encode(config).decode()


def parse_config(text: str, cls: type[C]) -> C:
    """A config from its JSON, checked (ranges, unknown fields); ``ValueError`` naming the
    field (``--config-json: config.T: must be > 0``)."""
    try:
        doc = msgspec.json.decode(text)
    except msgspec.DecodeError as e:
        raise ValueError(f"{CONFIG_FLAG}: not valid JSON: {e}") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{CONFIG_FLAG}: expected a JSON object")
    try:
        return convert(doc, cls, at="config")
    except (ConfigError, ValueError) as e:
        raise ValueError(f"{CONFIG_FLAG}: {e}") from None


def config_argv(kind: str, config: Any) -> list[str]:
    """A launched child's command line: ``KIND --config-json JSON`` for a built-in kind (its
    own ``zentrack`` command), ``node KIND --config-json JSON`` for a plugin's."""
    head = [kind] if kind in KINDS else ["node", kind]
    return [*head, CONFIG_FLAG, encode_config(config)]


def add_config_json(ap: argparse.ArgumentParser) -> None:
    """``--config-json JSON`` in the help (it is taken before the flags: :func:`config_or_args`)."""
    ap.add_argument(
        CONFIG_FLAG, metavar="JSON", default=None,
        help="the config as one JSON object, alone (as launched)",
    )  # fmt: skip


def decode_config(prog: str, text: str, cls: type[C]) -> C:
    """:func:`parse_config`; a bad config is the one-line error naming the field, exit 2."""
    try:
        return parse_config(text, cls)
    except ValueError as e:
        fail(prog, str(e))


def config_or_args(
    ap: argparse.ArgumentParser, argv: list[str] | None, cls: type[C]
) -> tuple[C | None, argparse.Namespace | None]:
    """``--config-json JSON`` alone: (the config, None); else (None, the parsed flags)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    given = any(a == CONFIG_FLAG or a.startswith(CONFIG_FLAG + "=") for a in argv)
    if not given or {"-h", "--help"} & set(argv):
        return None, ap.parse_args(argv)
    if argv[0].startswith(CONFIG_FLAG + "="):
        argv = [CONFIG_FLAG, argv[0].split("=", 1)[1], *argv[1:]]
    if len(argv) != 2 or argv[0] != CONFIG_FLAG:
        fail(ap.prog, f"{CONFIG_FLAG}: give no other flag (the config holds them all)")
    return decode_config(ap.prog, argv[1], cls), None


# -- the registry ------------------------------------------------------------------------------


@dataclass(frozen=True)
class ComponentKind:
    """A kind of component process.  ``config``: its config type (a frozen msgspec Struct);
    ``run``: ``run(config) -> exit status`` (the process' body: session, nodes, summary);
    ``plan``: its planner entry, ``plan(scenario, planner)``, called once per host planned:
    it adds the processes of this kind a launch starts with ``planner.component(where, kind,
    label, config, robots=…, tokens=…)`` (a child's session: ``planner.session(role)``), or
    None when deploy/planner.py places them itself (trajectory, controller, logger: tied to
    the robot groups and the run)."""

    name: str
    config: type
    run: Callable[[Any], int]
    plan: Callable[[Any, Any], None] | None = None


#: the built-in kinds: name -> "module:attribute" of its :class:`ComponentKind` (imported
#: when asked for: ``zentrack simulate`` never imports Zenoh)
KINDS: dict[str, str] = {
    "trajectory": "zentrack.components.trajectory:KIND",
    "controller": "zentrack.components.controller:KIND",
    "logger": "zentrack.components.logger:KIND",
}

#: the entry point group of a package's component kinds
GROUP = "zentrack.components"


def _load(ref: str) -> Any:
    module, _, attr = ref.partition(":")
    return getattr(importlib.import_module(module), attr)


def kinds() -> dict[str, ComponentKind]:
    """Every component kind: the built-in ones, then the plugins' (``zentrack.components``
    entry points, loaded and checked as the other groups' by control/registry.merged: one
    that does not load, is no ComponentKind or takes a built-in's name is a PluginError)."""
    # here, not at the top: importlib.metadata (control/registry) costs the logger, which
    # imports this module, ~1.7 MB of resident memory (messages/logfile._dist_version)
    from zentrack.control.registry import merged

    builtin = {name: _load(ref) for name, ref in KINDS.items()}
    return merged(GROUP, builtin, ComponentKind, "component kind")


def main(argv: list[str] | None = None) -> int:
    """``zentrack node KIND --config-json JSON``: run one registered component kind."""
    known = kinds()
    ap = Parser(prog="zentrack node", description="Run a registered component kind (built in or a\n"
                "plugin's) from its config, as the launcher does.  Details: docs/extending.md.",
                epilog=examples("zentrack node logger --config-json JSON   # one child, as launched",
                                "zentrack launch deploy/paper_circle.toml --plan --json   # the JSONs"))  # fmt: skip
    ap.add_argument("kind", metavar="KIND", choices=sorted(known),
                    help=f"the component kind: {', '.join(sorted(known))}")  # fmt: skip
    ap.add_argument(CONFIG_FLAG, dest="config_json", required=True, metavar="JSON",
                    help="its config as one JSON object")  # fmt: skip
    args = ap.parse_args(argv)
    kind = known[args.kind]
    return kind.run(decode_config(f"zentrack node {kind.name}", args.config_json, kind.config))


__all__ = [
    "CONFIG_FLAG",
    "KINDS",
    "ComponentKind",
    "add_config_json",
    "config_argv",
    "config_or_args",
    "decode_config",
    "default_of",
    "encode_config",
    "kinds",
    "parse_config",
]  # fmt: skip
