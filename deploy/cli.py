"""The ``zentrack`` command: one console script, one subcommand per job or component.

Each subcommand lives in its own module exposing ``main(argv) -> int`` (or names its function:
``module:function``, several commands sharing one module); this module only dispatches
(lazily, so ``zentrack simulate`` never imports Zenoh).

Two guards around every command, here once rather than in each: a broken plugin (an entry
point that does not load or is not what its group takes: control/registry.py) is the
command's one-line error, exit 2, whichever command read it; and a reader that went away
(``zentrack … | head -1``) ends the command quietly, exit 141 — what the shell reports for a
filter killed by SIGPIPE (``seq 1e9 | head -1``), so ``set -o pipefail`` sees zentrack as any
other filter and 1 keeps meaning "the run failed".  The command's own ``finally`` blocks
(sessions, files, children) have run by then: it unwinds, it is not killed.
"""

from __future__ import annotations

import difflib
import importlib
import os
import select
import signal
import sys

from zentrack import __version__
from zentrack.control.registry import PluginError
from zentrack.options import fail

#: subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": (
        "zentrack.deploy.experiments.simulate_cmd",
        "run a scenario in process (no Zenoh) and print metrics",
    ),
    "launch": ("zentrack.deploy.launch.cli", "start every process of a scenario and run it"),
    "site": ("zentrack.deploy.launch.site", "credentials for a secure run across machines (routers' TLS)"),
    "demo": ("zentrack.deploy.experiments.demo", "the main job: paper comparison end to end, log + figures"),
    "select": ("zentrack.deploy.tools.select_cmd", "hot swap: select a robot's controller by key"),
    "trajectory": ("zentrack.components.trajectory", "trajectory generator process"),
    "controller": ("zentrack.components.controller", "controller process (any registered law)"),
    "sim": ("zentrack.components.sim", "robot simulator process (model, safety layer, selection)"),
    "bridge": ("zentrack.components.bridge", "robot bridge process (ROS 2), drop-in for sim"),
    "logger": ("zentrack.components.logger", "MCAP logger process"),
    "node": ("zentrack.components.kinds", "run a registered component kind from its config"),
    "view": ("zentrack.components.view", "live view of a run in Foxglove (WebSocket server)"),
    "router": ("zentrack.components.router", "a Zenoh router process (loopback, scouting off)"),
    "analyze": ("zentrack.analysis.cli", "metrics table, paper figures and report from a log"),
    "compare": ("zentrack.analysis.compare", "metrics of several logs side by side"),
    "replay": ("zentrack.deploy.tools.replay_cmd", "replay a log through a law: diff, what-if, re-sim"),
    "identify": ("zentrack.deploy.tools.identify_cmd", "identify a robot's plant from a log (TOML)"),
    "export": ("zentrack.analysis.export", "rewrite a log as JSON-encoded MCAP (Foxglove)"),
    "recover": ("zentrack.analysis.recover", "recover a log cut short (e.g. after SIGKILL)"),
    "sweep": ("zentrack.deploy.experiments.sweep", "run a grid of scenarios in lockstep, one table"),
    "tune": ("zentrack.deploy.experiments.tune", "search controller parameters (Optuna) for an objective"),
    "study": ("zentrack.deploy.experiments.study", "regenerate docs/reproduction.md from sweeps it runs"),
    "certify": (
        "zentrack.deploy.tools.certify",
        "conformance kit: check a controller command over the wire",
    ),
    "schema": ("zentrack.messages.schema_cmd", "print the wire contract's JSON Schemas"),
    "echo": ("zentrack.deploy.tools.introspect:echo_main", "print a key's messages, decoded (--json)"),
    "hz": (
        "zentrack.deploy.tools.introspect:hz_main",
        "a key's rate (wall clock) and period from its messages' stamps",
    ),
    "top": (
        "zentrack.deploy.tools.introspect:top_main",
        "a live run per component: alive, rates, latency, events, CPU/RSS, restarts",
    ),
}


def usage() -> str:
    width = max(len(c) for c in COMMANDS)
    lines = ["usage: zentrack <command> [options]", "", "commands:"]
    lines += [f"  {c.ljust(width)}  {h}" for c, (_, h) in COMMANDS.items()]
    lines += ["", "zentrack <command> --help for a command's options"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        rc = dispatch(argv)
        sys.stdout.flush()  # here, not at exit: a closed pipe is then caught below
        return rc
    except PluginError as e:
        fail(f"zentrack {argv[0]}", str(e))
    except BrokenPipeError:
        if not _stdout_closed():  # another pipe (a child's, a socket): a real error
            raise
        # nothing more can be written: the interpreter's final flush goes to /dev/null
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE


def _stdout_closed() -> bool:
    """Has stdout's reader gone away (a pipe's write end polls POLLERR then)?"""
    try:
        poll = select.poll()
        poll.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poll.poll(0))
    except (OSError, ValueError, AttributeError):  # not a file (redirected in process)
        return False


def dispatch(argv: list[str]) -> int:
    """``zentrack ARGV``: the command's exit status (:func:`main` adds the two guards)."""
    if not argv:  # no command: the usage, as an error (exit 2, like any other bad command line)
        print(usage(), file=sys.stderr)
        return 2
    if argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    if argv[0] == "--version":
        print(f"zentrack {__version__}")
        return 0
    cmd, rest = argv[0], argv[1:]
    if cmd not in COMMANDS:
        near = difflib.get_close_matches(cmd, COMMANDS, n=1)
        hint = f"did you mean {near[0]!r}?" if near else "zentrack --help lists them"
        fail("zentrack", f"unknown command {cmd!r} ({hint})")
    name, _, func = COMMANDS[cmd][0].partition(":")
    try:
        module = importlib.import_module(name)
    except ModuleNotFoundError as e:
        fail(f"zentrack {cmd}", f"not available in this install ({e})")
    return int(getattr(module, func or "main")(rest) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
