"""``zentrack spin``: keep one CPU awake while a lockstep run goes.

A lockstep tick is a chain of wake-ups (the robot's pose wakes the controller, its command
wakes the robot, …) with the CPUs idle in between.  On a virtual machine an idle CPU halts,
and waking a halted vCPU costs the host a round trip: here (``guest_halt_poll_ns`` 0, the
guest does not poll before halting) a bare Zenoh ping-pong took ~300 µs on an idle machine
and ~110 µs on a busy one (docs/performance.md).  The launcher starts one ``spin`` per CPU for
a lockstep run (scenario ``spin``): each runs at ``SCHED_IDLE`` — the kernel gives it a CPU only
when nothing else wants it, and takes it back at once when a real task wakes — so the CPUs
never halt and a message wakes a running CPU.  It costs the CPU time nothing else wanted (the
run's ``cores_used`` shows it); a realtime run has no spinners.

It prints ``ZENTRACK_READY spin <pid>`` once at idle priority, spins until SIGINT/SIGTERM and
exits 0.
"""

from __future__ import annotations

import os
import sys

from zentrack.components.common import StopSignal
from zentrack.options import Parser, examples

READY_TAG = "ZENTRACK_READY"

DESCRIPTION = """\
Keep one CPU awake at idle priority (SCHED_IDLE: it runs only when nothing
else wants the CPU) until SIGINT/SIGTERM, so a lockstep run's messages wake
a running CPU instead of a halted one.  zentrack launch starts one per CPU
for a lockstep run (scenario field spin).  Details: docs/performance.md."""


def idle_priority() -> None:
    """This process at ``SCHED_IDLE`` (Linux; no privilege needed)."""
    os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="zentrack spin", description=DESCRIPTION,
                epilog=examples("zentrack spin"))  # fmt: skip
    ap.parse_args(argv)
    stop = StopSignal()
    try:
        idle_priority()
    except (AttributeError, OSError) as e:  # not Linux, or refused: never spin at normal priority
        print(f"zentrack spin: cannot run at idle priority here ({e}): not spinning",
              file=sys.stderr)  # fmt: skip
        print(f"{READY_TAG} spin {os.getpid()} idle", flush=True)
        stop.wait()
        return 0
    print(f"{READY_TAG} spin {os.getpid()}", flush=True)
    while not stop.is_set():
        pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
