"""Shared plumbing of the benchmarks: machine info, free ports, child processes (with peak-RSS
polling from ``/proc/<pid>/status``), a Zenoh router in its own process, statistics, results.

Nothing here is a test: benchmarks live outside ``tests/`` and are never collected by pytest.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import shlex
import signal as _signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterable, Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from zentrack.components.common import free_port  # also the benches' (bench.hop, bench.hosts)
from zentrack.deploy.launch.supervise import escalate, spawn

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "bench" / "results"
RESULT_TAG = "BENCH_RESULT"
READY_TAG = "BENCH_READY"
PY = sys.executable


# ---------------------------------------------------------------------------------------------
# machine and provenance
# ---------------------------------------------------------------------------------------------


def _dist(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return ""


def cpu_model() -> str:
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor()


def git_state() -> dict[str, Any]:
    def git(*a: str) -> str:
        try:
            return subprocess.run(
                ["git", *a], cwd=REPO, capture_output=True, text=True, timeout=10
            ).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    return {
        "commit": git("rev-parse", "HEAD"),
        "dirty_files": len([x for x in git("status", "--porcelain").splitlines() if x]),
    }


def machine_info() -> dict[str, Any]:
    mem_kb = 0
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                mem_kb = int(line.split()[1])
    return {
        "cores": os.cpu_count(),
        "cpu_model": cpu_model(),
        "mem_total_mb": mem_kb // 1024,
        "kernel": platform.release(),
        "python": platform.python_version(),
        "zenoh": _dist("eclipse-zenoh"),
        "numpy": _dist("numpy"),
        "mcap": _dist("mcap"),
        "msgpack": _dist("msgpack"),
        "zentrack": _dist("zentrack"),
        "loadavg_at_start": list(os.getloadavg()),
        "git": git_state(),
    }


def command_line() -> str:
    """The exact command that produced a result (cwd = repo root)."""
    argv = sys.argv[1:]
    return "python -m bench " + " ".join(shlex.quote(a) for a in argv)


def write_result(name: str, result: dict[str, Any]) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    doc = {
        "benchmark": name,
        "command": command_line(),
        "cwd": str(REPO),
        "machine": machine_info(),
        "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        **result,
    }
    path.write_text(json.dumps(doc, indent=2, sort_keys=False, default=_json_default) + "\n")
    return path


def _json_default(o: Any) -> Any:
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o))


# ---------------------------------------------------------------------------------------------
# statistics
# ---------------------------------------------------------------------------------------------


def dist_stats(values: Iterable[float], scale: float = 1.0, digits: int = 1) -> dict[str, Any]:
    """n, mean, p50, p90, p99, p99.9, max of ``values`` × ``scale``."""
    a = np.asarray(list(values), dtype=float) * scale
    if a.size == 0:
        return {"n": 0}
    q = np.percentile(a, [50, 90, 99, 99.9])
    r = lambda x: round(float(x), digits)  # noqa: E731
    return {
        "n": int(a.size),
        "mean": r(a.mean()),
        "p50": r(q[0]),
        "p90": r(q[1]),
        "p99": r(q[2]),
        "p99_9": r(q[3]),
        "min": r(a.min()),
        "max": r(a.max()),
    }


# ---------------------------------------------------------------------------------------------
# ports, processes
# ---------------------------------------------------------------------------------------------


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def vm_hwm_kb(pid: int) -> int | None:
    """Peak resident set size (VmHWM, kB) of a live process; None when it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def proc_cpu_s(pid: int) -> float | None:
    """user+system CPU seconds of a live process (from /proc/<pid>/stat)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        ticks = os.sysconf("SC_CLK_TCK")
        return (int(fields[11]) + int(fields[12])) / ticks
    except (OSError, ValueError, IndexError):
        return None


class Proc:
    """A child process with stdout/stderr in files, a background VmHWM poller and helpers to
    wait for a line, stop it with a signal (bounded) and read its ZENTRACK_SUMMARY."""

    def __init__(
        self,
        name: str,
        argv: Sequence[str],
        logdir: Path,
        kind: str | None = None,
        env: dict[str, str] | None = None,
    ) -> None:
        self.name = name
        self.kind = kind or name
        self.argv = list(argv)
        logdir.mkdir(parents=True, exist_ok=True)
        self.out_path = logdir / f"{name}.out"
        self.err_path = logdir / f"{name}.err"
        self._out = open(self.out_path, "wb")  # noqa: SIM115 - closed in wait()
        self._err = open(self.err_path, "wb")  # noqa: SIM115
        self.t_start = time.monotonic()
        # the one supervisor's start (deploy/launch/supervise.py): own process group, stdin
        # closed, SIGTERM when the benchmark dies
        self.p = spawn(
            self.argv, stdout=self._out, stderr=self._err, cwd=REPO,
            env={**os.environ, **(env or {})},
        )  # fmt: skip
        self.pid = self.p.pid
        self.hwm_kb = 0
        self.cpu_s = 0.0
        self._poll_stop = threading.Event()
        self._poller = threading.Thread(target=self._poll, daemon=True)
        self._poller.start()

    def _poll(self) -> None:
        while not self._poll_stop.is_set():
            h = vm_hwm_kb(self.pid)
            c = proc_cpu_s(self.pid)
            if h is None or self.p.poll() is not None:
                return
            self.hwm_kb = max(self.hwm_kb, h)
            if c is not None:
                self.cpu_s = c
            self._poll_stop.wait(0.2)

    def sample_now(self) -> None:
        h = vm_hwm_kb(self.pid)
        c = proc_cpu_s(self.pid)
        if h is not None:
            self.hwm_kb = max(self.hwm_kb, h)
        if c is not None:
            self.cpu_s = c

    def stdout(self) -> str:
        try:
            return self.out_path.read_text(errors="replace")
        except OSError:
            return ""

    def stderr(self) -> str:
        try:
            return self.err_path.read_text(errors="replace")
        except OSError:
            return ""

    def wait_line(self, tag: str, timeout: float) -> str:
        """Block until a stdout line contains ``tag``; raise if the process dies or times out."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in self.stdout().splitlines():
                if tag in line:
                    return line
            if self.p.poll() is not None:
                raise RuntimeError(
                    f"{self.name} exited ({self.p.returncode}) before {tag!r}:\n"
                    f"{self.stderr()[-3000:]}"
                )
            time.sleep(0.02)
        raise TimeoutError(f"{self.name}: no {tag!r} within {timeout} s:\n{self.stderr()[-3000:]}")

    def alive(self) -> bool:
        return self.p.poll() is None

    def signal(self, sig: int = _signal.SIGINT) -> None:
        if self.p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, sig)

    def _wait_for(self, timeout: float) -> None:
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.p.wait(timeout)

    def wait(self, timeout: float) -> int:
        """Wait (bounded); on timeout SIGTERM, then SIGKILL this process only (the one
        supervisor's escalation, deploy/launch/supervise.py)."""
        steps = ((None, timeout), (_signal.SIGTERM, 5.0), (_signal.SIGKILL, 5.0))
        escalate(lambda: [self] if self.alive() else [], Proc.signal, lambda _, t: self._wait_for(t), steps)
        rc = self.p.wait()
        self._poll_stop.set()
        self._out.close()
        self._err.close()
        return rc

    def stop(self, timeout: float = 10.0, sig: int = _signal.SIGINT) -> int:
        self.sample_now()
        self.signal(sig)
        return self.wait(timeout)

    def summaries(self) -> list[dict[str, Any]]:
        from zentrack.components.common import parse_summaries

        return parse_summaries(self.stdout())

    def result(self) -> dict[str, Any]:
        """The JSON after the BENCH_RESULT tag on stdout (a bench helper's answer)."""
        for line in reversed(self.stdout().splitlines()):
            if line.startswith(RESULT_TAG + " "):
                return json.loads(line[len(RESULT_TAG) + 1 :])
        raise RuntimeError(
            f"{self.name}: no {RESULT_TAG} line (rc {self.p.returncode}):\n{self.stderr()[-3000:]}"
        )


def zentrack_argv(*args: str) -> list[str]:
    return [PY, "-m", "zentrack", *args]


def helper_argv(*args: str) -> list[str]:
    return [PY, "-m", "bench._helpers", *args]


class Router:
    """``zentrack router`` on a free loopback port (scouting off) — the launcher's topology."""

    def __init__(self, logdir: Path, name: str = "router") -> None:
        self.port = free_port()
        self.endpoint = endpoint(self.port)
        self.proc = Proc(
            name,
            zentrack_argv("router", "--listen", self.endpoint, "--log-level", "WARNING"),
            logdir,
            kind="router",
        )
        self.proc.wait_line("ZENTRACK_READY", 30)

    def client_flags(self) -> list[str]:
        return ["--connect", self.endpoint, "--mode", "client"]

    def stop(self) -> None:
        self.proc.stop()

    def __enter__(self) -> Router:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()


def run_helper(name: str, args: Sequence[str], logdir: Path, timeout: float) -> dict[str, Any]:
    """Run a bench helper to completion and return its BENCH_RESULT."""
    p = Proc(name, helper_argv(*args), logdir)
    rc = p.wait(timeout)
    if rc != 0:
        raise RuntimeError(f"{name} failed (rc {rc}):\n{p.stderr()[-3000:]}")
    return p.result()


def stop_all(procs: Iterable[Proc], timeout: float = 10.0) -> dict[str, int]:
    """SIGINT every process first, then wait for each (bounded)."""
    procs = list(procs)
    for p in procs:
        p.sample_now()
        p.signal(_signal.SIGINT)
    return {p.name: p.wait(timeout) for p in procs}


def rel(path: Path) -> str:
    try:
        return str(path.relative_to(REPO))
    except ValueError:
        return str(path)


def fmt(x: Any, digits: int = 1) -> str:
    if x is None:
        return "—"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def print_table(title: str, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    from zentrack.analysis.table import left_of, text

    print(f"\n{title}")
    print(text([str(h) for h in header], [[fmt(c) for c in r] for r in rows], left_of(1), "  "))


# ---------------------------------------------------------------------------------------------
# interference: CPU used by processes that are not ours (other work on a shared machine)
# ---------------------------------------------------------------------------------------------


def _proc_table() -> dict[int, tuple[int, float, str, int]]:
    """pid -> (ppid, cpu s, comm, start time) of every process."""
    out = {}
    tck = os.sysconf("SC_CLK_TCK")
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            raw = Path(f"/proc/{d}/stat").read_text()
        except OSError:
            continue
        try:
            comm = raw[raw.index("(") + 1 : raw.rindex(")")]
            f = raw.rsplit(")", 1)[1].split()
            out[int(d)] = (int(f[1]), (int(f[11]) + int(f[12])) / tck, comm, int(f[19]))
        except (ValueError, IndexError):
            continue
    return out


def _steal_ticks() -> tuple[int, int]:
    """(steal, total) jiffies from /proc/stat."""
    try:
        f = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
        return f[7] if len(f) > 7 else 0, sum(f)
    except (OSError, ValueError):
        return 0, 0


def _busy_s() -> float:
    """CPU seconds the whole machine has been busy (user, nice, system, irq, softirq)."""
    try:
        f = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
        return (f[0] + f[1] + f[2] + f[5] + f[6]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return 0.0


def _cpu_with_children(pid: int) -> float | None:
    """utime + stime + cutime + cstime (s): a process and its reaped descendants."""
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return sum(int(x) for x in f[11:15]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


class Interference:
    """The CPU used by processes that are not this one or its descendants (tests or builds of
    other people on the same machine), and the VM's steal time.

    Foreign CPU = the machine's busy time (``/proc/stat``) minus ours, where ours = this
    process and every live descendant, each with its reaped children (``cutime``/``cstime``),
    sampled once a second — so short-lived foreign processes are counted too.  The names of
    the biggest foreign consumers are sampled per process (those alive at a sample)."""

    def __init__(self, interval: float = 1.0) -> None:
        self.interval = interval
        self.me = os.getpid()
        self.by_comm: dict[str, float] = {}
        self._stop = threading.Event()
        self._prev = _proc_table()
        self._steal0 = _steal_ticks()
        self._busy0 = _busy_s()
        self._ours0 = self._ours_total(self._prev)
        self.t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _is_ours(self, pid: int, table: dict[int, tuple[int, float, str, int]]) -> bool:
        seen = 0
        while pid > 1 and seen < 64:
            if pid == self.me:
                return True
            pid = table.get(pid, (1, 0.0, "", 0))[0]
            seen += 1
        return False

    def _ours_total(self, table: dict[int, tuple[int, float, str, int]]) -> float:
        total = 0.0
        for pid in table:
            if pid == self.me or self._is_ours(pid, table):
                c = _cpu_with_children(pid)
                if c is not None:
                    total += c
        return total

    def _sample(self) -> None:
        table = _proc_table()
        self._ours_last = self._ours_total(table)
        for pid, (_ppid, cpu, comm, start) in table.items():
            if pid == self.me or self._is_ours(pid, table):
                continue
            prev = self._prev.get(pid)
            d = cpu - prev[1] if prev is not None and prev[3] == start else 0.0
            if d > 0:
                comm = comm.split("/")[0]
                self.by_comm[comm] = self.by_comm.get(comm, 0.0) + d
        self._prev = table

    def _run(self) -> None:
        while not self._stop.wait(self.interval):
            self._sample()

    def report(self) -> dict[str, Any]:
        self._stop.set()
        self._thread.join()
        self._sample()
        wall = time.monotonic() - self.t0
        busy = _busy_s() - self._busy0
        # ours can only grow; a descendant that died unreaped between samples is lost, so
        # clamp at zero rather than report negative foreign time
        ours = max(0.0, self._ours_last - self._ours0)
        foreign = max(0.0, busy - ours)
        s1 = _steal_ticks()
        dt = s1[1] - self._steal0[1]
        top = sorted(self.by_comm.items(), key=lambda kv: -kv[1])[:5]
        return {
            "wall_s": round(wall, 1),
            "machine_busy_cores": round(busy / wall, 3) if wall else None,
            "ours_cores": round(ours / wall, 3) if wall else None,
            "foreign_cpu_s": round(foreign, 1),
            "foreign_cores_avg": round(foreign / wall, 3) if wall else None,
            "steal_pct": round(100 * (s1[0] - self._steal0[0]) / dt, 2) if dt else None,
            "top_foreign": {k: round(v, 1) for k, v in top},
        }


def wait_quiet(max_wait: float, threshold_cores: float = 0.1, window: float = 5.0) -> dict:
    """Wait (bounded) until other processes use < ``threshold_cores`` over ``window`` s."""
    t0 = time.monotonic()
    last = None
    while True:
        mon = Interference(interval=window / 2)
        time.sleep(window)
        last = mon.report()
        if last["foreign_cores_avg"] < threshold_cores or time.monotonic() - t0 > max_wait:
            return {"waited_s": round(time.monotonic() - t0, 1), "last_window": last}


class StallMonitor:
    """A sleeper process (``bench._helpers stalls``, any CPU, 5 ms sleeps) recording every
    oversleep > ``min_ms`` with its wall-clock time, to attribute missed deadlines to
    machine-wide pauses (the VM not running) rather than to the code under test."""

    def __init__(self, logdir: Path, min_ms: float = 25.0, max_s: float = 3600.0) -> None:
        self.proc = Proc(
            "stall_monitor",
            helper_argv(
                "stalls",
                "--cpu",
                "-1",
                "--sleep",
                "0.005",
                "--min-ms",
                str(min_ms),
                "--duration",
                str(max_s),
            ),
            logdir,
        )
        self.proc.wait_line(READY_TAG, 30)
        self.stalls: list[tuple[float, float]] = []

    def stop(self) -> list[tuple[float, float]]:
        self.proc.stop(timeout=30)
        self.stalls = [tuple(x) for x in self.proc.result()["stalls"]]
        return self.stalls

    @staticmethod
    def overlaps(stalls: list[tuple[float, float]], t0: float, t1: float) -> bool:
        """True when a stall [t, t + d + 5 ms] intersects [t0, t1] (wall-clock seconds)."""
        return any(t < t1 and t0 < t + d + 0.005 for t, d in stalls)


def clean_run(
    fn: Any, label: str = "", max_tries: int = 2, threshold: float = 0.15, quiet_wait: float = 60.0
) -> Any:
    """Run ``fn()`` while measuring the CPU other processes use; if they used more than
    ``threshold`` cores on average, wait (bounded) for a quiet machine and try again, at most
    ``max_tries`` times.  Returns the result of the least disturbed try, with its
    ``interference`` (and every try's) attached when the result is a dict."""
    tries = []
    for i in range(max_tries):
        if i:
            wait_quiet(quiet_wait, threshold_cores=threshold / 2)
        mon = Interference()
        res = fn()
        itf = mon.report()
        tries.append((itf["foreign_cores_avg"] or 0.0, res, itf))
        if (itf["foreign_cores_avg"] or 0.0) <= threshold:
            break
        print(
            f"  {label}: other processes used {itf['foreign_cores_avg']} cores; "
            f"{'retrying' if i + 1 < max_tries else 'keeping the least disturbed try'}",
            flush=True,
        )
    best = min(tries, key=lambda t: t[0])
    res = best[1]
    if isinstance(res, dict):
        res["interference"] = best[2]
        res["tries_foreign_cores"] = [t[0] for t in tries]
    return res
