"""``zentrack sweep`` on Dask: a real cluster (``dask scheduler`` and ``dask worker`` processes
on free loopback ports) survives a worker killed mid-sweep, a killed sweep resumes to the
same table, workers on two "hosts" (network namespaces) both run cells, and the in-process
cells agree with the launcher (the cross-check, which also catches a perturbed row).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from zentrack.deploy.experiments import sweep as sw
from zentrack.deploy.experiments.sweep import crosscheck, journal
from zentrack.deploy.experiments.sweep.cli import main as sweep_main

pytestmark = pytest.mark.integration

DASK = str(Path(sys.executable).with_name("dask"))

#: 24 cells of 20 s: long enough that a kill after the first results lands mid-sweep
ENGINE = """
name = "engine"
duration = 20.0
seeds = [0, 1, 2]
robots_per_launch = 8

[[controllers]]
label = "fixed k=1"
name = "fixed1"
law = "fixed"
params = { kx = 1.0, ky = 1.0 }

[[controllers]]
label = "paper"
law = "paper"

[[trajectories]]
label = "circle"
shape = "circle"

[[plants]]
label = "nominal"

[[plants]]
label = "P3-DX noise"
name = "dynn"
model = "dynamic"
noise_xy = 0.005
noise_theta = 0.005

[[offsets]]
label = "(0,0)"
name = "o0"

[[offsets]]
label = "(5,-3)"
name = "o5"
dx = 5.0
dy = -3.0
"""


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def wait_until(pred: Callable[[], bool], timeout: float, what: str) -> None:
    """Poll a condition on disk (the journal) until it holds."""
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def task_records(out: Path) -> list[dict[str, Any]]:
    return journal.read_journal(out / journal.JOURNAL)[1]


def table(out: Path) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = json.loads((out / "results.json").read_text())
    return rows


def kill_group(p: subprocess.Popen[bytes]) -> None:
    if p.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
    p.wait(timeout=10)


class Cluster:
    """A ``dask scheduler`` and ``dask worker`` processes (each its own process group)."""

    def __init__(self, folder: Path, host: str = "127.0.0.1") -> None:
        self.folder = folder
        self.host = host
        self.port = free_port()
        self.address = f"tcp://{host}:{self.port}"
        self.procs: list[subprocess.Popen[bytes]] = []
        self.workers: dict[str, subprocess.Popen[bytes]] = {}

    def _spawn(
        self, argv: list[str], name: str, env: dict[str, str] | None = None
    ) -> subprocess.Popen[bytes]:
        with open(self.folder / f"{name}.log", "wb") as f:
            p = subprocess.Popen(
                argv, stdin=subprocess.DEVNULL, stdout=f, stderr=subprocess.STDOUT,
                start_new_session=True, env=env,
            )  # fmt: skip
        self.procs.append(p)
        return p

    def scheduler(self, wrap: list[str] | None = None) -> None:
        wrap = wrap or []
        argv = [DASK, "scheduler", "--host", self.host, "--port", str(self.port)]
        self._spawn([*wrap, *argv, "--no-dashboard"], "scheduler")

    def worker(
        self, host: str = "127.0.0.1", wrap: list[str] | None = None, env: dict[str, str] | None = None
    ) -> str:
        # in a namespace of its own, any port is free; on loopback, one the OS handed out
        port = 40000 + len(self.workers) if wrap else free_port()
        wrap = wrap or []
        argv = [DASK, "worker", self.address, "--host", host, "--worker-port", str(port)]
        flags = ["--nthreads", "1", "--no-nanny", "--no-dashboard", "--death-timeout", "60"]
        addr = f"tcp://{host}:{port}"
        self.workers[addr] = self._spawn([*wrap, *argv, *flags], f"worker-{port}", env)
        return addr

    def close(self) -> None:
        for p in self.procs:
            kill_group(p)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """A scheduler and two workers on loopback; ``ensure()`` brings it back to two live
    workers (after a test killed one)."""
    from distributed import Client

    c = Cluster(tmp_path_factory.mktemp("dask"))
    try:
        c.scheduler()
        with Client(c.address, timeout=60) as client:

            def ensure(n: int = 2) -> None:
                live = [a for a, p in c.workers.items() if p.poll() is None]
                for _ in range(n - len(live)):
                    c.worker()
                client.wait_for_workers(n, timeout=60)

            c.ensure = ensure  # type: ignore[attr-defined]
            ensure()
            yield c
    finally:
        c.close()


@pytest.fixture(scope="module")
def engine_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    f = tmp_path_factory.mktemp("sweep") / "engine.toml"
    f.write_text(ENGINE)
    return f


@pytest.fixture(scope="module")
def reference(cluster: Any, engine_file: Path, tmp_path_factory: pytest.TempPathFactory):
    """The uninterrupted run's table (in process, no cross-check)."""
    cluster.ensure()
    out = tmp_path_factory.mktemp("ref")
    sd, _ = sw.load_sweep(engine_file)
    res = sw.run_sweep(sd, out, cluster=cluster.address, progress=False, cross_check=0.0)
    assert not res.interrupted and res.meta["status"]["failed"] == 0
    assert len(res.meta["engine"]["workers_used"]) == 2
    return table(out)


def cli(engine_file: Path, out: Path, cluster: Any, *flags: str) -> list[str]:
    return [
        *(str(engine_file), "--out", str(out), "--cluster", cluster.address),
        *("--cross-check", "0", "--no-progress", *flags),
    ]


# ---------------------------------------------------------------------------------------------
# pure parts: the sample, the comparison, the journal
# ---------------------------------------------------------------------------------------------


def test_the_cross_check_sample_covers_every_controller_and_trajectory():
    d, _ = sw.load_sweep(REPO_SWEEPS / "paper.toml")
    cases = [c for lc in sw.plan(d) for c in lc.cases]
    pick = crosscheck.sample(cases, 0.05)
    assert len(pick) == math.ceil(0.05 * len(cases))
    assert {(c.controller.name, c.trajectory.name) for c in pick} == {
        (c.controller.name, c.trajectory.name) for c in cases
    }
    assert [c.run for c in crosscheck.sample(cases, 0.05)] == [c.run for c in pick]
    assert len(crosscheck.sample(cases, 0.001)) == 18  # at least one per group
    assert crosscheck.sample(cases, 0.0) == []
    packed = crosscheck.launches(pick, d.robots_per_launch)
    assert sorted(c.run for lc in packed for c in lc.cases) == [c.run for c in pick]
    assert all(len({c.seed for c in lc.cases}) == 1 and lc.id.startswith("x-") for lc in packed)
    assert all(c.launch != "" and not c.launch.startswith("x-") for c in cases)  # copies


REPO_SWEEPS = Path(__file__).resolve().parent.parent / "deploy" / "sweeps"


def test_the_cross_check_launches_start_beside_the_cells_and_share_their_processes():
    """The paper sweep's tasks: its 3 cross-check launches are submitted at the start (not
    held until the cells are nearly done), ahead of the cells, on a worker's waiting thread
    (no CPU slot); each launch's robots share their processes, unless the sweep's
    ``[scenario]`` sets ``robots_per_process`` itself; the cells' tasks and their order are
    the plan's."""
    from zentrack.deploy.experiments.sweep import run as sweep_run

    d, _ = sw.load_sweep(REPO_SWEEPS / "paper.toml")
    launches = sw.plan(d)
    done: dict[str, set[str]] = {"cells": set(), "check": set(), "launch": set()}
    tasks = sweep_run._tasks(
        d, launches, Path("OUT"), done, through_processes=False, cross_check=0.05,
        logs=False, verify=False, retries=1, workers=2,
    )  # fmt: skip
    cells = [t for t in tasks if t.kind == "cells"]
    checks = [t for t in tasks if t.kind == "check"]
    assert [c.run for t in cells for c in t.cases] == list(range(540))  # plan order, each once
    assert [t.id for t in checks] == ["x-s0", "x-s1", "x-s2"]
    assert not any(t.computes for t in checks)
    assert min(t.priority for t in checks) > max(t.priority for t in cells)
    for t in checks:
        lc = t.args[1]
        assert lc.robots_per_process == lc.n
        assert sw.scenario_doc(d, lc)["robots_per_process"] == lc.n
    own, _ = sw.load_sweep(REPO_SWEEPS / "paper.toml", ["scenario.robots_per_process=1"])
    (xl, *_) = crosscheck.check_launches(own, [c for lc in launches for c in lc.cases], 0.05)
    assert xl.robots_per_process is None and sw.scenario_doc(own, xl)["robots_per_process"] == 1


def test_a_local_cluster_runs_a_cross_check_launch_beside_the_cells(tmp_path):
    """On a local cluster (one worker: its CPU slot and its LAUNCH slot): a cross-check launch
    of 2 robots runs in one sim and one trajectory process (a controller process per
    controller name), and its rows equal the in-process ones; the table is in run order."""
    doc = tomllib.loads(ENGINE)
    d, _ = sw.load_sweep(doc, ["duration=4.0", "seeds=[0]", "offsets=[{label='0'}]"])
    res = sw.run_sweep(d, tmp_path, workers=1, progress=False, cross_check=0.05)
    assert res.meta["cross_check"]["cells"] == 2 and res.meta["cross_check"]["mismatches"] == []
    assert [r["run"] for r in res.rows] == list(range(d.n_runs))
    checked = [r for r in res.rows if not math.isnan(r["inproc_dev"])]
    assert len(checked) == 2 and all(r["inproc_dev"] <= 1e-6 for r in checked)
    result = json.loads((tmp_path / "launches" / "x-s0" / "result.json").read_text())
    kinds = [c["kind"] for c in result["children"]]
    assert (kinds.count("sim"), kinds.count("trajectory"), kinds.count("controller")) == (1, 1, 2)
    assert sorted(result["robots_done"]) == sorted(r["robot"] for r in checked)


def test_the_journal_refuses_another_definition_and_drops_a_torn_line(tmp_path):
    d, _ = sw.load_sweep(tomllib.loads(ENGINE))
    mode = {"through_processes": False, "cross_check": 0.05, "logs": False}
    path = tmp_path / journal.JOURNAL
    j = journal.Journal(path, journal.header(d, mode), resume=False)
    back = j.append({"kind": "cells", "id": "a", "rows": [{"run": 0, "iae": math.nan}]})
    j.close()
    assert math.isnan(back["rows"][0]["iae"])
    with open(path, "a") as f:
        f.write('{"kind":"cells","id":"b","ro')  # a kill in the middle of a write
    head, recs = journal.read_journal(path)
    assert [r["id"] for r in recs] == ["a"]
    journal.check_resume(head, journal.header(d, mode), path)
    other, _ = sw.load_sweep(tomllib.loads(ENGINE), ["duration=5"])
    with pytest.raises(journal.ResumeError, match="definition differs"):
        journal.check_resume(head, journal.header(other, mode), path)
    with pytest.raises(journal.ResumeError, match="cross_check"):
        journal.check_resume(head, journal.header(d, {**mode, "cross_check": 0.5}), path)
    j = journal.Journal(path, journal.header(d, mode), resume=True)  # cuts the torn line
    j.append({"kind": "cells", "id": "c", "rows": []})
    j.close()
    assert [r["id"] for r in journal.read_journal(path)[1]] == ["a", "c"]


def test_resume_refuses_other_retries_or_verify(tmp_path):
    """``verify`` and ``retries`` are part of the journaled mode: a resume with others is
    refused before anything runs (no cluster is opened)."""
    d, _ = sw.load_sweep(tomllib.loads(ENGINE))
    mode = {
        "through_processes": True,
        "cross_check": None,
        "logs": False,
        "verify": True,
        "retries": 1,
    }
    journal.Journal(tmp_path / journal.JOURNAL, journal.header(d, mode), resume=False).close()
    kw: dict[str, Any] = {"resume": True, "progress": False, "through_processes": True}
    with pytest.raises(journal.ResumeError, match="retries 1 there, 0 now"):
        sw.run_sweep(d, tmp_path, retries=0, **kw)
    with pytest.raises(journal.ResumeError, match="verify True there, False now"):
        sw.run_sweep(d, tmp_path, verify=False, **kw)


# ---------------------------------------------------------------------------------------------
# on a real cluster
# ---------------------------------------------------------------------------------------------


def test_cross_checked_cells_agree_with_the_launcher_and_a_perturbed_row_is_caught(
    cluster, tmp_path
):
    cluster.ensure()
    doc = tomllib.loads(ENGINE)
    d, _ = sw.load_sweep(doc, ["duration=4.0", "seeds=[0]", "offsets=[{label='0'}]"])
    res = sw.run_sweep(
        d, tmp_path, cluster=cluster.address, progress=False, cross_check=0.05, logs=True
    )
    cc = res.meta["cross_check"]
    assert cc["cells"] == 2 and cc["mismatches"] == []  # one per controller × trajectory
    checked = [r for r in res.rows if not math.isnan(r["inproc_dev"])]
    assert len(checked) == 2 and all(r["inproc_dev"] <= 1e-6 for r in checked)
    # --logs: every in-process cell has the log the logger would have written
    from zentrack.analysis.report import analyze_run

    for r in res.rows:
        assert r["log"] == f"cells/{r['launch']}/{r['robot']}.mcap"
        (ar,) = analyze_run(tmp_path / r["log"], None)
        assert ar["robot"] == r["robot"] and abs(ar["iae"] - r["iae"]) <= 1e-9
    launched = {
        row["run"]: row for r in task_records(tmp_path) if r["kind"] == "check" for row in r["rows"]
    }
    assert launched.keys() == {r["run"] for r in checked}
    inproc = {r["run"]: r for r in res.rows}
    for run, lrow in launched.items():
        assert lrow["timeouts"] == 0 and lrow["lost"] == 0
        assert crosscheck.compare(inproc[run], lrow)[1] is None
        assert "iae differs" in str(
            crosscheck.compare(inproc[run], {**lrow, "iae": lrow["iae"] + 1e-3})[1]
        )
        assert "status failed" in str(
            crosscheck.compare(inproc[run], {**lrow, "status": "failed"})[1]
        )
        dev, why = crosscheck.compare(inproc[run], {**lrow, "final": math.nan})
        assert dev == math.inf and why is not None
    # a mismatch makes the row failed, with the reason
    run = next(iter(launched))
    rows = {run: dict(inproc[run])}
    bad = crosscheck.merge(rows, {run: {**launched[run], "kx": launched[run]["kx"] * 2}})
    assert bad and bad[0]["run"] == run and rows[run]["status"] == "failed"
    assert "cross-check through processes failed" in rows[run]["note"]


def test_a_worker_killed_mid_sweep_leaves_the_table_whole(
    cluster, engine_file, reference, tmp_path
):
    cluster.ensure()
    d, _ = sw.load_sweep(engine_file)
    got: dict[str, Any] = {}

    def go() -> None:
        got["res"] = sw.run_sweep(
            d, tmp_path, cluster=cluster.address, progress=False, cross_check=0.0
        )

    t = threading.Thread(target=go)
    t.start()
    try:
        wait_until(lambda: len(task_records(tmp_path)) >= 1, 60, "the first journaled cells")
        victim = task_records(tmp_path)[0]["worker"]
        n_before = len(task_records(tmp_path))
        os.killpg(cluster.workers[victim].pid, signal.SIGKILL)
        cluster.workers[victim].wait(timeout=10)
    finally:
        t.join(timeout=120)
    res = got["res"]
    assert not res.interrupted and res.meta["status"]["failed"] == 0
    recs = task_records(tmp_path)
    # the sweep went on after the kill, on the other worker (a result the victim sent just
    # before it died may still be journaled after the kill) …
    assert len(recs) > n_before and recs[-1]["worker"] != victim
    assert table(tmp_path) == reference  # … to the table of an uninterrupted run


def test_a_killed_sweep_resumes_to_the_same_table(cluster, engine_file, reference, tmp_path):
    cluster.ensure()
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "zentrack", "sweep", *cli(engine_file, out, cluster)]
    with open(tmp_path / "sweep.log", "wb") as f:
        p = subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        wait_until(lambda: len(task_records(out)) >= 2 or p.poll() is not None, 90, "2 tasks")
    finally:
        kill_group(p)
    k = len(task_records(out))
    assert k >= 2 and not (out / "results.json").exists(), (tmp_path / "sweep.log").read_text()
    with open(out / journal.JOURNAL, "a") as jf:
        jf.write('{"kind":"cells","id":"torn"')  # as if killed in the middle of a line

    # another definition into the same folder is refused, naming why (one line, exit 2)
    with pytest.raises(SystemExit, match="^2$"):
        sweep_main([*cli(engine_file, out, cluster), "--set", "duration=5", "--resume", str(out)])
    assert sweep_main([*cli(engine_file, out, cluster), "--resume", str(out)]) == 0
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["engine"]["resumed"] and meta["engine"]["tasks_journaled_before"] == k
    assert table(out) == reference


def test_workers_on_two_hosts_both_run_cells(rt, engine_file, tmp_path):
    with rt.two_hosts("q") as hosts:
        addr = rt.netlab.ADDRESSES
        c = Cluster(tmp_path, host=addr["robot"])
        try:
            c.scheduler(wrap=hosts.argv("robot", []))
            c.worker(addr["robot"], wrap=hosts.argv("robot", []))
            c.worker(addr["ws"], wrap=hosts.argv("ws", []))
            out = tmp_path / "out"
            flags = ["--set", "duration=6.0", "--workers", "2"]
            argv = [sys.executable, "-m", "zentrack", "sweep", *cli(engine_file, out, c), *flags]
            proc = subprocess.run(
                hosts.argv("robot", argv), capture_output=True, text=True, timeout=120
            )
            assert proc.returncode == 0, proc.stdout + proc.stderr
            used = {r["worker"].split("://")[1].split(":")[0] for r in task_records(out)}
            assert used == {addr["robot"], addr["ws"]}
            assert len(table(out)) == 24
        finally:
            c.close()


def test_two_tables_compare_cell_by_cell():
    a = [
        {"run": 0, "status": "ok", "iae": 1.0, "robot": "r"},
        {"run": 1, "status": "ok", "iae": 2.0},
    ]
    assert crosscheck.compare_tables(a, [dict(r) for r in a]) == (0.0, [])
    b = [{**a[0], "iae": 1.0 + 1e-9}, {**a[1], "status": "diverged"}, {"run": 2, "status": "ok"}]
    worst, bad = crosscheck.compare_tables(a, b)
    assert worst == pytest.approx(1e-9) and len(bad) == 2
    assert "status diverged" in bad[0] and "only in the second" in bad[1]
    assert "iae differs" in crosscheck.compare_tables(a, [{**a[0], "iae": 1.1}, a[1]])[1][0]


# ---------------------------------------------------------------------------------------------
# interrupted, and a worker that lacks a plugin
# ---------------------------------------------------------------------------------------------


def _sigint_ignored_in_child() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.parametrize("inherited", ["default", "ignored"])
def test_a_ctrl_c_keeps_every_finished_cell_and_reports_the_rest_not_run(
    engine_file, tmp_path, inherited
):
    """SIGINT to the sweep's process group (a Ctrl-C on its terminal, which also reaches the
    local cluster's workers) once cells are journaled: exit 130, the cells that ran are the
    journal's, the others ``not run`` — neither failed nor cross-check mismatches — and the
    summary says how many ran, were cross-checked, did not run; no worker traceback.
    ``ignored``: the sweep started with SIGINT ignored, as a shell starts a background job
    (``zentrack sweep … &`` in a script; a suite started that way failed here): it still
    stops on the signal."""
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "zentrack", "sweep", str(engine_file), "--out", str(out)]
    flags = ["--workers", "2", "--set", "seeds=[0, 1, 2, 3, 4, 5]", "--no-progress"]
    pre = _sigint_ignored_in_child if inherited == "ignored" else None
    p = subprocess.Popen(
        [*argv, *flags], stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
        start_new_session=True, text=True, preexec_fn=pre,
    )  # fmt: skip
    try:
        wait_until(lambda: len(task_records(out)) >= 1 or p.poll() is not None, 90, "cells")
        os.killpg(p.pid, signal.SIGINT)
        stdout, stderr = p.communicate(timeout=120)
    finally:
        kill_group(p)
    assert p.returncode == 130, stdout + stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    rows = table(out)
    meta = json.loads((out / "sweep.json").read_text())
    journaled = {
        row["run"] for r in task_records(out) if r["kind"] == "cells" for row in r["rows"]
    }
    ran = [r for r in rows if r["status"] != "not run"]
    not_run = [r for r in rows if r["status"] == "not run"]
    assert {r["run"] for r in ran} == journaled and len(rows) == 48
    assert not_run, "interrupted before the end"  # 48 cells take far longer than a signal
    assert all(r["note"] == "interrupted before it ran" for r in not_run)
    assert meta["interrupted"] and meta["status"]["failed"] == 0
    assert meta["status"]["not run"] == len(not_run)
    cc = meta["cross_check"]
    assert cc["mismatches"] == [] and cc["sampled"] == 3
    assert meta["cells"] == {
        "ran": len(ran),
        "cross_checked": cc["cells"],
        "not_run": len(not_run),
    }
    assert "(INTERRUPTED)" in stdout and "0 mismatches" in stdout, stdout
    assert f"cells: {len(ran)} of 48 ran, {cc['cells']} cross-checked, {len(not_run)} not run" in (
        stdout
    )
    assert "difference inf" not in stdout and "failed 0" in stdout


#: a plugin with one law (the layout pip gives, as in test_plugins.py)
PLUGIN = """
from dataclasses import dataclass

from zentrack.control.kinematics import A_DEFAULT, BasePose, point_h
from zentrack.control.laws import Law, LawOutput, eq6


@dataclass(frozen=True)
class P:
    k: float = 1.0
    ix: float = 25.0
    iy: float = 25.0
    a: float = A_DEFAULT


@dataclass(frozen=True)
class S:
    pass


def step(p, s, pose, ref):
    hx, hy = point_h(BasePose(pose.x, pose.y, pose.theta), p.a)
    ex, ey = ref.x - hx, ref.y - hy
    v, w = eq6(pose.theta, ex, ey, ref.vx, ref.vy, p.k, p.k, p.ix, p.iy, p.a)
    return LawOutput(v, w, ex, ey, p.k, p.k, {}), s


STEADY = Law("steady", P, lambda p: S(), step, "fixed gain k, a plugin's")
"""

PLUGIN_SWEEP = """
name = "plugin"
duration = 4.0
seeds = [0, 1, 2, 3, 4, 5, 6, 7]
robots_per_launch = 2

[[controllers]]
label = "steady"
law = "steady"

[[trajectories]]
label = "circle"
shape = "circle"

[[plants]]
label = "nominal"

[[plants]]
label = "P3-DX"
name = "dyn"
model = "dynamic"
"""


def test_a_worker_without_the_plugin_is_named_in_the_failure(tmp_path):
    """A running cluster of two workers, the plugin (a law) installed for the sweep and one
    worker but not the other: the cells that land on the other fail, and the failure names
    that worker's address; the plugin's worker runs its cells."""
    site = tmp_path / "site"
    (site / "zt_steady").mkdir(parents=True)
    (site / "zt_steady" / "__init__.py").write_text(PLUGIN)
    info = site / "zt_steady-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: zt-steady\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text("[zentrack.laws]\nsteady = zt_steady:STEADY\n")
    with_plugin = {**os.environ, "PYTHONPATH": str(site)}
    bare = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    f = tmp_path / "plugin.toml"
    f.write_text(PLUGIN_SWEEP)
    c = Cluster(tmp_path)
    try:
        c.scheduler()
        has = c.worker(env=with_plugin)
        lacks = c.worker(env=bare)
        out = tmp_path / "out"
        argv = [sys.executable, "-m", "zentrack", "sweep", *cli(f, out, c), "--workers", "2"]
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=180, env=with_plugin)
    finally:
        c.close()
    assert proc.returncode == 1, proc.stdout + proc.stderr
    rows = table(out)
    by_worker = {
        row["run"]: r["worker"] for r in task_records(out) if r["kind"] == "cells" for row in r["rows"]
    }
    failed = [r for r in rows if r["status"] == "failed"]
    assert failed and all(r["run"] not in by_worker for r in failed)  # their tasks raised
    assert all(f"on worker {lacks}" in r["note"] and "steady" in r["note"] for r in failed), failed
    assert by_worker and set(by_worker.values()) == {has}
    assert all(r["status"] != "failed" for r in rows if r["run"] in by_worker)
    assert f"on worker {lacks}" in proc.stdout  # the summary's failed rows say where
