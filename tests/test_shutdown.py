"""A process whose shutdown hangs cannot ignore signals: StopSignal's watchdog and second signal.

Each case is a real child process using :class:`zentrack.components.common.StopSignal`; the
hang is a non-daemon thread that never ends (what a zenoh-python callback thread still
draining, or a close that never returns, looks like to the interpreter's exit).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap

import pytest

CHILD = textwrap.dedent(
    """
    import signal, sys, threading
    from zentrack.components.common import StopSignal

    grace = None if sys.argv[1] == "none" else float(sys.argv[1])
    stop = StopSignal(grace=grace)
    forever = threading.Event()

    def stuck_callback_thread():
        forever.wait()  # never set: the interpreter's exit waits for this thread

    threading.Thread(target=stuck_callback_thread, name="pyo3-closure").start()
    if sys.argv[2] == "elsewhere":  # the kernel must hand SIGINT/SIGTERM to another thread
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    print("READY", flush=True)
    stop.wait()
    print("STOPPING", flush=True)
    """
)


def start(grace: str, where: str = "main") -> subprocess.Popen:
    """``where``: "main" — signals may reach the main thread; "elsewhere" — the main thread
    blocks them, so the kernel delivers them to another thread and CPython's Python-level
    handler cannot run in the main thread (the case that used to look like an ignored SIGTERM).
    """
    p = subprocess.Popen(
        [sys.executable, "-c", CHILD, grace, where],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert p.stdout is not None
    assert p.stdout.readline().strip() == "READY"
    return p


def finish(p: subprocess.Popen, timeout: float = 30) -> tuple[int, str, str]:
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        pytest.fail(f"still running after {timeout} s:\n{err[-2000:]}")
    return p.returncode, out, err


WHERE = pytest.mark.parametrize("where", ["main", "elsewhere"])


@WHERE
def test_stuck_shutdown_exits_after_grace_with_the_stacks(where: str) -> None:
    p = start("0.5", where)
    p.send_signal(signal.SIGINT)
    rc, out, err = finish(p)
    assert "STOPPING" in out
    assert rc == 1, err  # faulthandler's watchdog: dump every stack, exit
    assert "zentrack: stopping on signal 2" in err and "Timeout (0:00:00.500000)!" in err
    assert "stuck_callback_thread" in err, "the hung thread's stack is in the log"


@WHERE
def test_second_signal_while_stopping_exits_at_once(where: str) -> None:
    p = start("600", where)  # the watchdog alone would wait 10 minutes
    p.send_signal(signal.SIGINT)
    assert p.stdout is not None and p.stdout.readline().strip() == "STOPPING"
    p.send_signal(signal.SIGTERM)
    rc, _, err = finish(p)
    assert rc == 70 + signal.SIGINT, err
    assert "signal 15 while stopping" in err


def test_without_grace_nothing_is_forced() -> None:
    """grace=None (the logger): a second signal does not cut a shutdown short."""
    p = start("none")
    p.send_signal(signal.SIGINT)
    assert p.stdout is not None and p.stdout.readline().strip() == "STOPPING"
    p.send_signal(signal.SIGTERM)
    with pytest.raises(subprocess.TimeoutExpired):
        p.wait(timeout=1.0)  # still there: only SIGKILL ends it
    p.kill()
    p.communicate()
    assert p.returncode == -signal.SIGKILL
