"""The figures of the commands that print tables (analysis/plots.py): the sweep's heatmaps mark
the cross-checked and the diverged cells, replay's figure puts Δv and Δω on their own titled
axes, and every command run with ``--no-figures`` writes none and never imports matplotlib.
(The commands' default figures are checked beside their own tests: test_analysis
``test_compare``, test_sweep, test_tune, test_identify.)"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from zentrack.analysis.plots import plot_replay, plot_sweep, save, sweep_grid
from zentrack.analysis.report import command_out
from zentrack.analysis.simlog import sim_messages
from zentrack.config.scenario import load_scenario, scenario_to_dict
from zentrack.deploy.experiments.simulate_cmd import simulate_scenario
from zentrack.deploy.tools.replay_cmd import main as replay_main
from zentrack.messages.logfile import McapLog
from zentrack.messages.wire import encode

REPO = Path(__file__).resolve().parent.parent

DOC: dict[str, Any] = {
    "name": "plots",
    "duration": 4.0,
    "robots": [
        {
            "name": "r1",
            "trajectory": {"shape": "circle"},
            "controllers": [{"name": "mit", "law": "mit"}],
        }
    ],
}

TINY_SWEEP = """
name = "tiny"
duration = 2.0
seeds = [0]

[[controllers]]
label = "fixed k=1"
name = "fixed1"
law = "fixed"
params = { kx = 1.0, ky = 1.0 }

[[trajectories]]
label = "circle"
shape = "circle"
"""


def write_log(path: Path) -> Path:
    """An in-process run written as the logger writes it (the launcher's metadata layout)."""
    sc = load_scenario(DOC)
    log = McapLog(
        str(path), prefix=sc.prefix, metadata={"scenario": json.dumps({"scenario": scenario_to_dict(sc)})}
    )
    laws = {c.name: c.law for r in sc.robots for c in r.controllers}
    for res in simulate_scenario(sc):
        for ns, key, msg in sim_messages(res, sc.prefix, laws):
            assert log.write(ns, key, encode(msg))
    log.close()
    return path


def svg_text(path: Path) -> list[str]:
    """Every text of an SVG (it parses: ElementTree raises on a malformed file)."""
    root = ET.parse(path).getroot()
    assert root.tag.endswith("svg")
    return ["".join(e.itertext()) for e in root.iter() if e.tag.endswith("text")]


def is_png(path: Path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000


def row(ctl: str, traj: str, plant: str, seed: int, iae: float, **kw: Any) -> dict[str, Any]:
    return {
        "controller": ctl,
        "trajectory": traj,
        "plant": plant,
        "offset": "(0,0)",
        "seed": seed,
        "status": "ok",
        "iae": iae,
        "inproc_dev": math.nan,
        **kw,
    }


def test_sweep_heatmaps_mark_the_cross_checked_and_the_diverged_cells(tmp_path: Path) -> None:
    rows = [
        row("fixed", "circle", "nominal", 0, 1.0),
        row("fixed", "circle", "nominal", 1, 3.0, inproc_dev=0.0),  # cross-checked
        row("fixed", "circle", "P3-DX", 0, 2.0),
        row("fixed", "circle", "P3-DX", 1, 9.0, status="diverged"),
        row("paper", "circle", "nominal", 0, 4.0),
        row("paper", "circle", "P3-DX", 0, math.nan, status="not run"),
        row("fixed", "lemniscate", "nominal", 0, 5.0),
    ]
    g = sweep_grid(rows, "iae")
    assert g["controllers"] == ["fixed", "paper"] and g["columns"] == ["nominal", "P3-DX"]
    circle, lem = g["panels"]
    assert circle["value"][0, 0] == 2.0  # the mean over the seeds
    assert circle["status"][0, 1] == "diverged 1/2" and math.isnan(circle["value"][0, 1])
    assert circle["status"][1, 1] == "not run"
    assert circle["checked"].tolist() == [[True, False], [False, False]]
    assert lem["status"][1, 0] == "" and math.isnan(lem["value"][1, 0])  # no such cell

    fig = plot_sweep(rows, "iae", "grid")
    ax_c, ax_l = fig.axes[:2]
    assert [ax_c.get_title(), ax_l.get_title()] == ["trajectory circle", "trajectory lemniscate"]
    boxes = [p for p in ax_c.patches if not p.get_fill()]
    assert [(b.get_x() + b.get_width() / 2, b.get_y() + b.get_height() / 2) for b in boxes] == [
        (0.0, 0.0)
    ]
    cells = {(t.get_position(), t.get_text()) for t in ax_c.texts}
    assert cells == {((0, 0), "2"), ((1, 0), "diverged\n1/2"), ((0, 1), "4"), ((1, 1), "not\nrun")}
    png, svg = save(fig, tmp_path / "results_iae")
    assert is_png(png)
    text = svg_text(svg)
    for want in ("trajectory circle", "cross-checked through the processes", "diverged", "1/2"):
        assert want in text, (want, text)



def test_sweep_figure_names_every_metric_with_its_unit() -> None:
    """The colour bar and the title name a metric by the metric registry (its title, its
    definition where it has one, its unit), for every metric a row holds."""
    import matplotlib.pyplot as plt

    from zentrack.analysis.metrics import METRIC_NAMES

    want = {"iae": "IAE = ∫ρ dt [m·s]", "max": "max ρ [m]", "final": "final ρ [m]", "kx": "final kx [1/s]"}
    for metric in METRIC_NAMES:
        rows = [{**row("fixed", "circle", "nominal", 0, 1.0), metric: 2.0}]
        fig = plot_sweep(rows, metric, "grid")
        label = fig.axes[-1].get_ylabel()  # the colour bar
        assert "[" in label and label.endswith("]"), (metric, label)
        assert label in fig.get_suptitle(), (metric, fig.get_suptitle())
        if metric in want:
            assert label == want[metric]
        plt.close(fig)

def test_replay_figure_has_a_titled_axis_per_signal(tmp_path: Path) -> None:
    log = write_log(tmp_path / "run.mcap")
    out = tmp_path / "rep"
    assert replay_main([str(log), "--closed-loop", "--param", "kx0=0.3", "--out", str(out)]) == 0
    assert is_png(out / "replay.png")
    text = svg_text(out / "replay.svg")
    assert "Replay of run.mcap, robot r1" in text, text
    assert "MIT rule, normalised, kx0 = 0.3, ky0 = 0.1 against the logged mit" in text, text
    fig = plot_replay(json.loads((out / "replay.json").read_text()))
    axes = fig.axes
    assert [a.get_ylabel() for a in axes] == ["ρ [m]", "Δv [m/s]", "Δω [rad/s]"]
    assert all(a.get_title() and a.xaxis.get_gridlines()[0].get_visible() for a in axes)
    legends = [[t.get_text() for t in a.get_legend().get_texts()] for a in axes]
    assert legends[0] == ["logged", "closed loop"]
    assert legends[1][0] == "Δv replayed − logged" and legends[2][0] == "Δω replayed − logged"
    # the changed parameter differs from the first tick: marked on both Δ axes
    assert all(any(s.startswith("first difference") for s in lg) for lg in legends[1:])


def test_no_figures_writes_none_and_imports_no_matplotlib(tmp_path: Path) -> None:
    log = write_log(tmp_path / "run.mcap")
    sweep = tmp_path / "tiny.toml"
    sweep.write_text(TINY_SWEEP)
    tune = REPO / "deploy" / "tunes" / "fixed_circle.toml"
    commands = [
        ["compare", str(log), str(log), "--out", str(tmp_path / "cmp")],
        ["replay", str(log), "--out", str(tmp_path / "rep")],
        ["identify", str(log), "--out", str(tmp_path / "plant.toml")],
        ["replay", str(log)],  # without --out (nor figures): nothing written
        ["identify", str(log)],
        ["tune", str(tune), "--trials", "2", "--set", "duration=2", "--workers", "1"],
        ["sweep", str(sweep), "--cross-check", "0", "--workers", "1", "--no-progress"],
    ]
    commands[5] += ["--quiet", "--out", str(tmp_path / "tune")]
    commands[6] += ["--out", str(tmp_path / "sweep")]
    script = (
        "import sys\n"
        "from zentrack.deploy.cli import main\n"
        f"for argv in {commands!r}:\n"
        "    rc = main([*argv, '--no-figures'])\n"
        "    assert rc == 0, (argv, rc)\n"
        "    got = sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib')\n"
        "    assert not got, (argv[0], got[:3])\n"
        "print('no matplotlib')\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert r.returncode == 0 and "no matplotlib" in r.stdout, r.stdout[-2000:] + r.stderr[-3000:]
    assert (tmp_path / "rep" / "replay.md").exists() and (tmp_path / "plant.toml").exists()
    assert (tmp_path / "tune" / "tune.json").exists() and (tmp_path / "sweep" / "results.md").exists()
    written = sorted(p.name for p in tmp_path.rglob("*") if p.suffix in (".png", ".svg"))
    assert written == [] and not (tmp_path / "cmp").exists() and not (tmp_path / "runs").exists()


def test_default_output_folders_are_stamped_and_never_shared(tmp_path: Path, monkeypatch: Any) -> None:
    monkeypatch.chdir(tmp_path)
    first = command_out("sweep", "tiny")
    assert first.parent == Path("runs") and first.name.startswith("sweep-tiny-")
    first.mkdir(parents=True)
    second = command_out("sweep", "tiny")
    assert second != first and not second.exists()
    assert re.fullmatch(r"compare-\d{8}-\d{6}", command_out("compare").name)
