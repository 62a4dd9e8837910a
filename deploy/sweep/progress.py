"""The sweep's progress on stderr: grid points done of all, engine tasks done (a task is a
batch of in-process cells or one launch through the processes), elapsed time and ETA.

The bar is ``tqdm``'s: it already does the terminal part (redraw in place, fit the width, rate
and ETA, a thread-safe write) that a hand-written bar would do again.  What tqdm has no mode for
is a log that is not a terminal: there (stderr piped to a file, CI) a redrawn bar would be one
long line of carriage returns, so then the same meter is written as one line per finished
task, with a note of how the task ended.  Disabled, nothing is written.
"""

from __future__ import annotations

import contextlib
import sys
import threading
from typing import TextIO

from tqdm import tqdm

#: runs done / all, tasks done (the postfix), elapsed, ETA (from the mean rate: smoothing 0)
BAR_FORMAT = "sweep [{bar}] {n_fmt}/{total_fmt} runs{postfix}, {elapsed} ETA {remaining}"


class _Discard:
    """Where the bar draws itself when stderr is not a terminal (its meter is read instead)."""

    def write(self, s: str) -> int:
        return len(s)

    def flush(self) -> None:
        pass


class Progress:
    """Cells done per task, tasks done, on ``stream`` (stderr by default): a tqdm bar on a
    terminal, a line per finished task elsewhere."""

    def __init__(
        self, total: int, tasks: int, enabled: bool = True, stream: TextIO | None = None
    ) -> None:
        self.total = total
        self.tasks = tasks
        self.done_tasks = 0
        self.done: dict[str, int] = {}
        self.enabled = enabled
        self.stream = sys.stderr if stream is None else stream
        self.tty = enabled and _isatty(self.stream)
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
            elif self.enabled:
                self._line(self.render(note))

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
        with self._lock:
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


__all__ = ["BAR_FORMAT", "Progress"]
