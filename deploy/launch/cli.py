"""``zentrack launch``: the command line of the launcher (deploy/launch/launcher.py runs the run).

Parses the flags, loads and checks the scenario (a run across hosts needs ``--host``, a secure
one also ``--site``), makes the run folder and hands over to :class:`Launcher`.  The run itself
— phases, files, exit status — is described in deploy/launch/launcher.py and docs/runtime.md.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from datetime import datetime
from pathlib import Path

from zentrack.components.kinds import default_of
from zentrack.config.scenario import (
    Scenario,
    ScenarioError,
    add_set_flag,
    load_scenario,
    peer_links,
    pinned,
)
from zentrack.deploy.launch.launcher import Launcher, LaunchOptions
from zentrack.deploy.launch.planner import RunContext, plan, plan_json, plan_table
from zentrack.deploy.launch.runfiles import clear_run, previous_run
from zentrack.deploy.launch.site import SiteError, check_secure_hosts, load_site
from zentrack.options import Parser, add_json, add_out, add_quiet, add_renamed, examples, fail

DESCRIPTION = """\
Start every process of a scenario (a router, the logger, each robot's
trajectory, controllers and robot) and run it to the end, in a run folder
(run.mcap, launch.log, result.json).  Exit 0 when every component ended well,
1 if one failed, 2 for a bad scenario or flag.  Details: docs/runtime.md."""

# ---------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(
        prog="zentrack launch",
        description=DESCRIPTION,
        epilog=examples(
            "zentrack launch deploy/hotswap.toml --lockstep --out runs/hotswap",
            "zentrack launch deploy/sim_circle.toml --realtime --view",
            "zentrack launch deploy/two_hosts.toml --host ws --plan",
        ),
    )
    ap.add_argument("scenario", help="scenario TOML file, e.g. deploy/paper_circle.toml")
    _add_timing(ap)
    _add_run_folder(ap)
    _add_placement(ap)
    _add_bounds(ap)
    _add_output(ap)
    _add_extras(ap)
    return ap


def _add_timing(ap: argparse.ArgumentParser) -> None:
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--realtime", dest="timing", action="store_const", const="realtime",
                      help="10 Hz wall clock (default: the scenario's timing)")  # fmt: skip
    mode.add_argument("--lockstep", dest="timing", action="store_const", const="lockstep",
                      help="the robot is the clock: deterministic, as fast as messages go")  # fmt: skip


def _add_run_folder(ap: argparse.ArgumentParser) -> None:
    add_out(ap, "DIR", "the run folder (default runs/<scenario>-<time>/)")
    ap.add_argument("--force", action="store_true", help="--out holds a run already: replace "
                    "it (its log, records and analysis/ are removed first)")  # fmt: skip
    add_set_flag(ap, "a scenario field", "duration=10")


def _add_placement(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--host", default=None, metavar="NAME", help="a run across machines: which "
                    "of the scenario's [hosts] this machine is")  # fmt: skip
    ap.add_argument("--site", default=None, metavar="DIR", help="--secure across hosts: the "
                    "routers' certificates and secret (zentrack site init)")  # fmt: skip
    ap.add_argument("--port", type=int, default=None,
                    help="the router's port on 127.0.0.1 (default: a free one)")  # fmt: skip
    ap.add_argument("--links", choices=("auto", "router", "peer"), default=None, metavar="KIND",
                    help="peer, router (all through it) or auto (peer in lockstep)")  # fmt: skip


def _add_bounds(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--timeout", type=float, default=None,
                    help="fail the run if the robots are not done after this many seconds")  # fmt: skip
    ap.add_argument("--ready-timeout", type=float,
                    default=default_of(LaunchOptions, "ready_timeout"),
                    help="bound on each wait for components to be alive (s)")  # fmt: skip
    ap.add_argument("--log-level", default=default_of(LaunchOptions, "log_level"),
                    choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                    help="the children's logging level")  # fmt: skip


def _add_output(ap: argparse.ArgumentParser) -> None:
    """What reaches the terminal: a progress line (default), nothing but errors (``--quiet``),
    or also every child's output (``--verbose``); launch.log has everything either way."""
    add_quiet(ap, "errors only, on stderr (all of it is in launch.log)")
    ap.add_argument("--verbose", "-v", action="store_true",
                    help="also the children's output on stdout")  # fmt: skip


def _add_extras(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--secure", action="store_true", help="per-run credentials and a "
                    "default-deny ACL for every process (also: secure = true in the scenario; "
                    "docs/security.md)")  # fmt: skip
    ap.add_argument("--view", type=int, nargs="?", const=8765, default=None, metavar="PORT",
                    help="also start the live view (zentrack view): Foxglove WebSocket on PORT "
                    "(default 8765; docs/live-view.md)")  # fmt: skip
    ap.add_argument("--view-bind", dest="view_host", metavar="ADDR",
                    default=default_of(LaunchOptions, "view_host"),
                    help="the live view's address (default 127.0.0.1; 0.0.0.0: every "
                    "interface)")  # fmt: skip
    add_renamed(ap, "--view-host", "--view-bind ADDR", "view_host")  # the old spelling
    ap.add_argument("--plan", action="store_true", help="print the process graph this host "
                    "would start and exit 0; nothing is started or written")  # fmt: skip
    add_json(ap, "with --plan: the process specs")


def load(args: argparse.Namespace) -> Scenario:
    """The scenario of the run with the flags applied and checked (nothing written yet)."""
    for flag, value in (("--timeout", args.timeout), ("--ready-timeout", args.ready_timeout)):
        if value is not None and not 0 < value < math.inf:
            raise ScenarioError(f"{flag}: must be > 0 s, got {value:g}")
    overrides = list(args.overrides)
    if args.timing:
        overrides.append(f"timing={args.timing}")
    if args.secure:  # one path: the flag is the scenario's field, checked and run as such
        overrides.append("secure=true")
    if args.links:
        overrides.append(f"links={args.links}")
    sc = load_scenario(args.scenario, overrides)
    if sc.hosts and not args.host:
        raise ScenarioError(
            f"--host: the scenario places its components on hosts {sorted(sc.hosts)}; "
            "say which one this machine is"
        )
    if args.host and args.host not in sc.hosts:
        known = sorted(sc.hosts) if sc.hosts else "none: the scenario has no [hosts] table"
        raise ScenarioError(f"--host {args.host}: not a host of the scenario (hosts: {known})")
    if sc.hosts and sc.secure:
        check_secure_hosts(sc)
        if not args.site:
            raise ScenarioError("--site: a secure run across hosts needs the site folder "
                                "(zentrack site init DIR --scenario …, copied to each host)")  # fmt: skip
        try:
            load_site(args.site, sc, args.host)
        except SiteError as e:
            raise ScenarioError(str(e)) from None
    return sc


def prepare(args: argparse.Namespace) -> tuple[Scenario, Path]:
    """The checked scenario and the run folder, made (and emptied with ``--force``)."""
    sc = load(args)
    if args.out:
        run_dir = Path(args.out)
    else:
        run_dir = Path("runs") / f"{sc.name}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    old = previous_run(run_dir)
    if old and not getattr(args, "force", False):
        shown = ", ".join(old[:4]) + (", …" if len(old) > 4 else "")
        raise ScenarioError(
            f"--out {run_dir}: holds a run already ({shown}): give another folder, or --force "
            f"to replace it"
        )
    clear_run(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    return sc, run_dir


def show_plan(args: argparse.Namespace) -> int:
    """``--plan``: the process graph of this host (deploy/launch/planner.py) on stdout.  The router's
    port (unless ``--port``) and the run folder (unless ``--out``) are chosen when a run
    starts: ``PORT``, ``RUN`` and ``LINKS`` (the peer links' folder) stand for them; a
    ``--secure`` run's identities are made then too, so its command lines here lack their
    ``--zenoh-config``."""
    sc = load(args)
    port = str(args.port) if args.port else "PORT"
    ctx = RunContext(
        Path(args.out) if args.out else RunContext.run_dir, f"tcp/127.0.0.1:{port}",
        args.log_level, view=args.view, view_host=args.view_host,
        links="LINKS" if peer_links(sc) else None,
        cpus=(os.cpu_count() or 1) if pinned(sc) else 0,
    )  # fmt: skip
    specs = plan(sc, args.host or "", ctx)
    if args.json:
        sys.stdout.write(plan_json(specs).decode() + "\n")
        return 0
    where = f" (host {args.host})" if args.host else ""
    print(f"scenario {sc.name}{where}, {sc.timing}: {len(specs)} processes; keys under {sc.prefix}/")
    print(plan_table(specs, sc.prefix))
    if peer_links(sc):
        print("links: peer — each robot's processes and the logger link directly (unix sockets "
              "in LINKS); the router for the launcher and tools (--links router: all through it)")
    if sc.secure:
        print("secure: each process also gets its identity's --zenoh-config, made at the start")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.quiet and args.verbose:
        ap.error("--quiet and --verbose: one or the other")
    args.argv = argv
    try:
        if args.json and not args.plan:
            raise ScenarioError("--json: only with --plan (a run writes result.json)")
        if args.plan:
            return show_plan(args)
        sc, run_dir = prepare(args)
    except BrokenPipeError:  # --plan | head: the reader has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no error at exit
        return 0
    except (ScenarioError, OSError) as e:
        fail("zentrack launch", str(e))
    return Launcher(sc, run_dir, launch_options(args), Path(args.scenario)).run()


def launch_options(args: argparse.Namespace) -> LaunchOptions:
    """The launcher's options from launch's flags (here, once: the launcher sees no flags)."""
    return LaunchOptions(
        host=args.host or "", quiet=args.quiet, verbose=args.verbose, log_level=args.log_level,
        view=args.view, view_host=args.view_host, ready_timeout=args.ready_timeout,
        port=args.port, site=args.site, timeout=args.timeout,
        overrides=tuple(args.overrides), argv=tuple(args.argv),
    )  # fmt: skip


__all__ = ["build_parser", "load", "main", "prepare", "show_plan"]
