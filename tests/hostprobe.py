"""A probe the across-hosts tests run inside a host's namespace: it prints every Applied of
one robot, with the probe's monotonic receive time (CLOCK_MONOTONIC is the machine's, shared by
every namespace, so the test can set the cut and heal times against it).

``python tests/hostprobe.py ENDPOINT PREFIX ROBOT``: a client of ENDPOINT; prints ``READY``
once subscribed, then ``A <t> <pose_seq> <controller> <cmd_seq or -> <v> <w>`` per message;
closes its session on SIGINT/SIGTERM.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time

import zenoh

from zentrack.messages.wire import Applied, Keys, WireError, decode

#: a lost link is retried every 10 ms
PROBE_RETRY = {"period_init_ms": 10, "period_max_ms": 10, "period_increase_factor": 1}
#: how long the probe's session close may take at exit (s)
CLOSE_BOUND = 5.0


def main(endpoint: str, prefix: str, robot: str) -> int:
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    # the instrument reconnects to a restarted router faster than the components it watches
    conf.insert_json5("connect/retry", json.dumps(PROBE_RETRY))

    def on_applied(sample: zenoh.Sample) -> None:
        t = time.monotonic()
        try:
            a = decode(Applied, sample.payload.to_bytes())
        except WireError:
            return
        cs = "-" if a.cmd_seq is None else a.cmd_seq
        print(f"A {t:.6f} {a.pose_seq} {a.controller} {cs} {a.v:.6f} {a.w:.6f}", flush=True)

    session = zenoh.open(conf)
    sub = session.declare_subscriber(Keys(robot, prefix).applied, on_applied)
    print("READY", flush=True)
    while not stop.wait(0.2):
        pass
    sub.undeclare()
    # At the end of a run the router this probe dialled is gone, and the lost link is retried
    # every 10 ms: zenoh-python's close can then block (seen once in ~20 fresh-clone runs: the
    # probe outlived the test).  The close is bounded; the probe's lines are all printed by now.
    closer = threading.Thread(target=session.close, daemon=True)
    closer.start()
    closer.join(CLOSE_BOUND)
    if closer.is_alive():
        print(f"hostprobe: the session did not close within {CLOSE_BOUND} s", file=sys.stderr, flush=True)
        os._exit(0)
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:4]))
