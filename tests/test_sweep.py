"""``zentrack sweep``: the sweep definition, the plan, the TOML it writes, the status rules,
and one tiny sweep through the real processes (launcher, router, logger, sim, controllers).
"""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
import sys
import threading
import time
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from zentrack.analysis.table import EMPTY
from zentrack.config.scenario import load_scenario
from zentrack.deploy.experiments import sweep as sw
from zentrack.deploy.experiments.sweep import grid as pl
from zentrack.deploy.experiments.sweep import launches, outputs, progress
from zentrack.deploy.experiments.sweep import rows as cl

REPO = Path(__file__).resolve().parent.parent
SWEEPS = REPO / "deploy" / "sweeps"

TINY = """
name = "tiny"
duration = 8.0
seeds = [0]
robots_per_launch = 4

[[controllers]]
label = "fixed k=1"
name = "fixed1"
law = "fixed"
params = { kx = 1.0, ky = 1.0 }

[[controllers]]
label = "paper"
law = "paper"

[[trajectories]]
label = "lissajous"
shape = "lissajous"

[[plants]]
label = "nominal"

[[plants]]
label = "P3-DX"
name = "dyn"
model = "dynamic"

[[offsets]]
label = "(0,0)"
name = "o0"

[[offsets]]
label = "(5,-3)"
name = "o5"
dx = 5.0
dy = -3.0
"""


def tiny_doc() -> dict:
    return tomllib.loads(TINY)


# ---------------------------------------------------------------------------------------------
# definition, plan, TOML
# ---------------------------------------------------------------------------------------------


def test_shipped_sweeps_load_and_plan():
    for f in sorted(SWEEPS.glob("*.toml")):
        d, _ = sw.load_sweep(f)
        launches = sw.plan(d)
        sw.check_plan(d, launches)  # every generated scenario types with the scenario loader
        assert sum(lc.n for lc in launches) == d.n_runs
        assert all(lc.n <= d.robots_per_launch for lc in launches)
    d, _ = sw.load_sweep(SWEEPS / "paper.toml")
    # the acceptance grid: >= 4 controllers x 3 trajectories x >= 5 plants x 3 seeds
    assert len(d.controllers) >= 4 and len(d.trajectories) == 3
    assert len(d.plants) >= 5 and len(d.seeds) == 3
    laws = {c.law for c in d.controllers}
    assert {"fixed", "paper", "mit", "fl"} <= laws


def test_base_inherits_and_overrides():
    d, _ = sw.load_sweep(SWEEPS / "translation.toml")
    base, _ = sw.load_sweep(SWEEPS / "paper.toml")
    assert d.name == "translation"
    assert d.controllers == base.controllers  # inherited
    assert [o.label for o in d.offsets] == ["(0,0)", "(5,-3)", "(100,-50)"]  # replaced
    assert d.seeds == (0,)


def test_plan_packs_by_seed_and_names_robots():
    doc = tiny_doc()
    doc["seeds"] = [3, 4]
    doc["robots_per_launch"] = 3
    d = sw.parse_sweep(doc)
    launches = sw.plan(d)
    assert d.n_runs == 16
    assert {lc.seed for lc in launches} == {3, 4}
    for lc in launches:
        assert all(c.seed == lc.seed for c in lc.cases)
        assert lc.n <= 3
    robots = [c.robot for lc in launches for c in lc.cases]
    assert len(set(robots)) == 8  # the same robots per seed, in different launches
    runs = [c.run for lc in launches for c in lc.cases]
    assert runs == list(range(16))
    c = launches[0].cases[0]
    assert c.robot == "lissajous-o0-nominal-fixed1"


def test_offset_moves_the_trajectory_centre():
    d = sw.parse_sweep(tiny_doc())
    docs = [sw.scenario_doc(d, lc) for lc in sw.plan(d)]
    robots = [r for doc in docs for r in doc["robots"]]
    moved = [r for r in robots if "-o5-" in r["name"]]
    assert len(moved) == 4 and all(r["trajectory"]["cx"] == 5.0 for r in moved)
    assert all(r["trajectory"]["cy"] == -3.0 for r in moved)
    assert all("cx" not in r["trajectory"] for r in robots if "-o0-" in r["name"])
    assert all(doc["timing"] == "lockstep" and doc["seed"] == 0 for doc in docs)


def test_to_toml_round_trips_through_tomllib_and_the_loader(tmp_path):
    d = sw.parse_sweep(tiny_doc())
    for lc in sw.plan(d):
        doc = sw.scenario_doc(d, lc)
        text = sw.to_toml(doc)
        assert tomllib.loads(text) == doc
        f = tmp_path / f"{lc.id}.toml"
        f.write_text(text)
        sc = load_scenario(f)
        assert [r.name for r in sc.robots] == [c.robot for c in lc.cases]
    raw = tiny_doc()
    assert tomllib.loads(sw.to_toml(raw)) == raw  # a sweep document too
    with pytest.raises(sw.SweepError):
        sw.to_toml({"x": math.nan})


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda d: d.pop("controllers"), "controllers"),
        (lambda d: d["controllers"][0].update(law=3), r"controllers\[0\]\.law"),
        (lambda d: d["controllers"][1].update(name="fixed1"), "duplicate name"),
        (lambda d: d.update(seeds=[]), "seeds"),
        (lambda d: d.update(bogus=1), "bogus: unknown field"),
        (lambda d: d["offsets"][0].update(dz=1.0), r"offsets\[0\]\.dz"),
        (lambda d: d.update(scenario={"seed": 1}), r"scenario\.seed"),
        (lambda d: d["plants"][1].update(name="bad name"), r"plants\[1\]\.name"),
    ],
)
def test_bad_definitions_name_the_field(edit, match):
    doc = tiny_doc()
    edit(doc)
    with pytest.raises(sw.SweepError, match=match):
        sw.parse_sweep(doc)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.update(seeds=[]), "seeds: expected a list of at least 1, got []"),
        (lambda d: d.update(seeds="x"), "seeds: expected an integer or a list, got 'x'"),
        (lambda d: d.update(seeds=[1, 1]), "seeds: duplicates in [1, 1]"),
        (lambda d: d.update(robots_per_launch=0), "robots_per_launch: must be >= 1, got 0"),
        (lambda d: d.update(duration=0), "duration: must be > 0, got 0"),
        (lambda d: d.update(status={"x": 1}), "status.x: unknown field"),
        (
            lambda d: d.update(status={"diverged_max": math.nan}),
            "status.diverged_max: must be finite",
        ),
        (lambda d: d.update(offsets=[{"dx": "a"}]), "offsets[0].dx: expected a number, got 'a'"),
        (
            lambda d: d["trajectories"][0].update(label=3),
            "trajectories[0].label: expected a string",
        ),
        (lambda d: d["controllers"][0].update(params=3), "controllers[0].params: expected a table"),
        (lambda d: d.update(controllers=[3]), "controllers[0]: expected a table, got 3"),
        (lambda d: d.pop("trajectories"), "trajectories: at least one [[trajectories]] table"),
    ],
)
def test_definition_messages_give_the_reason(edit, message):
    doc = tiny_doc()
    edit(doc)
    with pytest.raises(sw.SweepError) as e:
        sw.parse_sweep(doc)
    assert str(e.value).startswith(message), str(e.value)


def test_a_single_seed_and_the_default_axes():
    doc = tiny_doc()
    doc["seeds"] = 3
    doc.pop("plants", None)
    doc.pop("offsets", None)
    d = sw.parse_sweep(doc)
    assert d.seeds == (3,)
    assert [(p.label, p.name, p.fields) for p in d.plants] == [("nominal", "nominal", {})]
    assert [(o.label, o.fields) for o in d.offsets] == [("0,0", {"dx": 0.0, "dy": 0.0})]


def test_bad_law_params_are_caught_before_anything_runs():
    doc = tiny_doc()
    doc["controllers"][0]["params"] = {"kz": 1.0}
    d = sw.parse_sweep(doc)
    with pytest.raises(sw.SweepError, match="kz"):
        sw.check_plan(d, sw.plan(d))


def test_classify():
    th = sw.Thresholds(diverged_max=5.0, unconverged_final=1.0)
    base = {"iae": 3.0, "rms": 0.5, "max": 2.2, "final": 0.01, "kx": 1.0, "ky": 1.0, "rho0": 2.2}
    assert sw.classify(base, th) == ("ok", "")
    assert sw.classify({**base, "final": 1.5}, th)[0] == "unconverged"
    assert sw.classify({**base, "final": 2.5}, th)[0] == "diverged"  # ends further than ρ(0)
    assert sw.classify({**base, "max": 6.0}, th)[0] == "diverged"
    assert sw.classify({**base, "ky": math.nan}, th)[0] == "diverged"
    assert sw.classify({**base, "iae": math.inf}, th)[0] == "diverged"


# ---------------------------------------------------------------------------------------------
# one tiny sweep through the real processes
# ---------------------------------------------------------------------------------------------


@pytest.mark.integration
def test_tiny_sweep_through_the_launcher(tmp_path):
    f = tmp_path / "tiny.toml"
    f.write_text(TINY)
    out = tmp_path / "out"
    t0 = time.monotonic()
    proc = subprocess.run(
        [
            *(sys.executable, "-m", "zentrack", "sweep", str(f), "--out", str(out)),
            *("--through-processes", "--workers", "2"),
        ],
        capture_output=True,
        text=True,
        timeout=150,
    )
    wall = time.monotonic() - t0
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "8/8 runs" in proc.stderr  # the progress bar
    assert "status: ok 6, unconverged 0, diverged 2, failed 0" in proc.stdout

    # the combined table: one row per grid point, in CSV, JSON and Markdown
    with open(out / "results.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 8
    assert tuple(table[0]) == sw.COLUMNS
    rows = json.loads((out / "results.json").read_text())
    assert [r["run"] for r in rows] == list(range(8))
    md = (out / "results.md").read_text()
    assert md.count("| lissajous |") == 8
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["runs"] == 8 and meta["launches"] == 2 and meta["jobs"] == 2
    assert meta["wall_s"] <= wall
    # the figure beside the tables: the IAE per cell, every cell checked (in process again)
    assert (out / "results_iae.png").read_bytes()[:4] == b"\x89PNG"
    root = ET.parse(out / "results_iae.svg").getroot()
    text = ["".join(e.itertext()) for e in root.iter() if e.tag.endswith("text")]
    for want in ("trajectory lissajous", "fixed k=1", "paper", "cross-checked through the processes"):
        assert want in text, (want, text)
    assert text.count("diverged") == 2

    # every run has a log that holds its robot, and the processes equal the in-process core
    from zentrack.analysis.log import read_log

    logs = {}
    for r in rows:
        p = out / r["log"]
        assert p.exists(), r
        logs.setdefault(p, read_log(p))
        assert r["robot"] in logs[p].robots
        assert r["inproc_dev"] == 0.0
        assert r["timeouts"] == 0 and r["lost"] == 0
    assert len(logs) == 2  # two launches, one MCAP each

    # statuses: the printed MIT rule on the translated Lissajous curve diverges
    by = {(r["controller"], r["offset"], r["plant"]): r for r in rows}
    for plant in ("nominal", "P3-DX"):
        bad = by[("paper", "(5,-3)", plant)]
        assert bad["status"] == "diverged", bad
        assert bad["max"] > 5.0 and "max ρ" in bad["note"]
        assert min(bad["kx_min"], bad["ky_min"]) < 0  # a negative gain pushed it away
        assert by[("paper", "(0,0)", plant)]["status"] == "ok"
        for off in ("(0,0)", "(5,-3)"):
            ok = by[("fixed k=1", off, plant)]
            assert ok["status"] == "ok" and ok["final"] < 0.05
    # the fixed gain does not notice the translation
    a, b = by[("fixed k=1", "(0,0)", "nominal")], by[("fixed k=1", "(5,-3)", "nominal")]
    assert abs(a["iae"] - b["iae"]) < 1e-9

    # a grid point whose robot is not in the log is reported failed, not dropped
    d = sw.parse_sweep(tiny_doc())
    lc = sw.plan(d)[0]
    ghost = sw.Case(
        99, d.controllers[0], d.trajectories[0], d.plants[0], d.offsets[0], 0, "ghost", lc.id
    )
    lc.cases.append(ghost)
    oc = sw.LaunchOutcome(lc.id, lc.n, rc=0)
    got = sw.analyze_launch(d, lc, out / "launches" / lc.id, oc, out, verify=False)
    assert got[-1]["status"] == "failed" and "no data" in got[-1]["note"]
    assert [g["status"] for g in got[:-1]] == [r["status"] for r in rows if r["launch"] == lc.id]


# ---------------------------------------------------------------------------------------------
# the package's seams, as data: plan, classify, outputs, progress, the launcher's result file
# ---------------------------------------------------------------------------------------------


def test_plan_of_a_small_grid_as_data():
    d = sw.parse_sweep(tiny_doc())
    launches = sw.plan(d)
    assert [(lc.id, lc.seed, lc.n) for lc in launches] == [("s0-01", 0, 4), ("s0-02", 0, 4)]
    rows = pl.plan_rows(launches)
    assert [r["run"] for r in rows] == list(range(8))
    assert rows[0] == {
        "run": 0,
        "controller": "fixed k=1",
        "law": "fixed",
        "params": '{"kx": 1.0, "ky": 1.0}',
        "trajectory": "lissajous",
        "offset": "(0,0)",
        "plant": "nominal",
        "seed": 0,
        "robot": "lissajous-o0-nominal-fixed1",
        "launch": "s0-01",
    }
    text = pl.plan_text(d, launches)
    assert text.splitlines()[0] == "sweep tiny: 8 runs in 2 launches"
    assert text.splitlines()[1].startswith(
        "  s0-01: seed 0, 4 robots: lissajous-o0-nominal-fixed1, "
    )
    assert text.endswith("\n") and len(text.splitlines()) == 3
    # the defaults go under each robot; the robot's own fields win
    doc = tiny_doc()
    doc["defaults"] = {"plant": {"v_max": 0.5}, "name": "ignored"}
    d = sw.parse_sweep(doc)
    c = sw.plan(d)[0].cases[0]
    r = pl.robot_table(d, c)
    assert r["name"] == c.robot and r["plant"] == {"v_max": 0.5}
    r["plant"]["v_max"] = 9.0
    assert d.defaults["plant"]["v_max"] == 0.5  # nothing shared with the definition


def _row(**kw):
    base = {"iae": 3.0, "rms": 0.5, "max": 2.2, "final": 0.01, "kx": 1.0, "ky": 1.0, "rho0": 2.2}
    return {**base, "timeouts": 0, "lost": 0, "inproc_dev": 0.0, **kw}


def test_classify_rows_with_the_harness_checks():
    th = sw.Thresholds()
    ok = cl.judge(_row(), [], th, [])
    assert (ok["status"], ok["note"]) == ("ok", "")
    probs = cl.harness_problems(_row(timeouts=2, lost=3), ["r1/controller: exit 1"], 80, 81)
    assert probs == [
        "r1/controller: exit 1",
        "run cut short (80 of 81 ticks)",
        "2 lockstep timeouts",
        "3 messages missing from the log",
    ]
    bad = cl.judge(_row(max=9.0), probs, th, [])
    assert bad["status"] == "failed" and bad["note"] == "; ".join(probs)  # before any rule
    assert cl.harness_problems(_row(), [], 81, 81) == []
    dev = cl.judge(_row(inproc_dev=0.01), [], th, [{"rc": 1, "failures": [], "folder": "x.a1"}])
    assert dev["status"] == "ok"
    assert (
        dev["note"] == "differs from the in-process run by 0.01; launch retried (exit 1; see x.a1)"
    )
    assert cl.judge(_row(final=1.5), [], th, [])["status"] == "unconverged"

    oc = launches.LaunchOutcome("s0", 2, rc=0, failures=["r1/sim: exit 1", "router: exit 1"])
    assert cl.launch_problems(oc, {"r1", "r2"}) == ["router: exit 1"]
    assert cl.launch_problems(launches.LaunchOutcome("s0", 2, rc=130), set()) == [
        "launch exit 130 (interrupted)"
    ]
    assert cl.launch_problems(launches.LaunchOutcome("s0", 2, rc=1), set()) == ["launch exit 1"]
    assert cl.max_deviation({"iae": 1.0, "max": 2.0}, {"iae": 1.5, "max": 2.0}) == 0.5
    assert cl.max_deviation({"iae": 1.0}, {"iae": math.nan}) == math.inf
    # a number on exactly one side (None or no value on the other) is a difference too
    assert cl.max_deviation({"iae": 1.0}, {"iae": None}) == math.inf
    assert cl.max_deviation({"iae": 1.0, "max": 2.0}, {"max": 2.0}, ("iae", "max")) == math.inf
    assert cl.max_deviation({"iae": None, "max": 2.0}, {"max": 2.0}, ("iae", "max")) == 0.0


def test_a_raising_cell_fails_only_itself(monkeypatch):
    from zentrack.deploy.experiments.sweep import cells

    d = sw.parse_sweep(tiny_doc())
    lc = sw.plan(d)[0]
    assert lc.n >= 2
    bad = lc.cases[0].robot
    real = cells.simulate_one

    def flaky(sc, robot):
        if robot.name == bad:
            raise RuntimeError("boom")
        return real(sc, robot)

    monkeypatch.setattr(cells, "simulate_one", flaky)
    rows = sw.run_cells(d, lc.id, lc.seed, lc.cases)
    assert [r["robot"] for r in rows] == [c.robot for c in lc.cases]
    assert rows[0]["status"] == "failed" and "RuntimeError: boom" in rows[0]["note"]
    assert set(rows[0]) == set(sw.COLUMNS)
    assert all(r["status"] != "failed" for r in rows[1:])


def test_failed_rows_hold_every_column(tmp_path):
    d = sw.parse_sweep(tiny_doc())
    c = sw.plan(d)[0].cases[0]
    row = sw.failed_row(c, "no log", tmp_path / "launches" / c.launch, tmp_path)
    assert set(row) == set(sw.COLUMNS)
    assert row["status"] == "failed" and row["note"] == "no log"
    assert all(math.isnan(row[k]) for k in sw.METRICS)
    assert row["log"] == f"launches/{c.launch}/run.mcap" and row["counters"] == ""


def test_outputs_round_trip_and_tables(tmp_path):
    d = sw.parse_sweep(tiny_doc())
    cases = [c for lc in sw.plan(d) for c in lc.cases]
    rows = [sw.failed_row(c, "a|b", tmp_path, tmp_path) for c in cases]
    rows[0] = {**rows[0], "status": "ok", "iae": 1.25, "note": ""}
    meta = outputs.sweep_meta(
        d,
        rows,
        launches=2,
        launch_stats=[launches.LaunchOutcome("s0-01", 4, rc=0, wall_s=3.0, ticks_s=1.0)],
        jobs=2,
        wall_s=4.0,
        started="2025-01-01T00:00:00+00:00",
        interrupted=False,
        argv=["zentrack", "sweep", "tiny.toml"],
        host={
            "cpu_count": 2,
            "host": "h",
            "platform": "p",
            "python": "3",
            "zentrack_version": "0",
        },
    )
    assert meta["status"] == {"ok": 1, "unconverged": 0, "diverged": 0, "failed": 7}
    assert meta["inproc_dev_max"] is None and meta["launch_stats"][0]["wall_s"] == 3.0
    outputs.write_outputs(d, rows, tmp_path, meta)
    back, meta2 = sw.load_results(tmp_path)
    assert math.isnan(back[1]["iae"]) and back[0]["iae"] == 1.25 and back[1]["counters"] == ""
    assert meta2["definition"]["seeds"] == [0]
    md = (tmp_path / "results.md").read_text()
    assert "| controller | ok | unconverged | diverged | failed |\n|---|---:|---:|---:|---:|" in md
    assert "| fixed k=1 | 1 | 0 | 0 | 3 |" in md
    assert "a\\|b" in md  # a | in a cell is escaped
    # a failed row's metrics: the tables' one empty value, never a blank cell
    (failed_line, *_) = (ln for ln in md.splitlines() if "a\\|b" in ln)
    assert f"| {EMPTY} |" in failed_line and "|  |" not in failed_line, failed_line
    with open(tmp_path / "results.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert table[0]["iae"] == "1.25" and table[1]["iae"] == ""
    text = outputs.summary_text(outputs.SweepResult(rows, meta, tmp_path))
    assert "status: ok 1, unconverged 0, diverged 0, failed 7" in text
    assert "per launch: 3.0 s wall on average (of which ticking 1.0 s" in text


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_off_a_terminal_writes_a_line_now_and_then():
    """In a log (not a terminal) the meter is a line each STEP (10 %) of the runs or EVERY_S
    after the last line — about ten lines for a sweep, never one per task nor a worker's
    address; ``verbose``: a line per task, with its note."""
    now = [0.0]
    s = io.StringIO()
    p = progress.Progress(540, 108, stream=s, clock=lambda: now[0])
    for i in range(108):
        p.task_done(f"t{i}", 5, f"cells t{i} on tcp://127.0.0.1:4{i:04d}")
    p.close()
    lines = s.getvalue().splitlines()
    assert len(lines) == 10 and "\r" not in s.getvalue()
    assert "55/540 runs, 11/108 tasks" in lines[0] and "540/540 runs, 108/108 tasks" in lines[-1]
    assert not any("tcp://" in line for line in lines)
    # a slow stretch: a line EVERY_S after the last one, though no STEP was crossed
    s = io.StringIO()
    p = progress.Progress(540, 108, stream=s, clock=lambda: now[0])
    p.task_done("a", 5)
    now[0] += progress.EVERY_S - 1
    p.task_done("b", 5)
    assert s.getvalue() == ""
    now[0] += 1
    p.task_done("c", 5)
    assert s.getvalue().splitlines()[-1].split("]")[1].startswith(" 15/540 runs, 3/108 tasks")
    p.close()  # the last state, once
    assert len(s.getvalue().splitlines()) == 1

    s = io.StringIO()
    p = progress.Progress(8, 2, stream=s, verbose=True)
    p.set("s0-01", 3)
    p.draw()
    assert s.getvalue() == ""  # nothing between tasks
    p.task_done("s0-01", 4, "s0-01: exit 0, 3.0 s")
    p.set("s0-02", 9)  # never past the total
    p.task_done("s0-02", 4, "s0-02: exit 0, 3.1 s")
    p.close()
    lines = s.getvalue().splitlines()
    assert len(lines) == 2
    assert "4/8 runs, 1/2 tasks" in lines[0] and lines[0].endswith("  s0-01: exit 0, 3.0 s")
    assert "8/8 runs, 2/2 tasks" in lines[1] and "ETA" in lines[1]

    quiet = io.StringIO()
    p = progress.Progress(8, 2, enabled=False, stream=quiet)
    p.set("a", 3)
    p.task_done("a", 4, "a")
    p.note("interrupted")
    p.close()
    assert quiet.getvalue() == ""

    tty = _Tty()
    p = progress.Progress(8, 2, stream=tty)
    p.task_done("a", 8, "not shown on a terminal")
    p.close()
    assert "8/8 runs, 1/2 tasks" in tty.getvalue() and "not shown" not in tty.getvalue()


def test_read_result_and_the_launch_command(tmp_path):
    assert launches.read_result(tmp_path) == (0, None, [])
    (tmp_path / "result.json").write_text("{not json")
    assert launches.read_result(tmp_path) == (0, None, [])
    (tmp_path / "result.json").write_text(
        json.dumps({"robots_done": ["a", "b"], "run_s": 2.5, "failures": ["a/sim: exit 1"]})
    )
    assert launches.read_result(tmp_path) == (2, 2.5, ["a/sim: exit 1"])
    argv = launches.launch_argv(tmp_path / "s0.toml", tmp_path / "s0", "WARNING")
    assert argv[1:4] == ["-m", "zentrack", "launch"] and "--lockstep" in argv
    assert argv[argv.index("--out") + 1] == str(tmp_path / "s0")


def test_a_stopped_launch_raises_instead_of_returning_rows(tmp_path):
    """``stop()`` true while the launcher runs (the worker is closing, the task is no longer
    wanted): the launch raises, so no partial rows can be journaled as a finished launch."""
    d = sw.parse_sweep(tiny_doc())
    lc = sw.plan(d)[0]
    with pytest.raises(sw.LaunchStopped, match=f"launch {lc.id} stopped"):
        launches.run_launch(d, lc, tmp_path, verify=False, retries=1, stop=lambda: True)
    assert (tmp_path / "launches" / lc.id).is_dir()  # the stopped attempt's folder is kept
    assert not list((tmp_path / "launches").glob("*.attempt*"))  # and it is not retried


_STARTED, _SAW_STOP = threading.Event(), threading.Event()


def _polling_task() -> None:
    from zentrack.deploy.experiments.sweep import engine

    _STARTED.set()
    while not engine.worker_closing():
        time.sleep(0.02)  # the polled stop of a long task (as _attempt's POLL_S)
    _SAW_STOP.set()


def test_a_cancelled_task_is_told_to_stop():
    """On a worker that stays up (a running cluster), ``worker_closing`` turns true once the
    task's future is cancelled: the worker's state of the key is ``cancelled``."""
    from distributed import Client, LocalCluster

    from zentrack.deploy.experiments.sweep import engine

    assert not engine.worker_closing()  # outside a worker
    _STARTED.clear()
    _SAW_STOP.clear()
    with (
        LocalCluster(
            n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        fut = client.submit(_polling_task, pure=False)
        assert _STARTED.wait(30)
        assert not _SAW_STOP.is_set()
        fut.cancel()
        assert _SAW_STOP.wait(30)


# ---------------------------------------------------------------------------------------------
# an interrupted sweep's table, the command's refusals and its output into a closed pipe
# ---------------------------------------------------------------------------------------------


def test_a_cross_check_without_its_in_process_cell_is_not_run_not_a_mismatch(tmp_path):
    """Interrupted after a cross-check launch ended but before its cells ran in process: those
    cells are ``not run`` (no row to compare, so no mismatch, no ``inf``), not ``failed``."""
    from zentrack.deploy.experiments.sweep import crosscheck, run

    d = sw.parse_sweep(tiny_doc())
    plan = sw.plan(d)
    cases = [c for lc in plan for c in lc.cases]
    (xl,) = crosscheck.launches(crosscheck.sample(cases, 0.5), d.robots_per_launch)
    ran = plan[0]  # one launch's cells ran in process
    recs = [
        {"kind": "cells", "id": ran.id, "rows": sw.run_cells(d, ran.id, ran.seed, ran.cases)},
        {"kind": "check", "id": xl.id, "rows": sw.run_cells(d, xl.id, xl.seed, xl.cases)},
    ]
    rows, _, bad, counts = run._assemble(d, plan, tmp_path, recs, {}, True, False, 0.5)
    assert bad == []
    assert counts == {"ran": 4, "cross_checked": 2, "not_run": 4, "sampled": 4}
    not_run = [r for r in rows if r["launch"] != ran.id]
    assert {r["status"] for r in not_run} == {cl.NOT_RUN}
    assert all(r["note"] == "interrupted before it ran" and r["log"] == "" for r in not_run)
    assert all(math.isnan(r["inproc_dev"]) for r in not_run)
    checked = [r for r in rows if not math.isnan(r["inproc_dev"])]
    assert len(checked) == 2 and all(r["inproc_dev"] <= 1e-6 for r in checked)
    meta = outputs.sweep_meta(
        d, rows, launches=2, launch_stats=[], jobs=1, wall_s=1.0, started="", interrupted=True,
        argv=None, host=outputs.host_info(),
    )  # fmt: skip
    meta["cells"] = {k: counts[k] for k in ("ran", "cross_checked", "not_run")}
    meta["engine"] = {"mode": "in process"}
    meta["cross_check"] = {"fraction": 0.5, "cells": 2, "sampled": 4, "mismatches": bad}
    assert meta["status"] == {"ok": 4, "unconverged": 0, "diverged": 0, "failed": 0, "not run": 4}
    text = outputs.summary_text(outputs.SweepResult(rows, meta, tmp_path, interrupted=True))
    assert "cells: 4 of 8 ran, 2 cross-checked, 4 not run (interrupted" in text
    assert "cross-check through processes: 2 of the 4 sampled cells" in text
    assert "0 mismatches" in text and "difference inf" not in text and "MISMATCH" not in text
    assert "failed 0" in text and "  failed  " not in text  # no row listed as failed
    assert "| controller | ok | unconverged | diverged | failed | not run |" in (
        outputs.render_md(d, rows, meta)
    )


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--workers", "0"], "zentrack sweep: --workers: must be >= 1"),
        (["--workers", "-2"], "zentrack sweep: --workers: must be >= 1"),
        (["--retries", "-1"], "zentrack sweep: --retries: must be >= 0"),
    ],
)
def test_bad_counts_are_one_line_and_exit_2(tmp_path, capsys, flags, message):
    f = tmp_path / "tiny.toml"
    f.write_text(TINY)
    out = tmp_path / "out"
    with pytest.raises(SystemExit, match="^2$"):
        sw.main([str(f), "--out", str(out), "--cross-check", "0", *flags])
    err = capsys.readouterr().err
    assert err == message + "\n"
    assert not out.exists()  # refused before anything ran


@pytest.mark.integration
def test_a_sweep_whose_reader_has_gone_ends_quietly(tmp_path):
    """``zentrack sweep … | head -1``: once the reader has gone, the summary's write meets a
    closed pipe — no traceback (nor "Exception ignored" at exit); the tables are written."""
    f = tmp_path / "tiny.toml"
    f.write_text(TINY)
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "zentrack", "sweep", str(f), "--out", str(out)]
    flags = ["--cross-check", "0", "--workers", "1", "--set", "duration=2.0", "--no-progress"]
    p = subprocess.Popen(
        [*argv, *flags], stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL
    )
    assert p.stdout is not None and p.stderr is not None
    p.stdout.close()  # the reader has gone (as head -1 has once it has its line)
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err and "Exception ignored" not in err
    assert len(json.loads((out / "results.json").read_text())) == 8


# a sweep axis over worlds: [[plants]] entries naming a physics backend (issue 26)
# ---------------------------------------------------------------------------------------------

#: one analytic plant and one MuJoCo world (an ice patch under the start) on a short circle
WORLDS = """
name = "worlds"
duration = 5.0
seeds = [0]
robots_per_launch = 4

[defaults.start]
offset_x = -2.0
offset_y = -1.0

[[controllers]]
label = "fixed k=0.1"
name = "fixed01"
law = "fixed"
params = { kx = 0.1, ky = 0.1 }

[[controllers]]
label = "fl"
law = "fl"

[[trajectories]]
label = "circle"
shape = "circle"

[[plants]]
label = "nominal"
model = "kinematic"

[[plants]]
label = "MuJoCo P3-DX ice"
name = "mj-ice"
backend = "mujoco"
backend_options = { model = "p3dx", friction = [{ x = [-10.0, 10.0], y = [-10.0, 0.0], mu = 0.05 }] }
"""


def test_a_world_is_a_plant_variant_with_its_backend():
    d = sw.parse_sweep(tomllib.loads(WORLDS))
    tables = [pl.robot_table(d, c) for c in sw.plan(d)[0].cases]
    mj = [t for t in tables if t.get("backend") == "mujoco"]
    assert len(mj) == 2 and all(t["plant"] == {} for t in mj)
    assert mj[0]["backend_options"]["friction"][0]["mu"] == 0.05
    assert [t["plant"] for t in tables if "backend" not in t] == [{"model": "kinematic"}] * 2
    sc = load_scenario(pl.scenario_doc(d, sw.plan(d)[0]))
    assert [r.backend for r in sc.robots] == ["sim", "sim", "mujoco", "mujoco"]


@pytest.mark.parametrize(
    "world, message",
    [
        ({"backend": "nope"}, "plants[1].backend: one of"),
        ({"backend": "ros2"}, "plants[1].backend: 'ros2' drives a real robot"),
        ({"backend_options": {"model": "p3dx"}}, "plants[1].backend_options: given without"),
        (
            {"backend": "mujoco", "backend_options": {"payload": {"mass": -1.0}}},
            "plants[1].backend_options.payload.mass: must be >= 0",
        ),
        (
            {"backend": "mujoco", "backend_options": {"model": "segway"}},
            "plants[1].backend_options.model: one of",
        ),
        (
            {"backend": "mujoco", "gain_v": 0.5},
            "plants[1].gain_v: the 'mujoco' backend steps its own plant",
        ),
    ],
)
def test_a_bad_world_fails_naming_the_field(world, message):
    doc = tomllib.loads(WORLDS)
    doc["plants"][1] = {"label": "w", **world}
    with pytest.raises(sw.SweepError) as e:
        sw.parse_sweep(doc)
    assert str(e.value).startswith(message), str(e.value)


@pytest.mark.integration
def test_mujoco_cells_equal_their_launches_and_simulate(tmp_path):
    """Every cell in process and through the launcher (lockstep, one launch with both kinds
    of robot): identical rows; the MuJoCo cell's IAE is `zentrack simulate`'s of the same
    robot, and not the analytic plant's."""
    from zentrack.analysis.metrics import result_row
    from zentrack.deploy.experiments.simulate_cmd import simulate_one

    d = sw.parse_sweep(tomllib.loads(WORLDS))
    res = sw.run_sweep(d, tmp_path / "out", workers=1, cross_check=1.0, progress=False)
    rows = {(r["controller"], r["plant"]): r for r in res.rows}
    assert len(rows) == 4
    for r in rows.values():
        assert r["status"] != "failed", r
        assert r["inproc_dev"] == 0.0, r
    lc = sw.plan(d)[0]
    sc = load_scenario(pl.scenario_doc(d, lc))
    for c in lc.cases:
        got = rows[(c.controller.label, c.plant.label)]["iae"]
        robot = next(r for r in sc.robots if r.name == c.robot)
        assert got == pytest.approx(float(result_row(simulate_one(sc, robot))["iae"]), abs=0)
    for ctl in ("fixed k=0.1", "fl"):
        assert rows[(ctl, "MuJoCo P3-DX ice")]["iae"] != rows[(ctl, "nominal")]["iae"]
