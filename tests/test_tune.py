"""``zentrack tune``: finds the fixed gain that a dense scan finds, reproducibly for a seed
(whatever the number of Dask workers); a bad tune file fails naming the field."""

from __future__ import annotations

import json
import re
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from zentrack.analysis.metrics import result_row
from zentrack.config.scenario import ControllerScenario, load_scenario
from zentrack.control.simulate import simulate_robot
from zentrack.deploy.experiments.tune import TuneError, evaluate, load_tune, main, run_tune

FIXED_CIRCLE = Path(__file__).resolve().parent.parent / "deploy" / "tunes" / "fixed_circle.toml"
#: short runs: the transient (the 2.24 m start offset) is most of the IAE, as in 25 s
SHORT = ["--set", "duration=10"]
TRIALS, SEED = 24, 3


def tune(out: Path, *flags: str) -> dict:
    argv = [str(FIXED_CIRCLE), "--trials", str(TRIALS), "--seed", str(SEED), *SHORT]
    assert main([*argv, "--out", str(out), "--quiet", *flags]) == 0
    return json.loads((out / "tune.json").read_text())


@pytest.fixture(scope="module")
def tuned(tmp_path_factory) -> tuple[Path, dict]:
    """One tune of the shipped file on a local cluster of 2 worker processes."""
    out = tmp_path_factory.mktemp("tune") / "a"
    return out, tune(out, "--workers", "2")


def scan_iae(k: float, duration: float = 10.0) -> float:
    """The nominal circle's IAE with kx = ky = k, computed here (not through the tuner)."""
    doc = {
        "robots": [
            {
                "name": "scan",
                "trajectory": {"shape": "circle"},
                "controllers": [{"name": "fixed", "law": "fixed"}],
            }
        ]
    }
    robot = load_scenario(doc).robots[0]
    c = ControllerScenario("fixed", "fixed", {"kx": float(k), "ky": float(k)})
    res = simulate_robot(replace(robot, controllers=(c,)), T=0.1, duration=duration)
    return float(result_row(res)["iae"])


def test_tune_finds_the_fixed_gain_of_a_dense_scan(tuned) -> None:
    """The claim is on the IAE, not on k: the IAE curve is flat around its minimum (within
    5 % for k from about 1.16 to 4.6), so k itself is not well determined by it."""
    out, rep = tuned
    td, _ = load_tune(FIXED_CIRCLE)
    dim = td.search["k"]
    ks = np.geomspace(dim.low, dim.high, 80)  # the tune range, log-spaced as searched
    scan = np.array([scan_iae(k) for k in ks])
    k_best = rep["best"]["params"]["k"]
    got = scan_iae(k_best)
    assert got == pytest.approx(rep["best"]["objective"], rel=1e-12), "the report's IAE"
    assert got <= 1.05 * scan.min(), (k_best, got, ks[scan.argmin()], scan.min())
    assert dim.low <= k_best <= dim.high
    assert len(rep["trials"]) == TRIALS and rep["sampler"]["seed"] == SEED
    frag = tomllib.loads((out / "tuned.toml").read_text())["controllers"][0]
    assert frag["law"] == "fixed" and frag["params"] == {"kx": k_best, "ky": k_best}
    cell = rep["best"]["cells"][0]
    assert (cell["plant"], cell["trajectory"], cell["iae"]) == ("nominal", "circle", got)


def test_the_tune_figure_shows_the_objective_over_the_trials_and_each_parameter(tuned) -> None:
    from zentrack.analysis.plots import plot_tune

    out, rep = tuned
    assert (out / "tune.png").read_bytes()[:4] == b"\x89PNG"
    root = ET.parse(out / "tune.svg").getroot()
    text = ["".join(e.itertext()) for e in root.iter() if e.tag.endswith("text")]
    for want in ("objective over the trials", "objective over k", "best so far", "best"):
        assert want in text, (want, text)
    fig = plot_tune(rep)
    trials, over_k = fig.axes
    assert trials.get_xlabel() == "trial"
    so_far = next(ln for ln in trials.lines if ln.get_label() == "best so far").get_ydata()
    assert np.all(np.diff(so_far) <= 0) and so_far[-1] == rep["best"]["objective"]
    assert over_k.get_xscale() == "log" and over_k.get_xlim() == (0.1, 10.0)
    dots = next(ln for ln in over_k.lines if ln.get_label() == "trial")
    assert len(dots.get_xdata()) == TRIALS
    best = next(ln for ln in over_k.lines if ln.get_label() == "best")
    assert list(best.get_xdata()) == [rep["best"]["params"]["k"]]
    assert list(best.get_ydata()) == [rep["best"]["objective"]]


def test_the_same_seed_gives_the_same_trials_with_other_workers(tuned, tmp_path) -> None:
    _, a = tuned
    b = tune(tmp_path / "b", "--workers", "1")
    assert [t["params"] for t in b["trials"]] == [t["params"] for t in a["trials"]]
    assert b["best"] == a["best"]
    # another seed: other trials (in process, no cluster: the same objective)
    td, _ = load_tune(FIXED_CIRCLE, ["duration=10"])
    other = run_tune(td, None, trials=2, seed=SEED + 1)
    assert [t["params"] for t in other.trials] != [t["params"] for t in a["trials"][:2]]
    first = a["trials"][0]
    assert evaluate(first["params"], td)[0] == first["objective"]


def test_penalties_and_worst_aggregate_are_stated_in_the_objective() -> None:
    doc = tomllib.loads(FIXED_CIRCLE.read_text())
    doc.update(aggregate="worst", duration=5.0, seeds=[0])
    doc["penalties"] = {"saturation": 2.0, "tv": 0.5}
    doc["trajectories"] = [
        {"label": "circle", "shape": "circle"},
        {"label": "lem", "shape": "lemniscate"},
    ]
    td, _ = load_tune(doc)
    obj, cells = evaluate({"k": 1.0}, td)
    assert [c["trajectory"] for c in cells] == ["circle", "lem"]
    each = [c["iae"] + 2.0 * c["sat_frac"] + 0.5 * c["tv"] for c in cells]
    assert obj == pytest.approx(max(each)) and all(c["sat_frac"] > 0 for c in cells)


@pytest.mark.parametrize(
    "edit,where",
    [
        ({"search": {"k": {"low": 2.0, "high": 1.0}}}, "search.k: high: must be > low"),
        ({"search": {"k": {"low": 0.0, "high": 1.0, "log": True}}}, "search.k: low: must be > 0"),
        ({"search": {"kz": {"low": 0.1, "high": 1.0}}}, "search.kz: not a number parameter"),
        ({"search": {"gamma": {"low": 0.1, "high": 1.0}}}, "search.gamma: not a number param"),
        ({"search": {}}, "search: at least one"),
        ({"aggregate": "median"}, "aggregate: one of ('mean', 'worst')"),
        ({"penalties": {"tv": -1.0}}, "penalties.tv: must be >= 0"),
        ({"trials": 0}, "trials: must be >= 1"),
        ({"controller": {"law": "nope"}}, "controller.law: unknown control law 'nope'"),
        ({"controller": {"law": "fixed", "params": {"ix": "big"}}}, "controller.params: fixed.ix"),
        ({"plants": [{"label": "x", "gain_v": 0.0}]}, "plants[0].gain_v: must be > 0"),
        (
            {
                "plants": [
                    {
                        "events": [
                            {"at": 1.0, "set": {"slip": 0.1}},
                            {"at": 2.0, "set": {"gain_v": 12.0}},
                        ]
                    }
                ]
            },
            "plants[0].events[1].set.gain_v: must be <= 10",
        ),
        (
            {"trajectories": [{"shape": "square"}]},
            "trajectories[0]: trajectory.shape: unknown shape",
        ),
        ({"plants": [{"label": "a"}, {"label": "a"}]}, "plants[1].label: duplicate"),
        (
            {"plants": [{"backend": "mujoco", "backend_options": {"payload": {"mass": -1.0}}}]},
            "plants[0].backend_options.payload.mass: must be >= 0",
        ),
        ({"plants": [{"backend": "mujoco", "slip": 0.1}]}, "plants[0].slip: the 'mujoco' backend"),
    ],
)
def test_a_bad_tune_file_fails_naming_the_field(edit, where) -> None:
    doc = {**tomllib.loads(FIXED_CIRCLE.read_text()), **edit}
    with pytest.raises(TuneError, match="^" + re.escape(where)):
        load_tune(doc)


def test_the_command_reports_a_bad_file_and_exits_2(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(FIXED_CIRCLE.read_text().replace('aggregate = "mean"', 'aggregate = "max"'))
    with pytest.raises(SystemExit, match="^2$"):
        main([str(bad), "--out", str(tmp_path / "o")])
    assert (
        "zentrack tune: aggregate: one of ('mean', 'worst'), got 'max'" in capsys.readouterr().err
    )
    assert not (tmp_path / "o").exists()
    with pytest.raises(TuneError, match="no such tune file"):
        load_tune(tmp_path / "missing.toml")


def test_a_law_parameter_named_like_an_alias_is_searched_itself(monkeypatch):
    """``k0`` stands for kx0 = ky0 (mit) unless the law has a ``k0`` of its own (a plugin's)."""
    from dataclasses import dataclass as _dc
    from types import SimpleNamespace

    from zentrack.deploy.experiments.tune import spec as tspec

    assert tspec.searched("mit", "k0") == ("kx0", "ky0")
    assert tspec.searched("fixed", "k") == ("kx", "ky")
    assert tspec.searched("mit", "gamma") == ("gamma",)

    @_dc(frozen=True)
    class OwnK0:
        k0: float = 0.5
        k1: float = 1.0

    monkeypatch.setattr(tspec, "get_law", lambda name: SimpleNamespace(params_type=OwnK0))
    assert tspec.searched("gentle", "k0") == ("k0",)
    assert tspec.searched("gentle", "k1") == ("k1",)


MUJOCO_CIRCLE = FIXED_CIRCLE.parent.parent / "mujoco_circle.toml"


def test_a_tune_over_a_mujoco_world_steps_mujoco() -> None:
    """A ``[[plants]]`` entry naming a world (``backend = "mujoco"``), or ``[defaults]``
    naming the backend: the cell's IAE is ``zentrack simulate``'s of that robot with the trial's
    gains (deploy/mujoco_circle.toml), not the analytic plant's."""
    from zentrack.deploy.experiments.simulate_cmd import simulate_one

    doc = tomllib.loads(FIXED_CIRCLE.read_text())
    doc.update(duration=5.0)
    doc["plants"] = [
        {"label": "nominal"},
        {"label": "p3dx", "backend": "mujoco", "backend_options": {"model": "p3dx"}},
    ]
    td, _ = load_tune(doc)
    _, cells = evaluate({"k": 1.0}, td)
    sc = load_scenario(MUJOCO_CIRCLE, ["duration=5"])
    c = ControllerScenario("fixed", "fixed", {"kx": 1.0, "ky": 1.0})
    want = float(result_row(simulate_one(sc, replace(sc.robot("fixed"), controllers=(c,))))["iae"])
    assert [x["plant"] for x in cells] == ["nominal", "p3dx"]
    assert cells[1]["iae"] == want
    assert cells[0]["iae"] != want and cells[0]["iae"] == scan_iae(1.0, 5.0)
    doc.update(defaults={"backend": "mujoco"}, plants=[{"label": "p3dx"}])
    _, cells = evaluate({"k": 1.0}, load_tune(doc)[0])
    assert cells[0]["iae"] == want
