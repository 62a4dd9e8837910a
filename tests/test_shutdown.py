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
import time
from pathlib import Path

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


#: the signal arrives while the main thread holds the stop event's own lock — where
#: ``Event.wait`` is between two slices (it re-acquires the lock) — which is the moment the
#: Python-level handler runs: it must not take that lock (seen in CI: a router deadlocked on it)
OWN_LOCK = textwrap.dedent(
    """
    import signal, sys
    from zentrack.components.common import StopSignal

    stop = StopSignal(grace=None if sys.argv[1] == "none" else float(sys.argv[1]))
    with stop.event._cond:  # what Event.wait holds around its waiter
        signal.raise_signal(signal.SIGINT)  # the handler runs here, in this thread
        print("HANDLED", flush=True)
    stop.wait()
    print("STOPPING", stop.signum, flush=True)
    """
)


@pytest.mark.parametrize("grace", ["none", "600"])
def test_a_signal_while_the_main_thread_holds_the_event_lock_stops_it(grace: str) -> None:
    p = subprocess.Popen(
        [sys.executable, "-c", OWN_LOCK, grace],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    rc, out, err = finish(p, timeout=20)
    assert out.split() == ["HANDLED", "STOPPING", str(int(signal.SIGINT))], err
    assert rc == 0, err


#: a process whose main thread holds the GIL in a native call (ctypes.PyDLL keeps it): no
#: Python code runs anywhere — not the signal handler, not StopSignal's watchdog thread.  What a
#: native library that blocks without releasing the GIL looks like.
GIL_HELD = textwrap.dedent(
    """
    import ctypes, sys
    from zentrack.components.common import StopSignal

    stop = StopSignal(grace=None if sys.argv[2] == "none" else float(sys.argv[2]))

    def hold_the_gil():
        libc = ctypes.PyDLL(None)
        mutex = ctypes.create_string_buffer(64)  # zeroed: a default mutex on glibc
        libc.pthread_mutex_lock(mutex)
        print(sys.argv[1], flush=True)
        libc.pthread_mutex_lock(mutex)  # never returns, not even for a signal

    hold_the_gil()
    """
)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="a glibc mutex")
def _wchan(pid: int) -> str:
    """Where the process's main thread sleeps in the kernel ("0": running, or not reported)."""
    try:
        return Path(f"/proc/{pid}/task/{pid}/wchan").read_text()
    except OSError:
        pytest.skip("/proc/<pid>/task/<tid>/wchan is not readable here")


def test_a_held_gil_still_dumps_the_stacks_on_sigusr1() -> None:
    """Once the main thread sleeps inside the native lock (its only other thread, the
    watchdog, is parked in a pipe read: so this futex is the lock, not the GIL) it holds the
    GIL and no Python code runs: SIGINT cannot stop it — not the handler, not the watchdog
    (grace 0.5 s) — while SIGUSR1 still dumps every stack, that frame included."""
    lock_line = next(
        i for i, line in enumerate(GIL_HELD.splitlines(), 1) if "never returns" in line
    )
    p = subprocess.Popen(
        [sys.executable, "-c", GIL_HELD, "HOLDING", "0.5"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert p.stdout is not None and p.stdout.readline().strip() == "HOLDING"
        assert p.stderr is not None
        deadline = time.monotonic() + 30
        while "futex" not in (where := _wchan(p.pid)):  # the kernel's word, not a guess
            if time.monotonic() > deadline:
                pytest.skip(f"the kernel does not report the lock's futex (wchan {where!r})")
            time.sleep(0.01)
        p.send_signal(signal.SIGINT)
        with pytest.raises(subprocess.TimeoutExpired):
            p.wait(timeout=1.0)  # neither the handler nor the watchdog can run
        p.send_signal(signal.SIGUSR1)  # faulthandler's C handler needs no GIL
        frame = next(line for line in p.stderr if "in hold_the_gil" in line)
        assert f"line {lock_line} in hold_the_gil" in frame, frame
    finally:
        p.kill()
        p.communicate()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="a glibc mutex")
def test_the_launcher_logs_the_stacks_of_a_child_it_must_kill(tmp_path) -> None:
    """The escalation SIGINT → SIGTERM → SIGUSR1 → SIGKILL: the run's log shows where a child
    that ignored both stop signals was stuck, and the stop counts as failed."""
    from zentrack.components.router import READY_TAG
    from zentrack.deploy.launch.supervise import Child, Exited, Output, Ready, Supervisor

    out = Output(tmp_path / "launch.log", quiet=True)
    sup = Supervisor(out, program=(sys.executable, "-c", GIL_HELD))
    # no watchdog (grace none): whether SIGINT lands before or inside the lock, it is stuck
    child = Child(label="stuck", kind="controller", argv=[READY_TAG, "none"])
    exits: list[Exited] = []
    try:
        sup.spawn(child)
        ev = sup.next_event(None)
        assert isinstance(ev, Ready) and ev.child is child
        failures = sup.stop_children([child], 0.5, exits.append)
    finally:
        sup.sweep()
        out.close()
    log = (tmp_path / "launch.log").read_text()
    assert failures == ["stuck did not stop on SIGINT"], log
    assert [e.rc for e in exits] == [-signal.SIGKILL], log
    assert "[stuck] " in log and "hold_the_gil" in log, log
    assert child.dumped.is_set()
