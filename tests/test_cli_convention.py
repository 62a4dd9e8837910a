"""One CLI convention (zentrack/options.py): every subcommand's parser, walked without running
the command, gives each shared flag one meaning — ``--json`` JSON on stdout, ``--out`` a path
whose metavar names its kind, ``--connect``/``--run`` the live run, one worker flag, one quiet
flag — the live tools take no flag they ignore, and each command's parser errors are one line
on stderr, exit 2.  ``zentrack`` alone is a usage error; an unknown command names the nearest.

The parsers are caught at their ``parse_known_args`` (every ``parse_args`` goes through it), so
nothing a command does after parsing runs: no session, no file, no process.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import itertools
import re
import subprocess
import sys
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from zentrack.deploy import cli
from zentrack.options import Parser

#: commands whose parser is not yet a zentrack.options.Parser (argparse's usage block before
#: the error line), each with why
NOT_YET: dict[str, str] = {}
#: the tools that talk to a live run and the flags they have no use for
LIVE = ("select", "echo", "hz", "top", "view")
IGNORED = ("--timing", "--name", "--robot")
OUT_METAVAR = re.compile(r"^(DIR|[A-Z]+\.[a-z0-9]+)$")
#: a help screen: at most this many rows of this many columns (a line longer than a row takes
#: several); measured with ``COLUMNS=80``
SCREEN_ROWS, SCREEN_COLS = 50, 80
#: commands whose help is longer than a screen, each with why (the list only shrinks)
LONG_HELP: dict[str, str] = {
    "bridge ros2": "the ROS 2 link's 14 flags (topics, message types, QoS, domain, frames): "
    "each is also a [robots.backend_options] field, the way a scenario sets them",
}
#: reST markup and internal paths a help text must not show
MARKUP = re.compile(
    r"``|:[a-z]+:`|`[^`\s][^`]*`_?|^\.\. |\b(components|deploy|analysis|control|messages|physics)"
    r"/[\w/]*\.py\b|\bzentrack\.\w+\.\w+",
    re.M,
)


class _Caught(Exception):
    pass


def _parser_of(cmd: str, monkeypatch: pytest.MonkeyPatch) -> argparse.ArgumentParser:
    """The parser ``zentrack CMD`` builds, caught before it parses anything."""

    def catch(self: argparse.ArgumentParser, *a: Any, **kw: Any) -> Any:
        raise _Caught(self)

    name, _, func = cli.COMMANDS[cmd][0].partition(":")
    main = getattr(importlib.import_module(name), func or "main")
    with monkeypatch.context() as m:
        m.setattr(argparse.ArgumentParser, "parse_known_args", catch)
        with pytest.raises(_Caught) as e:
            main(["--", "x"])  # certify's controller command goes after --
    ap: argparse.ArgumentParser = e.value.args[0]
    return ap


def _parsers(ap: argparse.ArgumentParser) -> Iterator[argparse.ArgumentParser]:
    """A parser and its subcommands' (``bridge ros2``, ``site init``)."""
    yield ap
    for a in ap._actions:
        if isinstance(a, argparse._SubParsersAction):
            for sub in dict.fromkeys(a.choices.values()):
                yield from _parsers(sub)


def _options(ap: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """option string -> action, the hidden aliases included."""
    return {s: a for p in _parsers(ap) for a in p._actions for s in a.option_strings}


@pytest.fixture(scope="module")
def parsers() -> dict[str, argparse.ArgumentParser]:
    with pytest.MonkeyPatch.context() as mp:
        return {cmd: _parser_of(cmd, mp) for cmd in cli.COMMANDS}


def test_every_command_builds_a_one_line_error_parser(parsers) -> None:
    for cmd, ap in parsers.items():
        assert ap.prog.startswith(f"zentrack {cmd}"), (cmd, ap.prog)
        if cmd not in NOT_YET:
            assert all(isinstance(p, Parser) for p in _parsers(ap)), cmd


def test_json_is_json_on_stdout_everywhere(parsers) -> None:
    seen = []
    for cmd, ap in parsers.items():
        a = _options(ap).get("--json")
        if a is None:
            continue
        if a.help == argparse.SUPPRESS:  # export/certify's old --json PATH, now --out
            assert a.dest == "json_out" and "--out" in _options(ap), cmd
            continue
        seen.append(cmd)
        assert isinstance(a, argparse._StoreTrueAction) and a.dest == "json", cmd
    assert {"simulate", "analyze", "echo", "hz", "top"} <= set(seen)


def test_out_is_one_path_naming_its_kind(parsers) -> None:
    seen = []
    for cmd, ap in parsers.items():
        a = _options(ap).get("--out")
        if a is None:
            continue
        seen.append(cmd)
        assert a.dest == "out" and a.nargs is None and a.const is None, cmd
        assert isinstance(a, argparse._StoreAction), cmd
        assert a.metavar and OUT_METAVAR.match(str(a.metavar)), (cmd, a.metavar)
    assert {"export", "certify", "logger", "study", "sweep", "launch"} <= set(seen)


def test_one_worker_flag_and_one_quiet_flag(parsers) -> None:
    workers, quiet = [], []
    for cmd, ap in parsers.items():
        opts = _options(ap)
        for s in ("--workers", "-j", "--jobs", "-w"):
            if s in opts:
                a = opts[s]
                assert (a.dest, a.type, a.nargs) == ("workers", int, None), (cmd, s)
                workers.append(cmd)
        if "-j" in opts:
            assert opts["-j"] is opts["--workers"], cmd
        for s in ("--quiet", "--no-progress"):
            if s in opts:
                assert opts[s].dest == "quiet" and opts[s].nargs == 0, (cmd, s)
                assert isinstance(opts[s], argparse._StoreTrueAction), (cmd, s)
                quiet.append(cmd)
    assert {"sweep", "tune", "study"} <= set(workers)
    assert {"sweep", "tune", "study", "launch"} <= set(quiet)


def test_old_spellings_still_parse(parsers) -> None:
    study = parsers["study"]
    assert study.parse_args(["--jobs", "3", "--no-progress"]) == study.parse_args(
        ["-j", "3", "--quiet"]
    )
    sweep = parsers["sweep"]
    assert sweep.parse_args(["s.toml", "-w", "2"]).workers == 2


def test_connect_and_run_are_the_same_wherever_they_appear(parsers) -> None:
    """… and the live tools take them, and no flag they ignore (--timing, --name, --robot;
    the router no --prefix either); --prefix (the run's keys) they use."""
    connect = {}
    for cmd, ap in parsers.items():
        opts = _options(ap)
        if "--connect" in opts:
            a = opts["--connect"]
            connect[cmd] = (
                tuple(a.option_strings), a.dest, type(a).__name__, a.metavar, tuple(a.default)
            )
        if "--run" in opts:
            a = opts["--run"]
            assert (a.dest, a.type, a.metavar, a.nargs) == ("run", Path, "DIR", None), cmd
    assert set(connect.values()) == {
        (("--connect", "-e"), "connect", "_AppendAction", "ENDPOINT", ())
    }, connect
    for cmd in LIVE:
        opts = _options(parsers[cmd])
        assert cmd in connect and "--run" in opts and "--prefix" in opts, cmd
        for flag in IGNORED:
            if cmd == "view" and flag in ("--name", "--robot"):  # its token; robots it shows
                continue
            visible = flag in opts and opts[flag].help != argparse.SUPPRESS
            assert not visible, (cmd, flag)
    router = _options(parsers["router"])
    assert not {"--prefix", "--timing", "--robot"} & set(router)


def _rows(text: str) -> int:
    return sum(max(1, -(-len(line) // SCREEN_COLS)) for line in text.splitlines())


def test_help_is_plain_text_a_screen_long_with_examples(parsers, monkeypatch) -> None:
    """Each command's --help (and its subcommands'): no reST markup nor module paths, a
    screen long (the long story is in docs/*.md), and examples of the command itself."""
    monkeypatch.setenv("COLUMNS", str(SCREEN_COLS))
    long = {}
    for cmd, ap in parsers.items():
        for p in _parsers(ap):
            text = p.format_help()
            assert not MARKUP.search(text), (p.prog, MARKUP.search(text))
            if _rows(text) > SCREEN_ROWS:
                long[p.prog] = _rows(text)
            assert isinstance(p.formatter_class, type) and issubclass(
                p.formatter_class, argparse.RawDescriptionHelpFormatter
            ), p.prog
            assert p.description and len(p.description.splitlines()) <= 8, p.prog
            wide = [w for w in p.description.splitlines() if len(w) > SCREEN_COLS]
            assert not wide, (p.prog, wide)
        text = ap.format_help()
        assert f"\nexamples:\n  zentrack {cmd}" in text or (
            "\nexamples:\n  " in text and f"zentrack {cmd} " in text.split("\nexamples:\n")[1]
        ), cmd
        assert text.startswith(f"usage: zentrack {cmd}") and text.splitlines()[1] == "", cmd
    assert set(long) == {f"zentrack {c}" for c in LONG_HELP}, long


def test_host_and_port_mean_one_thing_each(parsers, capsys) -> None:
    """``--host NAME``: the scenario's host this machine is; ``--port PORT``: the Zenoh
    router's port on 127.0.0.1; the view's WebSocket is ``--bind ADDR``/``--ws-port PORT``.
    The view's old ``--host``/``--port`` and launch's ``--view-host`` still parse, hidden,
    with a deprecation line."""
    hosts, ports = [], []
    for cmd, ap in parsers.items():
        opts = _options(ap)
        for flag, seen in (("--host", hosts), ("--port", ports)):
            a = opts.get(flag)
            if a is None or a.help == argparse.SUPPRESS:
                continue
            seen.append(cmd)
            if flag == "--host":
                assert a.metavar == "NAME" and "[hosts]" in str(a.help), cmd
            else:
                assert a.type is int and "router" in str(a.help), (cmd, a.help)
                assert "127.0.0.1" in str(a.help), (cmd, a.help)
        for flag in ("--bind", "--ws-port", "--view-bind"):
            assert flag not in opts or cmd in ("view", "launch"), (cmd, flag)
    assert hosts == ["launch"] and set(ports) == {"launch", "certify"}
    view = parsers["view"]
    new = view.parse_args(["--bind", "0.0.0.0", "--ws-port", "9000"])
    assert capsys.readouterr().err == ""
    old = view.parse_args(["--host", "0.0.0.0", "--port", "9000"])
    assert (old.bind, old.ws_port) == (new.bind, new.ws_port) == ("0.0.0.0", 9000)
    assert capsys.readouterr().err.splitlines() == [
        "zentrack view: --host is deprecated: give --bind ADDR",
        "zentrack view: --port is deprecated: give --ws-port PORT",
    ]
    assert view.parse_args([]).ws_port == 8765 and view.parse_args([]).bind == "127.0.0.1"
    launch = parsers["launch"]
    assert launch.parse_args(["s.toml", "--view-host", "0.0.0.0"]).view_host == "0.0.0.0"
    assert "--view-host is deprecated: give --view-bind ADDR" in capsys.readouterr().err
    assert launch.parse_args(["s.toml", "--view-bind", "::1"]).view_host == "::1"


@pytest.mark.parametrize("cmd", sorted(cli.COMMANDS))
def test_a_bad_flag_is_one_line_and_exit_2(cmd, capsys) -> None:
    if cmd in NOT_YET:
        pytest.skip(NOT_YET[cmd])
    with pytest.raises(SystemExit) as e:
        cli.main([cmd, "--no-such-flag"])
    assert e.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1, err
    assert err.startswith(f"zentrack {cmd}"), err


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["echo", "r1/pose", "--timing", "lockstep"], "unrecognized arguments: --timing"),
        (["router", "--prefix", "zt"], "unrecognized arguments: --prefix"),
        (["sweep", "s.toml", "--workers"], "--workers/-j: expected one argument"),
        (["tune", "t.toml", "-j", "0"], "--workers: must be >= 1"),
        (["study", "--only", "physics"], "--only needs --from DIR"),
        (["certify", "--paths", "circle"], "the controller command goes after --"),
        (["certify", "--paths", "square", "--", "x"], "--paths: unknown ['square']"),
        (["export", "run.mcap"], "required: --out"),
        (["bridge"], "required: KIND"),
        (["site"], "required: cmd"),
    ],
)
def test_error_paths_are_one_line_and_exit_2(argv, says, capsys) -> None:
    with pytest.raises(SystemExit) as e:
        rc = cli.main(argv)
        raise SystemExit(rc)
    assert e.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1 and says in err, err


REPO = Path(__file__).resolve().parents[1]
LOG = REPO / "tests/data/wire-v1-legacy.mcap"  # a real zentrack log
SWEEP, TUNE = str(REPO / "deploy/sweeps/paper.toml"), str(REPO / "deploy/tunes/fixed_circle.toml")
#: files whose error paths are still written by hand (``print(…, file=sys.stderr)`` or
#: ``log.error(…)``, then ``return 2``), their owners converting them (issue 25); the list
#: only shrinks
HAND_WRITTEN: dict[str, tuple[int, str]] = {
    "deploy/cli.py": (1, "zentrack alone: the usage, several lines by design, exit 2"),
}


def _hand_written_errors(tree: ast.AST) -> int:
    """Statements ``print(…, file=sys.stderr)`` / ``<log>.error(…)`` followed by ``return 2``."""
    n = 0
    for node in ast.walk(tree):
        for body in (getattr(node, f, None) for f in ("body", "orelse", "finalbody")):
            if not isinstance(body, list):
                continue
            for a, b in itertools.pairwise(body):
                two = isinstance(b, ast.Return) and isinstance(b.value, ast.Constant)
                if not (two and b.value.value == 2 and isinstance(a, ast.Expr)):
                    continue
                call = a.value
                if not isinstance(call, ast.Call):
                    continue
                f = call.func
                printed = isinstance(f, ast.Name) and f.id == "print"
                logged = isinstance(f, ast.Attribute) and f.attr == "error"
                n += printed or logged
    return n


def test_errors_go_through_one_function() -> None:
    """No hand-written ``print(…, file=sys.stderr); return 2`` in the package (outside
    HAND_WRITTEN): an error is :func:`zentrack.options.fail` (one line, exit 2)."""
    with open(REPO / "pyproject.toml", "rb") as f:
        dirs = tomllib.load(f)["tool"]["setuptools"]["package-dir"].values()
    found = {}
    for folder in dirs:
        for path in sorted((REPO / folder).rglob("*.py")):
            n = _hand_written_errors(ast.parse(path.read_text()))
            if n:
                found[str(path.relative_to(REPO))] = n
    assert found == {k: n for k, (n, _) in HAND_WRITTEN.items()}, found


def _error_cases(tmp: Path) -> dict[str, tuple[list[str], str]]:
    """name -> (argv, what the one line says): a missing or unreadable file, an --out of the
    wrong kind, a bad flag value — every error path reachable without a run."""
    afile, adir, log = tmp / "a.txt", tmp / "d.mcap", str(LOG)
    afile.write_text("not a log\n")
    adir.mkdir()
    nope = str(tmp / "nope.mcap")
    f, toml = str(afile), str(tmp / "nope.toml")
    return {
        # no such file, or not what it should be
        "analyze missing": (["analyze", nope], f"no such file or folder {nope}"),
        "analyze not a log": (["analyze", f], f),
        "compare missing": (["compare", log, nope], f"no such file or folder {nope}"),
        "export missing": (["export", nope, "--out", str(tmp / "x.mcap")], "no such file"),
        "replay missing": (["replay", nope], f"no such file or folder {nope}"),
        "identify missing": (["identify", nope], f"no such file or folder {nope}"),
        "recover missing": (["recover", nope, str(tmp / "r.mcap")], "zentrack recover: "),
        "simulate missing": (["simulate", toml], toml),
        "sweep missing": (["sweep", toml], toml),
        "tune missing": (["tune", toml], toml),
        "site missing": (["site", "init", str(tmp / "s"), "--scenario", toml], toml),
        "schema unknown type": (["schema", "Nope"], "unknown message type(s) ['Nope']"),
        # --out of the wrong kind
        "export --out .json": (["export", log, "--out", str(tmp / "x.json")], "not a .mcap file"),
        "export --out folder": (["export", log, "--out", str(adir)], "not a .mcap file"),
        "identify --out .txt": (["identify", log, "--out", f], "not a .toml file"),
        "study --out .txt": (["study", "--out", f], "not a .md file"),
        "certify --out .md": (["certify", "--out", str(tmp / "r.md"), "--", "x"], "not a .json"),
        "analyze --out file": (["analyze", log, "--out", f], "a file, not a folder"),
        "compare --out file": (["compare", log, log, "--out", f], "a file, not a folder"),
        "replay --out file": (["replay", log, "--out", f], "a file, not a folder"),
        "sweep --out file": (["sweep", SWEEP, "--out", f], "a file, not a folder"),
        "tune --out file": (["tune", TUNE, "--out", f], "a file, not a folder"),
        "demo --out file": (["demo", "--out", f], "a file, not a folder"),
        # a bad flag value
        "hz --window": (["hz", "r1/pose", "--window", "1"], "--window must be >= 2"),
        "top --interval": (["top", "--interval", "0"], "--interval must be > 0"),
        "echo --duration": (["echo", "r1/pose", "--duration", "-1"], "--duration: must be >= 0"),
        "echo bad key": (["echo", "r1/nope"], "zentrack echo: "),
        "select --timeout": (["select", "r1", "a", "--timeout", "0"], "--timeout: must be > 0 s"),
        "select bad name": (["select", "r1", "a/b"], "controller name"),
        "compare one log": (["compare", log], "give at least two logs"),
        "compare --metrics": (["compare", log, log, "--metrics", "nope"], "unknown metric(s)"),
        "identify --max-delay": (["identify", log, "--max-delay", "-2"], "zentrack identify: "),
        "replay --param": (["replay", log, "--param", "bogus"], "zentrack replay: "),
        "sweep --retries": (["sweep", SWEEP, "--retries", "-1"], "--retries: must be >= 0"),
        "sweep --cross-check": (["sweep", SWEEP, "--cross-check", "2"], "a fraction in [0, 1]"),
        "sweep --resume --out": (
            ["sweep", SWEEP, "--resume", str(tmp / "a"), "--out", str(tmp / "b")],
            "--resume DIR is the sweep's folder",
        ),
        "tune --trials": (["tune", TUNE, "--trials", "0"], "--trials: must be >= 1"),
        "router --mode": (["router", "--mode", "peer"], "a router runs in router mode"),
        "view --robot": (["view", "--robot", "a b", "-e", "tcp/127.0.0.1:9"], "zentrack view: "),
        "view --scenario": (
            ["view", "--scenario", toml, "-e", "tcp/127.0.0.1:9"], f"--scenario {toml}"
        ),
        "view --ws-port": (["view", "--ws-port", "x"], "--ws-port: invalid int value: 'x'"),
    }


def test_every_reachable_error_path_is_one_line_and_exit_2(tmp_path, capsys) -> None:
    """Each case through ``zentrack.deploy.cli.main`` in process: exit 2, nothing on stdout,
    exactly one line on stderr saying what was wrong (its command's name first)."""
    failures = []
    for name, (argv, says) in _error_cases(tmp_path).items():
        try:
            rc = cli.main(argv)
        except SystemExit as e:
            rc = e.code
        out, err = capsys.readouterr()
        ok = rc == 2 and out == "" and len(err.splitlines()) == 1 and says in err
        if not (ok and err.startswith(f"zentrack {argv[0]}: ")):
            failures.append(f"{name}: exit {rc}, stdout {out[-300:]!r}, stderr {err[-600:]!r}")
    assert not failures, "\n".join(failures)


def _zentrack(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "zentrack", *argv], capture_output=True, text=True, timeout=60
    )


def test_zentrack_alone_is_the_usage_and_exit_2() -> None:
    r = _zentrack()
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.startswith("usage: zentrack <command>") and "simulate" in r.stderr
    ok = _zentrack("--help")  # asked for: stdout, exit 0
    assert ok.returncode == 0 and ok.stdout.startswith("usage: zentrack <command>")


@pytest.mark.parametrize(
    ("typo", "says"),
    [("simulat", "did you mean 'simulate'?"), ("xyzzy", "zentrack --help lists them")],
)
def test_an_unknown_command_suggests_the_nearest(typo, says) -> None:
    r = _zentrack(typo)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == f"zentrack: unknown command {typo!r} ({says})\n"
