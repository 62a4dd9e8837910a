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
    import sys, threading
    from zentrack.components.common import StopSignal

    grace = None if sys.argv[1] == "none" else float(sys.argv[1])
    stop = StopSignal(grace=grace)
    forever = threading.Event()

    def stuck_callback_thread():
        forever.wait()  # never set: the interpreter's exit waits for this thread

    threading.Thread(target=stuck_callback_thread, name="pyo3-closure").start()
    print("READY", flush=True)
    stop.wait()
    print("STOPPING", flush=True)
    """
)


def start(grace: str) -> subprocess.Popen:
    p = subprocess.Popen(
        [sys.executable, "-c", CHILD, grace],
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


def test_stuck_shutdown_exits_after_grace_with_the_stacks() -> None:
    p = start("0.5")
    p.send_signal(signal.SIGINT)
    rc, out, err = finish(p)
    assert "STOPPING" in out
    assert rc == 70 + signal.SIGINT, err
    assert "shutdown stuck (still running 0.5 s after signal 2)" in err
    assert "stuck_callback_thread" in err, "the hung thread's stack is in the log"


def test_second_signal_while_stopping_exits_at_once() -> None:
    p = start("600")  # the watchdog alone would wait 10 minutes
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
