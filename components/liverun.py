"""The live tools' link to a launched run (``select``, ``echo``, ``hz``, ``top``, ``view``).

A launch records its router's endpoint in its run folder (``router.json``, written by the
launcher once the router is ready: deploy/launch/runfiles.py).  ``--run DIR`` connects there; inside
a run folder (the current directory holds ``router.json``) that is the default; ``--connect``
always wins.  With none of them (and no ``--listen``/``--zenoh-config``/``--scouting``) there
is nothing to connect to: an error, not a session that hears nothing.

Readiness probe: the session's own link to the endpoints it connects to.  A client session
opens only once its router has accepted it (``zenoh.open`` fails otherwise); then
``session.info`` must list at least one router or peer it is linked to (a peer session's links
come up in the background: waited for up to :data:`PROBE_S`).  No link: "nothing reachable at
ENDPOINT", one line, exit 2.  (A session that only listens or scouts waits for others: not
probed.)  (A
liveliness query for the run's tokens would refuse a bare router — ``echo`` against a router
with only a test publisher is a use — so the probe asks for the link, not for components.)
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import zenoh

from zentrack.components.common import add_common_args, zenoh_config
from zentrack.options import add_run, fail

#: the run folder's record of its router (``{"endpoint", "listen", "secure"}``)
RUN_ROUTER = "router.json"
#: how long a peer session may take to bring up a link before nothing counts as reachable
PROBE_S = 3.0


def add_live_args(ap: argparse.ArgumentParser, name: bool = False) -> None:
    """The flags of a tool that talks to a live run (``select``, ``echo``, ``hz``, ``top``,
    ``view``): ``--connect ENDPOINT``/``--run DIR`` and the transport, ``--prefix``,
    ``--log-level``; ``name``: a ``--name`` (the view's, for its liveliness and logs).  No
    ``--timing`` and no ``--robot``: a live tool follows the run's clock, and names its robots
    (if any) itself."""
    add_common_args(ap, robot=False, name=name, timing=False)
    add_run(ap)


def read_router(run: Path) -> dict[str, Any] | None:
    """A run folder's router record (None: none there, or not readable as one)."""
    try:
        doc = json.loads((run / RUN_ROUTER).read_text())
    except (OSError, ValueError):
        return None
    ok = isinstance(doc, dict) and isinstance(doc.get("endpoint"), str) and doc["endpoint"]
    return doc if ok else None


def resolve_run(args: argparse.Namespace, prog: str) -> dict[str, Any] | None:
    """Point ``args`` at the run: ``--run DIR``'s (or the current folder's) router endpoint
    into ``args.connect`` unless ``--connect`` is given (``args.run`` set to the folder
    found).  Exits 2 with one line for a ``--run`` folder without a router record and for
    nothing to connect to at all.  Returns the record used (None: ``--connect`` won)."""
    run: Path | None = getattr(args, "run", None)
    if run is None and not args.connect and (Path.cwd() / RUN_ROUTER).is_file():
        run = args.run = Path.cwd()
    rec = read_router(run) if run is not None else None
    if run is not None and rec is None and not args.connect:
        fail(prog, f"--run {run}: no {RUN_ROUTER} (not the folder of a zentrack launch)")
    if args.connect:
        return None
    if rec is not None:
        args.connect = [rec["endpoint"]]
        return rec
    if not (args.listen or args.zenoh_config or args.scouting):
        fail(
            prog,
            "nothing to connect to: give --connect ENDPOINT or --run DIR (or run it in a "
            "launch's run folder)",
        )
    return None


def _linked(session: zenoh.Session) -> bool:
    info = session.info
    return bool(list(info.routers_zid()) or list(info.peers_zid()))


@contextlib.contextmanager
def open_live(args: argparse.Namespace, prog: str) -> Iterator[zenoh.Session]:
    """:func:`resolve_run` (again: a no-op once done), then the session, probed (module doc):
    exit 2 with "nothing reachable at ENDPOINT" when it links to nothing.  Always closed."""
    resolve_run(args, prog)
    where = ", ".join(args.connect or args.listen) or "(scouting only)"
    run = getattr(args, "run", None)
    rec = read_router(run) if run is not None else None
    hint = ""
    if rec is not None and run is not None:
        hint = f"; the run in {run} is over?"
        with contextlib.suppress(OSError, ValueError, AttributeError):
            status = json.loads((run / "result.json").read_text()).get("status")
            if status:
                hint = f"; the run in {run} is {status}"
        if rec.get("secure") and not args.zenoh_config:
            hint += "; a secure run: give --zenoh-config with a client config"
    try:
        session = zenoh.open(zenoh_config(args))
    except zenoh.ZError as e:
        reason = str(e).split(" at /")[0].strip()
        fail(prog, f"nothing reachable at {where} ({reason}{hint})")
    try:
        deadline = time.monotonic() + PROBE_S
        while args.connect and not _linked(session):
            if time.monotonic() >= deadline:
                fail(prog, f"nothing reachable at {where} (no router or peer linked{hint})")
            time.sleep(0.05)  # a peer's links come up in Zenoh's threads: poll, bounded
        yield session
    finally:
        with contextlib.suppress(Exception):
            session.close()


__all__ = ["PROBE_S", "RUN_ROUTER", "add_live_args", "open_live", "read_router", "resolve_run"]
