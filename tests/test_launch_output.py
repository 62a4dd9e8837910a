"""What ``zentrack launch`` shows and the one process lifecycle under it
(deploy/launch/progress.py, deploy/launch/supervise.py): the progress meter, the escalation,
the parent-death signal every started process gets, and launch's terminal output — a compact
progress line, the children's output in launch.log only (``--verbose``: also on stdout),
``--quiet``: nothing but errors."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from zentrack.config.scenario import load_scenario
from zentrack.deploy.launch.progress import meter, render
from zentrack.deploy.launch.supervise import escalate, steps_of

REPO = Path(__file__).resolve().parent.parent
HOTSWAP = REPO / "deploy" / "hotswap.toml"


def _gone(pid: int, timeout: float) -> bool:
    """Whether process ``pid`` is gone (or a zombie) within ``timeout`` (bounded poll)."""
    deadline = time.monotonic() + timeout
    while True:  # looked at once at least (timeout 0: is it gone now?)
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            return True
        if stat.rsplit(")", 1)[1].split()[0] == "Z":
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.05)


def test_the_meter_counts_robots_time_ticks_switches_and_faults() -> None:
    sc = load_scenario(HOTSWAP, ["duration=20"])  # one robot, switches at 8 and 16 s
    m = meter(sc, {"r1": 91}, {"r1": 9.0}, set(), 1)
    assert (m.robots, m.done, m.t, m.ticks, m.total_ticks) == (1, 0, 9.0, 91, 201)
    assert (m.switches, m.total_switches, m.faults) == (1, 2, 1)
    assert render(m) == "0/1 robots done, t 9.0/20 s, ticks 91/201, switches 1/2, faults 1"
    done = meter(sc, {"r1": 205}, {"r1": 19.9}, {"r1"}, 0)
    assert (done.done, done.t, done.ticks, done.switches) == (1, 20.0, 201, 2)
    assert meter(sc, {}, {}, set(), 0).t == 0.0  # no pose yet


def test_escalation_goes_on_only_while_something_runs() -> None:
    """SIGINT, then SIGTERM, then SIGKILL: a process that stops on SIGTERM gets no SIGKILL,
    and those that needed more than the first step are returned."""
    alive = {"a": True, "b": True}
    sent: list[tuple[str, int]] = []
    waits: list[float] = []

    def send(p: str, sig: int) -> None:
        sent.append((p, sig))
        if p == "a" or sig == signal.SIGTERM:
            alive[p] = False

    needed = escalate(
        lambda: [p for p, up in alive.items() if up], send, lambda _, g: waits.append(g),
        steps_of(2.0),
    )  # fmt: skip
    assert sent == [("a", signal.SIGINT), ("b", signal.SIGINT), ("b", signal.SIGTERM)]
    assert needed == ["b"] and waits == [2.0, 2.0]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG")
def test_a_spawned_process_gets_sigterm_when_its_parent_dies() -> None:
    """supervise.spawn: a process started by a process that is then killed (SIGKILL: no
    clean-up of its own) is not left behind: the parent-death signal stops it."""
    code = (
        "import sys; from zentrack.deploy.launch.supervise import spawn; "
        "p = spawn([sys.executable, '-c', 'import time; time.sleep(120)'], stdout=None, "
        "stderr=None); print(p.pid, flush=True); sys.stdin.read()"
    )
    parent = subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert parent.stdout is not None
        pid = int(parent.stdout.readline())
        assert os.getpgid(pid) == pid, "its own process group"
        parent.kill()
        parent.wait(10)
        assert _gone(pid, 10), "the child outlived its parent"
    finally:
        parent.kill()
        parent.wait(10)
        if "pid" in locals() and not _gone(pid, 0):
            os.kill(pid, signal.SIGKILL)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG")
def test_a_controller_command_does_not_outlive_a_killed_certify(tmp_path) -> None:
    """certify starts its controller command through the one supervisor: SIGKILL to certify
    (no finally runs) still stops the command (its parent-death signal)."""
    pidfile = tmp_path / "pid"
    ctrl = f"import os, time; open({str(pidfile)!r}, 'w').write(str(os.getpid())); time.sleep(120)"
    argv = [sys.executable, "-m", "zentrack", "certify", "--paths", "circle", "--start-timeout",
            "100", "--", sys.executable, "-c", ctrl]  # fmt: skip
    cert = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    pid = None
    try:
        deadline = time.monotonic() + 60
        while pid is None and time.monotonic() < deadline and cert.poll() is None:
            if pidfile.exists() and pidfile.read_text():
                pid = int(pidfile.read_text())
            time.sleep(0.05)
        assert pid is not None, "the controller command did not start"
        cert.kill()
        cert.wait(10)
        assert _gone(pid, 10), "the controller command outlived certify"
    finally:
        cert.kill()
        cert.wait(10)
        if pid is not None and not _gone(pid, 0):
            with contextlib.suppress(ProcessLookupError):  # gone since the look
                os.kill(pid, signal.SIGKILL)


def _launch(rt, tmp_path: Path, name: str, *flags: str) -> subprocess.CompletedProcess[str]:
    out = tmp_path / name
    argv = rt.zentrack_argv("launch", str(REPO / "deploy" / "sim_circle.toml"), "--lockstep",
                            "--set", "duration=2", "--out", str(out), "--port",
                            str(rt.free_port()), *flags)  # fmt: skip
    run = subprocess.run(argv, capture_output=True, text=True, timeout=180, cwd=tmp_path)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return run


@pytest.mark.integration
def test_launch_shows_a_progress_line_and_keeps_the_children_in_launch_log(rt, tmp_path) -> None:
    run = _launch(rt, tmp_path, "plain")
    log = (tmp_path / "plain" / "launch.log").read_text()
    final = "progress: 1/1 robots done, t 2.0/2 s, ticks 21/21, switches 0/0, faults 0"
    assert f"[launch] {final}" in run.stdout.splitlines(), run.stdout
    # the children's lines (their start, their summaries) are in launch.log, not on stdout
    assert "[r1/sim] " in log and "ZENTRACK_SUMMARY" in log and "started r1/sim" in log
    out = run.stdout.splitlines()
    assert all(line.startswith("[launch] ") for line in out), run.stdout
    assert not [line for line in out if "started " in line or "SUMMARY" in line], run.stdout
    assert len(out) <= 10, run.stdout
    assert run.stderr == ""
    verbose = _launch(rt, tmp_path, "verbose", "--verbose")
    assert "[r1/sim] " in verbose.stdout and "started r1/sim" in verbose.stdout
    quiet = _launch(rt, tmp_path, "quiet", "--quiet")
    assert quiet.stdout == "" and quiet.stderr == ""
    assert final in (tmp_path / "quiet" / "launch.log").read_text()


def test_spawn_places_the_child_on_its_cpus() -> None:
    """``spawn(…, cpus=)``: the child runs on those CPUs from its first instruction (set
    between fork and exec), read back by the child itself; empty: the parent's."""
    import subprocess

    from zentrack.deploy.launch.supervise import spawn

    code = "import os; print(sorted(os.sched_getaffinity(0)))"
    mine = sorted(os.sched_getaffinity(0))
    for cpus, want in (((mine[-1],), [mine[-1]]), ((), mine)):
        p = spawn([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=None, text=True,
                  cpus=cpus)  # fmt: skip
        out, _ = p.communicate(timeout=30)
        assert p.returncode == 0 and out.strip() == str(want), (cpus, out)


class _Fifo:
    """A Zenoh FIFO handler's two calls over a list (raising once empty and undeclared)."""

    def __init__(self, samples: list[Any]) -> None:
        self.samples = samples

    def recv(self) -> Any:
        if not self.samples:
            raise RuntimeError("undeclared")
        return self.samples.pop(0)

    def try_recv(self) -> Any:
        if not self.samples:
            raise RuntimeError("undeclared")
        return self.samples.pop(0) if len(self.samples) % 3 else None  # a pass ends now and then


def _pose_sample(robot: str, k: int) -> Any:
    from types import SimpleNamespace

    from zentrack.messages.wire import Pose, encode

    data = encode(Pose(stamp=k * 0.1, seq=k, x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0))
    return SimpleNamespace(
        key_expr=f"zentrack/{robot}/pose", payload=SimpleNamespace(to_bytes=lambda: data)
    )


def test_the_pose_counter_drains_every_sample_until_the_subscriber_is_undeclared() -> None:
    from zentrack.deploy.launch.progress import PoseCounter

    sample = _pose_sample
    pc = PoseCounter("zentrack")
    pc.drain(_Fifo([sample("r1", k) for k in range(40)] + [sample("r2", k) for k in range(7)]), 0)
    counts, stamps = pc.snapshot()
    assert counts == {"r1": 40, "r2": 7}
    assert stamps == {"r1": pytest.approx(3.9), "r2": pytest.approx(0.6)}


def test_a_snapshot_counts_what_waits_for_the_drain() -> None:
    """The drain thread is between batches (here: never gets a sample); a snapshot still
    counts every pose already delivered, so the final progress line is not a wait behind."""
    import threading

    from zentrack.deploy.launch.progress import PoseCounter

    gone = threading.Event()

    class Waiting(_Fifo):
        def recv(self) -> Any:
            gone.wait(60)
            raise RuntimeError("undeclared")

        def try_recv(self) -> Any:
            return self.samples.pop(0) if self.samples else None

    pc = PoseCounter("zentrack")
    try:
        pc.start(Waiting([_pose_sample("r1", k) for k in range(5)]))
        counts, stamps = pc.snapshot()
    finally:
        gone.set()
    assert counts == {"r1": 5} and stamps == {"r1": pytest.approx(0.4)}
