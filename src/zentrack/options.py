"""The one CLI convention: the parser every ``zentrack`` command builds and the flags they share.

One module of argparse helpers (argparse, not a CLI library: every command is already an
argparse ``main(argv)``, the launcher and the tests call those with argv lists, and a second
library would mean two conventions until each of 26 commands moved).  It sits on the floor
below every other (stdlib only), so messages, analysis, components and deploy all use it.

A flag means one thing wherever it appears (tests/test_cli_convention.py walks every parser):

- ``--json``: JSON on stdout instead of the text (never a file);
- ``--out``: where the output goes, its metavar saying what it is (``DIR`` or ``FILE.ext``);
- ``--connect ENDPOINT`` / ``--run DIR``: the live run (a Zenoh endpoint / a launch's folder);
- ``--workers/-j N``: processes at once (``-w`` and ``--jobs`` still parse, hidden);
- ``--quiet/-q``: no progress on stderr (``--no-progress`` still parses, hidden);
- ``--host NAME``: which of the scenario's ``[hosts]`` this machine is (``launch``);
- ``--port PORT``: the Zenoh router's port on 127.0.0.1 (``launch``, ``certify``); the live
  view's WebSocket is ``--ws-port PORT`` on ``--bind ADDR`` (its old ``--port``/``--host``
  still parse, hidden, with a deprecation line: :func:`add_renamed`).

Help is plain text a screen long: a short description, the options, an ``examples:`` epilog
(:func:`examples`); the long story is in docs/*.md.

Errors are one line on stderr and exit 2 (:func:`fail`); the parser's own (an unknown flag, a
missing argument, a bad value) too (:class:`Parser`), with no usage block before it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, NoReturn


def fail(prog: str, why: str) -> NoReturn:
    """A command's error: one line ``PROG: WHY`` on stderr, exit 2."""
    print(f"{prog}: {why}", file=sys.stderr)
    raise SystemExit(2)


def existing(prog: str, path: str | Path) -> Path:
    """``path`` (a file or a folder) as a Path; not there: :func:`fail` ("no such file or
    folder PATH")."""
    p = Path(path)
    if not p.exists():
        fail(prog, f"no such file or folder {p}")
    return p


class Help(argparse.RawDescriptionHelpFormatter):
    """The help of every command: the description's and epilog's lines as written (plain
    text, :func:`examples`), a one-line usage (``PROG [options] REQUIRED… POSITIONAL…``: the
    options are listed below it anyway)."""


    def add_usage(self, usage: Any, actions: Any, groups: Any, prefix: Any = None) -> None:
        if usage is None:
            parts = ["%(prog)s"]
            if any(a.option_strings and not a.required for a in actions):
                parts.append("[options]")
            for a in actions:
                if a.option_strings and a.required:
                    metavar = self._get_default_metavar_for_optional(a)
                    parts.append(f"{a.option_strings[0]} {self._format_args(a, metavar)}")
            for a in actions:
                if not a.option_strings and a.help is not argparse.SUPPRESS:
                    metavar = self._get_default_metavar_for_positional(a)
                    parts.append(self._format_args(a, metavar))
            usage = " ".join(parts)
        super().add_usage(usage, actions, groups, prefix)


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (``PROG: MESSAGE (PROG --help)``),
    exit 2, and whose help is :class:`Help`'s.  Subcommands' parsers are of this class too
    (argparse's ``parser_class``)."""

    def __init__(self, *a: Any, **kw: Any) -> None:
        kw.setdefault("formatter_class", Help)
        super().__init__(*a, **kw)

    def error(self, message: str) -> NoReturn:
        fail(self.prog, f"{message} ({self.prog} --help)")


def examples(*lines: str) -> str:
    """A command's help epilog: ``examples:`` and one command line each, indented."""
    return "\n".join(["examples:", *(f"  {line}" for line in lines)])


def parser(prog: str, doc: str | None = None, **kw: Any) -> Parser:
    """The parser of ``zentrack PROG``: ``doc``'s first paragraph is the description."""
    description = doc.strip().split("\n\n")[0] if doc else None
    return Parser(prog=f"zentrack {prog}", description=description, **kw)


def add_json(ap: argparse.ArgumentParser, what: str = "the result") -> None:
    ap.add_argument("--json", action="store_true", help=f"print {what} as JSON on stdout")


def add_out(
    ap: argparse.ArgumentParser, metavar: str, help: str, *, default: Any = None, **kw: Any
) -> None:
    """``--out``; ``metavar`` names the kind: ``DIR`` (a folder) or ``FILE.ext``/``NAME.ext``,
    and a path of the other kind is refused (:func:`out_kind`: a parser error, one line)."""
    kind = "a folder" if metavar == "DIR" else f"a {Path(metavar).suffix} file"
    ap.add_argument(
        "--out", default=default, metavar=metavar, type=out_kind(metavar),
        help=f"{help} ({kind})", **kw,
    )  # fmt: skip


def out_kind(metavar: str) -> Any:
    """The ``type`` of an ``--out METAVAR``: the path as given (a str) when it can be that
    kind — ``DIR``: not an existing file; ``FILE.ext``: ending ``.ext`` and not a folder."""
    suffix = "" if metavar == "DIR" else Path(metavar).suffix

    def check(value: str) -> str:
        p = Path(value)
        if not suffix and p.exists() and not p.is_dir():
            raise argparse.ArgumentTypeError(f"{value}: a file, not a folder (--out is a folder)")
        if suffix and (p.suffix != suffix or p.is_dir()):
            raise argparse.ArgumentTypeError(f"{value}: not a {suffix} file")
        return value

    check.__name__ = "DIR" if not suffix else f"{suffix} file"
    return check


def add_json_out_alias(ap: argparse.ArgumentParser) -> None:
    """The old ``--json PATH`` of ``export``/``certify`` (now ``--out``): hidden, still parsed;
    :func:`out_or_alias` takes it with a deprecation line."""
    ap.add_argument("--json", dest="json_out", default=None, help=argparse.SUPPRESS)


def out_or_alias(args: argparse.Namespace, prog: str) -> Any:
    """``--out``, or the deprecated ``--json PATH`` (one line on stderr saying so)."""
    if args.json_out is None:
        return args.out
    print(f"{prog}: --json PATH is deprecated: give --out PATH", file=sys.stderr)
    return args.out if args.out is not None else args.json_out


def add_connect(ap: argparse.ArgumentParser | Any) -> None:
    """``--connect/-e ENDPOINT`` (repeatable): a Zenoh endpoint to connect to."""
    ap.add_argument(
        "--connect",
        "-e",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="connect to ENDPOINT (repeatable; e.g. tcp/127.0.0.1:7447)",
    )


def add_run(ap: argparse.ArgumentParser) -> None:
    """``--run DIR``: a launch's run folder, whose router the command connects to."""
    ap.add_argument(
        "--run",
        type=Path,
        default=None,
        metavar="DIR",
        help="a launch's run folder: connect to its router (its router.json; default: the "
        "current folder, when it is one; --connect wins)",
    )


class _Renamed(argparse.Action):
    """A flag's old spelling: sets the new one's ``dest`` and says, one line on stderr, that
    it is deprecated (help hidden)."""

    def __init__(self, option_strings: list[str], dest: str, new: str = "", **kw: Any) -> None:
        self.new = new
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, **kw)

    def __call__(self, ap: argparse.ArgumentParser, ns: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:  # fmt: skip
        print(f"{ap.prog}: {option_string} is deprecated: give {self.new}", file=sys.stderr)
        setattr(ns, self.dest, values)


def add_renamed(ap: argparse.ArgumentParser, old: str, new: str, dest: str, **kw: Any) -> None:
    """``old`` still parses into ``dest`` (the flag ``new``'s), hidden, with a deprecation line."""
    ap.add_argument(old, dest=dest, action=_Renamed, new=new, default=argparse.SUPPRESS, **kw)


def add_workers(ap: argparse.ArgumentParser, help: str) -> None:
    """``--workers/-j N`` (dest ``workers``); the old spellings ``-w`` (sweep) and ``--jobs``
    (study) still parse, hidden."""
    ap.add_argument("--workers", "-j", type=int, default=None, metavar="N", help=help)
    ap.add_argument("--jobs", "-w", dest="workers", type=int, help=argparse.SUPPRESS)


def add_quiet(ap: argparse.ArgumentParser, help: str = "no progress on stderr") -> None:
    """``--quiet/-q`` (dest ``quiet``); the old ``--no-progress`` still parses, hidden."""
    ap.add_argument("--quiet", "-q", action="store_true", help=help)
    ap.add_argument("--no-progress", dest="quiet", action="store_true", help=argparse.SUPPRESS)
