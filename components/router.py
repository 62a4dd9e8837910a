"""``zentrack router --listen tcp/127.0.0.1:7447``: a Zenoh router in its own process.

It takes the common flags (``--listen`` defaults to ``tcp/127.0.0.1:7447``; ``--connect`` links
it to other routers; ``--zenoh-config`` for e.g. TLS or access control).  Multicast scouting is
off unless ``--scouting``; a lost link to a router it dials is retried as every session's
(components/common.py ``CONNECT_RETRY``).  Once the router is open it prints one line
``ZENTRACK_READY router <zid> <endpoint> …`` on stdout (the launcher and the tests wait for
it); it closes on SIGINT/SIGTERM and exits 0.
"""

from __future__ import annotations

import contextlib
import sys

import zenoh

from zentrack.components.common import (
    StopSignal,
    add_common_args,
    print_summary,
    setup_logging,
    zenoh_config,
)
from zentrack.options import Parser, examples, fail

READY_TAG = "ZENTRACK_READY"
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


DESCRIPTION = """\
A Zenoh router in its own process: --listen (default tcp/127.0.0.1:7447),
--connect to link it to other routers, --zenoh-config for TLS or access
control; scouting off unless --scouting.  Once open it prints one line
"ZENTRACK_READY router <zid> <endpoint> ..." on stdout; it closes on
SIGINT/SIGTERM and exits 0.  Details: docs/runtime.md."""


def main(argv: list[str] | None = None) -> int:
    ap = Parser(
        prog="zentrack router",
        description=DESCRIPTION,
        epilog=examples(
            "zentrack router",
            "zentrack router --listen tcp/0.0.0.0:7447 --connect tcp/10.0.0.2:7447",
        ),
    )
    add_common_args(ap, robot=False, prefix=False, timing=False)  # a router has no use for them
    ap.set_defaults(name="router", mode="router")
    args = ap.parse_args(argv)
    log = setup_logging(args.log_level, f"router/{args.name}")
    if args.mode != "router":
        fail(ap.prog, f"--mode {args.mode}: a router runs in router mode")
    args.listen = args.listen or [DEFAULT_LISTEN]
    stop = StopSignal()
    conf = zenoh_config(args)  # a router dialling others retries a lost link as clients do
    try:
        session = zenoh.open(conf)
    except Exception as e:  # e.g. the port is taken
        log.error("cannot open the router on %s: %s", args.listen, e)
        return 1
    try:
        zid = str(session.info.zid())
        print(f"{READY_TAG} router {zid} " + " ".join(args.listen), flush=True)
        log.info("router %s listening on %s", zid, ", ".join(args.listen))
        stop.wait()
        log.info("stopping (signal %s)", stop.signum)
    finally:
        with contextlib.suppress(Exception):
            session.close()
    print_summary("router", args.name, listen=args.listen, published={}, received={}, rejected={})
    return 0


if __name__ == "__main__":
    sys.exit(main())
