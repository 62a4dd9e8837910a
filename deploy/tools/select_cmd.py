"""``zentrack select <robot> <controller> [--prefix P] [--run DIR | transport flags]``: hot swap
by key (``--run DIR``: the launch's router, from its run folder; nothing reachable: exit 2).

Checks liveliness first: if ``<prefix>/<robot>/alive/controller/<controller>`` is not there,
it refuses (a clear message, exit 2) without touching the robot.  Otherwise it puts a Select on
``<prefix>/<robot>/select`` and waits (bounded by ``--timeout``) for the robot's Event that
confirms it: ``switch`` (… -> controller), or ``select`` (already selected).  Exit 0 when
confirmed, 2 when the robot refused it (``select_refused``, the robot's reason printed), 1
without an answer.

Promotion gate (shadow trials, docs/control.md): a robot with ``[robots.shadow] gate_s > 0``
refuses a candidate that has not passed its shadow checks for ``gate_s`` consecutive seconds;
the refusal says why ("candidate 'mit' has passed 1.2 s of the 5.0 s gate; last failure at
tick 37: saturated ω (0.9 > 0.6)"), exit 2.  ``--force`` puts the Select with ``force = true``:
the robot accepts it past the gate (and says so in its ``select`` Event).  The robot enforces
the gate — it holds the scores, deterministically in lockstep; this command asks nothing
first and reports the robot's answer.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time

from zentrack.components.common import SeqPublisher
from zentrack.components.liverun import add_live_args, open_live
from zentrack.messages.wire import Event, Keys, Pose, Select, WireError, check_name, decode
from zentrack.options import Parser, examples, fail


def _alive_controllers(session, keys: Keys, timeout: float) -> list[str]:
    names = []
    for reply in session.liveliness().get(keys.alive_controllers, timeout=timeout):
        ok = getattr(reply, "ok", None)
        if ok is not None:
            names.append(str(ok.key_expr).rsplit("/", 1)[1])
    return sorted(set(names))


DESCRIPTION = """\
Hot swap: select a robot's controller, by key, and wait for the robot to
confirm it.  Refuses (exit 2, nothing selected) a controller that is not
running for the robot, and reports the robot's refusal (its promotion gate:
shadow trials not yet passed; --force selects past it).  Exit 0 when
confirmed, 2 when refused, 1 without an answer.  Details: docs/control.md."""


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(
        prog="zentrack select",
        description=DESCRIPTION,
        epilog=examples(
            "zentrack select r1 mit --run runs/hotswap-20260101-120000",
            "zentrack select r1 fl --connect tcp/127.0.0.1:7447 --force",
        ),
    )
    ap.add_argument("robot", help="robot name")
    ap.add_argument("controller", help="controller to select (must be running)")
    ap.add_argument(
        "--timeout",
        type=float,
        default=5.0,
        help="how long to wait for liveliness and for the robot's answer (s)",
    )
    ap.add_argument(
        "--force",
        action="store_true",
        help="select past the robot's promotion gate (shadow trials not yet passed)",
    )
    add_live_args(ap)
    return ap


class _Answer:
    """The robot's answer to a Select of ``controller``, from its Events (any thread)."""

    def __init__(self, controller: str) -> None:
        self.controller = controller
        self.cond = threading.Condition()
        self.answer: list[tuple[int, str]] = []
        self.note: list[str] = []  # the robot's accepting 'select' detail (forced past the gate)
        self.last_stamp = 0.0

    def on_event(self, sample) -> None:
        try:
            ev = decode(Event, sample.payload.to_bytes())
        except WireError:
            return
        c = self.controller
        res = None
        if ev.kind == "switch" and ev.detail.endswith(f"-> {c}"):
            res = (0, f"switched: {ev.detail} at t = {ev.stamp:.2f} s")
        elif ev.kind == "select" and f"'{c}' already selected" in ev.detail:
            res = (0, f"{c} is already selected")
        elif ev.kind == "select_refused" and f"'{c}'" in ev.detail:
            res = (2, f"the robot refused: {ev.detail}")
        elif ev.kind == "select" and f"switch to '{c}'" in ev.detail and "forced" in ev.detail:
            with self.cond:
                self.note.append(ev.detail.split(" at next tick", 1)[-1].strip())
        if res is not None:
            with self.cond:
                self.answer.append(res)
                self.cond.notify_all()

    def on_pose(self, sample) -> None:
        try:
            self.last_stamp = decode(Pose, sample.payload.to_bytes()).stamp
        except WireError:
            return

    def wait(self, timeout: float) -> tuple[int, str] | None:
        deadline = time.monotonic() + timeout
        with self.cond:
            while not self.answer and time.monotonic() < deadline:
                self.cond.wait(deadline - time.monotonic())
            if not self.answer:
                return None
            rc, text = self.answer[0]
            return rc, text + (f" {self.note[0]}" if rc == 0 and self.note else "")


def _select(args: argparse.Namespace, keys: Keys, prog: str) -> tuple[int, str] | None:
    """Put the Select once the controller is alive; the robot's answer (None: none in time)."""
    got = _Answer(args.controller)
    with open_live(args, prog) as session:
        subs = [
            session.declare_subscriber(keys.event, got.on_event),
            session.declare_subscriber(keys.pose, got.on_pose),
        ]
        alive = _alive_controllers(session, keys, args.timeout)
        if args.controller not in alive:
            fail(
                prog,
                f"controller {args.controller!r} is not running for robot {args.robot!r} "
                f"(running: {', '.join(alive) or 'none'}); nothing selected",
            )
        pub = SeqPublisher(session, keys.select)
        # the stamp: the robot's time base as last seen (0 if no pose yet): next tick anyway
        pub.put(Select(stamp=got.last_stamp, seq=0, controller=args.controller, force=args.force))
        answer = got.wait(args.timeout)
        for s in subs:
            s.undeclare()
        pub.undeclare()
    return answer


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    prog = "zentrack select"
    if not 0 < args.timeout < math.inf:
        fail(prog, f"--timeout: must be > 0 s, got {args.timeout:g}")
    try:
        keys = Keys(args.robot, args.prefix)
        check_name(args.controller, "controller name")
    except WireError as e:
        fail(prog, str(e))
    answer = _select(args, keys, prog)
    if answer is None:
        print(
            f"{prog}: put select {args.controller!r} on {keys.select}, but the robot did not "
            f"confirm within {args.timeout:g} s (is it running?)",
            file=sys.stderr,
        )
        return 1
    rc, text = answer
    if rc:
        fail(prog, f"{args.robot}: {text}")
    print(f"{prog}: {args.robot}: {text}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
