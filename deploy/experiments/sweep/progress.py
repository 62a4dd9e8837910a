"""The sweep's progress on stderr: grid points done of all, engine tasks done (a task is a
batch of in-process cells or one launch through the processes), elapsed time and ETA.

The bar is ``tqdm``'s: it already does the terminal part (redraw in place, fit the width, rate
and ETA, a thread-safe write) that a hand-written bar would do again.  What tqdm has no mode for
is a log that is not a terminal: there (stderr piped to a file, CI) a redrawn bar would be one
long line of carriage returns, so then the same meter is written as a line now and then: each
time another :data:`STEP` of the runs is done, or :data:`EVERY_S` after the last line if
something was done since (a 540-cell sweep writes about ten lines); ``verbose``: a line per
finished task instead, with how it ended and on which worker.  Disabled, nothing is written.
"""

from __future__ import annotations

import contextlib
import math
import sys
import threading
import time
from collections.abc import Callable
from typing import TextIO

from tqdm import tqdm

#: runs done / all, tasks done (the postfix), elapsed, ETA (from the mean rate: smoothing 0)
BAR_FORMAT = "sweep [{bar}] {n_fmt}/{total_fmt} runs{postfix}, {elapsed} ETA {remaining}"
#: off a terminal: a line each time this fraction more of the runs is done …
STEP = 0.1
#: … or this long after the last line (s), if a task ended since
EVERY_S = 30.0


class _Discard:
    """Where the bar draws itself when stderr is not a terminal (its meter is read instead)."""

    def write(self, s: str) -> int:
        return len(s)

    def flush(self) -> None:
        pass


class Progress:
    """Cells done per task, tasks done, on ``stream`` (stderr by default): a tqdm bar on a
    terminal, a line now and then elsewhere (``verbose``: a line per finished task)."""

    def __init__(
        self,
        total: int,
        tasks: int,
        enabled: bool = True,
        stream: TextIO | None = None,
        verbose: bool = False,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.total = total
        self.tasks = tasks
        self.done_tasks = 0
        self.done: dict[str, int] = {}
        self.enabled = enabled
        self.verbose = verbose
        self.stream = sys.stderr if stream is None else stream
        self.tty = enabled and _isatty(self.stream)
        self._clock = clock
        self._last_t = clock()
        self._last_n = 0
        self._lines = 0  # meter lines written off a terminal
        self._unwritten = False  # a task ended since the last line
        self._lock = threading.Lock()
        self._bar = tqdm(
            total=total,
            file=self.stream if self.tty else _Discard(),
            disable=not enabled,
            bar_format=BAR_FORMAT,
            smoothing=0,
            dynamic_ncols=self.tty,
            ncols=None if self.tty else 80,
            ascii=None if self.tty else True,
            leave=True,
            postfix=self._tasks(),
        )

    def _tasks(self) -> str:
        return f"{self.done_tasks}/{self.tasks} tasks"

    def count(self) -> int:
        return sum(self.done.values())

    def _advance(self) -> None:
        """The bar to the robots counted so far (never past the total)."""
        n = min(self.count(), self.total)
        if n > self._bar.n:
            self._bar.update(n - self._bar.n)

    def set(self, task: str, n: int) -> None:
        """``n`` cells of ``task`` done so far (counts only go up)."""
        with self._lock:
            self.done[task] = max(self.done.get(task, 0), n)
            self._advance()

    def task_done(self, task: str, n: int, note: str = "") -> None:
        with self._lock:
            self.done[task] = n
            self.done_tasks += 1
            self._bar.set_postfix_str(self._tasks(), refresh=False)
            self._advance()
            if self.tty:
                self._bar.refresh()
            elif self.enabled and self.verbose:
                self._line(self.render(note))
            elif self.enabled:
                self._unwritten = True
                if self._due():
                    self._meter()

    def _due(self) -> bool:
        """Off a terminal: whether the meter is due (another STEP done, or EVERY_S since)."""
        step = max(1, math.ceil(STEP * self.total))
        n = self._bar.n
        return n // step > self._last_n // step or self._clock() - self._last_t >= EVERY_S

    def _meter(self) -> None:
        self._line(self.render())
        self._lines += 1
        self._last_t, self._last_n, self._unwritten = self._clock(), self._bar.n, False

    def note(self, text: str) -> None:
        """A line of its own (above the bar on a terminal)."""
        if not self.enabled:
            return
        with self._lock:
            if self.tty:
                with contextlib.suppress(OSError, ValueError):
                    self._bar.write(f"zentrack sweep: {text}", file=self.stream)
            else:
                self._line(f"zentrack sweep: {text}")

    def render(self, note: str = "") -> str:
        """The meter as one line (and the note)."""
        s = str(self._bar)
        return s + (f"  {note}" if note else "")

    def draw(self) -> None:
        """Redraw the bar (the elapsed time moves on between tasks)."""
        if self.tty:
            with self._lock:
                self._bar.refresh()

    def close(self) -> None:
        """The bar's last state (off a terminal: the meter, if a task ended since its last
        line) and the end of the bar."""
        with self._lock:
            if self.enabled and not self.tty and not self.verbose and self._unwritten:
                self._meter()
            with contextlib.suppress(OSError, ValueError):  # stderr closed: no crash
                self._bar.close()

    def _line(self, s: str) -> None:
        with contextlib.suppress(OSError, ValueError):  # stderr closed: no progress, no crash
            self.stream.write(s + "\n")
            self.stream.flush()


def _isatty(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


__all__ = ["BAR_FORMAT", "EVERY_S", "STEP", "Progress"]
