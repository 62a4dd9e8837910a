"""``zentrack launch``'s progress line: robots done, robot time t / duration, ticks, switches
and faults, from "go" to the end of the run.

What it counts: every robot's poses, seen by the launcher's session on ``<prefix>/*/pose``
(:class:`PoseCounter`: a sample is counted and kept, decoded only when the line is drawn);
the switches of the scenario whose time the robots' clock has passed; the faults the launcher
saw (a child that crashed, was restarted or was hung and killed: the ``failed`` and ``hung``
Events).  :func:`meter` and :func:`render` are pure.

Where it goes (:class:`ProgressLine`): on a terminal, a ``tqdm`` bar on stdout redrawn in place
(the launcher's own lines are written above it); elsewhere (stdout piped, CI) the same line
every :data:`EVERY_S` seconds.  Either way the last line is written at the end and every line
is also in launch.log; ``--quiet``: none on stdout.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TextIO

from tqdm import tqdm

from zentrack.config.scenario import Scenario
from zentrack.control.spec import n_ticks
from zentrack.messages.wire import Pose, WireError, decode, robot_of

#: off a terminal: a progress line this often (s)
EVERY_S = 5.0
#: on a terminal: the bar is redrawn this often (s)
REDRAW_S = 0.5
#: the bar: ticks done of all robots' ticks, then the rest of the meter
BAR_FORMAT = "launch [{bar}]{postfix} ({elapsed})"


@dataclass(frozen=True)
class Meter:
    """Where a run is: robots done of all, robot time (the slowest robot's) of the duration,
    ticks done of all robots' ticks, switches passed of all, faults seen."""

    robots: int
    done: int
    t: float
    duration: float
    ticks: int
    total_ticks: int
    switches: int
    total_switches: int
    faults: int


def meter(
    sc: Scenario,
    counts: dict[str, int],
    stamps: dict[str, float],
    done: set[str],
    faults: int,
) -> Meter:
    """The meter of ``sc`` from each robot's pose count and last stamp (robots without a pose
    yet are at 0; a robot done is at the end)."""
    n = n_ticks(sc.duration, sc.T)
    names = [r.name for r in sc.robots]
    at = {r: sc.duration if r in done else stamps.get(r, 0.0) for r in names}
    ticks = sum(n if r in done else min(counts.get(r, 0), n) for r in names)
    switches = sum(1 for r in sc.robots for s in r.switches if s.t <= at[r.name] + 1e-9)
    return Meter(
        len(names), len(done & set(names)), min(at.values(), default=0.0), sc.duration,
        ticks, n * len(names), switches, sum(len(r.switches) for r in sc.robots), faults,
    )  # fmt: skip


def render(m: Meter) -> str:
    """The meter as one line, e.g. ``2/3 robots done, t 12.3/30 s, ticks 900/903, switches
    1/2, faults 0``."""
    return (
        f"{m.done}/{m.robots} robots done, t {m.t:.1f}/{m.duration:g} s, "
        f"ticks {m.ticks}/{m.total_ticks}, switches {m.switches}/{m.total_switches}, "
        f"faults {m.faults}"
    )


#: the launcher's pose subscriber is a Zenoh FIFO of this many samples, drained by
#: :meth:`PoseCounter.drain`; full, it holds Zenoh's receive task until the drain comes back
COUNT_FIFO = 1024
#: after each pass over the FIFO the drain lets this long (s) pass: a lockstep run's poses
#: (hundreds a second per robot) are then counted a batch at a time, one wake-up of the
#: launcher per batch instead of one per pose; at 10 Hz every pose is still counted as it
#: comes (docs/performance.md "The launcher's count")
COUNT_BATCH_WAIT = 0.02


class PoseCounter:
    """Every robot's poses as they arrive (Zenoh's threads, or :meth:`drain`): a count and the
    last payload per robot; the last ones are decoded only when :meth:`stamps` is asked."""

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix
        self.counts: dict[str, int] = {}
        self._last: dict[str, bytes] = {}
        self._lock = threading.Lock()
        #: held while samples are taken from the FIFO and counted (:meth:`drain`,
        #: :meth:`snapshot`), so each is counted in the order it was taken
        self._taking = threading.Lock()
        self._handler: Any = None

    def on_sample(self, sample: Any) -> None:
        robot = robot_of(str(sample.key_expr), self.prefix)
        payload = sample.payload.to_bytes()
        with self._lock:
            self.counts[robot] = self.counts.get(robot, 0) + 1
            self._last[robot] = payload

    def start(self, handler: Any) -> None:
        """:meth:`drain` ``handler`` on a thread of its own; :meth:`snapshot` then also takes
        what waits in it, so a count is never a batch wait behind."""
        self._handler = handler
        threading.Thread(target=self.drain, args=(handler,), daemon=True, name="pose-count").start()

    def drain(self, handler: Any, wait: float = COUNT_BATCH_WAIT) -> None:
        """Count what a Zenoh FIFO channel (``Subscriber.handler``) brings, until the
        subscriber is undeclared: block for a sample, take what else is there, let ``wait``
        pass."""
        while True:
            try:
                s = handler.recv()  # the GIL is free while it waits
            except Exception:  # ZError: undeclared and empty
                return
            with self._taking:
                self.on_sample(s)
                closed = self._take_waiting(handler)
            if closed:
                return
            time.sleep(wait)

    def _take_waiting(self, handler: Any) -> bool:
        """Count what waits in ``handler`` (with ``_taking`` held); whether it was undeclared."""
        try:
            while (s := handler.try_recv()) is not None:
                self.on_sample(s)
        except Exception:  # undeclared while this pass took what was there
            return True
        return False

    def snapshot(self) -> tuple[dict[str, int], dict[str, float]]:
        """(pose count, last stamp) per robot; a malformed last pose is skipped."""
        if self._handler is not None:
            with self._taking:
                self._take_waiting(self._handler)
        with self._lock:
            counts, last = dict(self.counts), dict(self._last)
        stamps = {}
        for robot, payload in last.items():
            with contextlib.suppress(WireError, ValueError):
                stamps[robot] = decode(Pose, payload).stamp
        return counts, stamps


class ProgressLine:
    """The progress of a run on the terminal (a bar) or as a line now and then; ``line(text,
    show)`` writes a line to launch.log (and, with ``show``, to stdout); ``console`` is where
    the launcher's own lines go while a bar is drawn (above it)."""

    def __init__(
        self,
        measure: Callable[[], Meter],
        line: Callable[[str, bool], None],
        enabled: bool = True,
        stream: TextIO | None = None,
    ) -> None:
        self.measure = measure
        self.line = line
        self.enabled = enabled
        self.stream = sys.stdout if stream is None else stream
        self.tty = enabled and _isatty(self.stream)
        self._stop = threading.Event()
        self._bar: Any = None
        if self.tty:
            m = measure()
            sized = _columns(self.stream) > 0  # a terminal of no size: a bar of 100 columns
            self._bar = tqdm(file=self.stream, bar_format=BAR_FORMAT, total=m.total_ticks,
                             leave=True, dynamic_ncols=sized, ncols=None if sized else 100,
                             nrows=None if sized else 24,
                             postfix=render(m))  # fmt: skip
        self._thread = threading.Thread(target=self._run, daemon=True, name="progress")
        self._thread.start()

    def console(self, s: str) -> None:
        """A line above the bar (tqdm's thread-safe write)."""
        with contextlib.suppress(OSError, ValueError):
            tqdm.write(s.rstrip("\n"), file=self.stream)

    def _run(self) -> None:
        every = REDRAW_S if self.tty else EVERY_S
        while not self._stop.wait(every):
            self.draw()

    def _draw_bar(self, m: Meter) -> None:
        with contextlib.suppress(OSError, ValueError):
            self._bar.n = m.ticks
            self._bar.set_postfix_str(render(m))  # redraws

    def draw(self) -> None:
        m = self.measure()
        if self._bar is not None:
            self._draw_bar(m)
        else:
            self.line(f"progress: {render(m)}", self.enabled)

    def close(self) -> None:
        """The last line (in launch.log, and on stdout unless disabled) and the end of the bar."""
        self._stop.set()
        self._thread.join()
        m = self.measure()
        if self._bar is not None:
            self._draw_bar(m)
            with contextlib.suppress(OSError, ValueError):
                self._bar.close()
        self.line(f"progress: {render(m)}", self.enabled and self._bar is None)


def _columns(stream: TextIO) -> int:
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, ValueError, OSError):
        return 0


def _isatty(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


__all__ = ["EVERY_S", "Meter", "PoseCounter", "ProgressLine", "meter", "render"]
