"""The study's seams: its numbers (pure functions of hand-made rows, answers worked out here),
its formatting, and its page (the template filled from small synthetic sweeps; no result
number written into the template's prose)."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from zentrack.analysis.metrics import METRIC_NAMES
from zentrack.analysis.table import left_at, markdown, sig
from zentrack.deploy.experiments.study import comparison as cmp
from zentrack.deploy.experiments.study import fair as fr
from zentrack.deploy.experiments.study import numbers as nb
from zentrack.deploy.experiments.study import render as rd
from zentrack.deploy.experiments.study import rows as rw
from zentrack.deploy.experiments.study import tables as tb
from zentrack.deploy.experiments.study.rows import (
    BASE,
    FIX1,
    FL,
    MAIN_CTLS,
    MIT,
    MITK1,
    NOMINAL,
    PAPER,
)

TRAJS = ["circle", "lemniscate", "lissajous"]
LOW = "P3-DX gain 0.5"
PLANT_FIELDS = {NOMINAL: {"model": "kinematic"}, LOW: {"gain_v": 0.5, "gain_w": 0.5}}
#: IAE per controller on the nominal plant (the low-gain plant adds 1): k = 1 and fl beat the
#: adaptive laws, which beat k = 0.1; `paper` diverges on the Lissajous curve
IAE = {BASE: 10.0, FIX1: 2.0, PAPER: 5.0, MIT: 4.0, FL: 3.0, MITK1: 1.5}
TV_W = {BASE: 1.0, FIX1: 2.0, PAPER: 9.0, MIT: 3.0, FL: 0.5, MITK1: 2.5}


def row(**kw: Any) -> dict[str, Any]:
    """A results row: every metric 1.0, ok, unless given."""
    r: dict[str, Any] = {k: 1.0 for k in METRIC_NAMES}
    r.update(kx_min=0.1, ky_min=0.1, kx_max=1.0, ky_max=1.0, rho0=2.0, status="ok", note="")
    r.update(counters="", launch="s0-00", log="launches/s0-00/run.mcap", robot="r0", run=0)
    r.update(trajectory="circle", plant=NOMINAL, controller=BASE, seed=0, offset="(0,0)")
    r.update(kw)
    return r


def meta(
    controllers: list[dict[str, Any]],
    plants: list[str],
    seeds: list[int],
    trajectories: list[str] = TRAJS,
    offsets: list[str] = ("(0,0)",),
) -> dict[str, Any]:
    return {
        "definition": {
            "duration": 2.0,
            "T": 0.5,
            "seeds": seeds,
            "robots_per_launch": 4,
            "status": {"diverged_max": 5.0, "unconverged_final": 1.0},
            "controllers": controllers,
            "trajectories": [{"label": t} for t in trajectories],
            "plants": [{"label": p, "fields": PLANT_FIELDS.get(p, {})} for p in plants],
            "offsets": [{"label": o} for o in offsets],
            "defaults": {"start": {"offset_x": -2.0, "offset_y": -1.0, "theta": 0.0}},
        },
        "runs": 0,
        "launches": 1,
        "wall_s": 12.4,
        "status": {"ok": 1, "diverged": 0},
        "inproc_dev_max": 0.0,
        "inproc_checked": 3,
        "jobs": 2,
        "host": "h",
        "cpu_count": 2,
        "zentrack_version": "0.0",
        "launch_stats": [{"id": "s0-00", "wall_s": 4.0, "ticks_s": 1.0}],
        "engine": {"mode": "in process"},
    }


def ctl_def(label: str) -> dict[str, Any]:
    params = {BASE: {"kx": 0.1, "ky": 0.1}, FIX1: {"kx": 1.0, "ky": 1.0}}.get(label, {})
    law = {BASE: "fixed", FIX1: "fixed", MITK1: "mit"}.get(label, label)
    return {"label": label, "law": law, "params": params}


def sweep(name: str, rows: list[dict[str, Any]], m: dict[str, Any]) -> rw.Sweep:
    for i, r in enumerate(rows):
        r.setdefault("run", i)
    return rw.Sweep.of(name, f"runs/x/{name}", rows, m)


# ---------------------------------------------------------------------------------------------
# numbers
# ---------------------------------------------------------------------------------------------


def two_seed_sweep() -> rw.Sweep:
    rows = [
        row(controller=BASE, seed=0, iae=4.0),
        row(controller=BASE, seed=1, iae=6.0),
        row(controller=MIT, seed=0, iae=3.0, status="unconverged"),
        row(controller=MIT, seed=1, iae=math.nan, status="diverged"),
    ]
    m = meta([ctl_def(BASE), ctl_def(MIT)], [NOMINAL], [0, 1], trajectories=["circle"])
    return sweep("paper", rows, m)


def test_cell_numbers_are_means_over_the_seeds_with_their_spread_and_worst_status():
    s = two_seed_sweep()
    assert rw.val(s, "iae", controller=BASE) == (4.0 + 6.0) / 2
    assert rw.spread(s, "iae", controller=BASE) == 6.0 - 4.0
    # a NaN seed does not count: the mean of the finite ones
    assert rw.val(s, "iae", controller=MIT) == 3.0
    assert rw.worst(s, controller=MIT) == "diverged"
    assert rw.worst(s, controller="nobody") == "missing"
    assert math.isnan(rw.val(s, "iae", controller="nobody"))
    assert rw.sel(s, controller=[BASE, MIT], seed=1) == [s.rows[1], s.rows[3]]


def test_beats_skips_a_diverged_winner_and_more_compares_means():
    s = two_seed_sweep()
    # mit's mean IAE 3 < k = 0.1's 5, but one of its seeds diverged: no win
    assert rw.beats(s, MIT, BASE) == []
    assert rw.beats(s, BASE, MIT) == []  # 5 > 3
    assert rw.more(s, BASE, MIT, "iae") == [("circle", NOMINAL)]
    assert rw.rank(s, "circle", NOMINAL)[:2] == [MIT, BASE]  # controllers without rows last


def test_settle_time_and_gain_stats_on_a_step_that_overshoots():
    t = np.arange(6) * 0.5  # 0 … 2.5 s
    k = np.array([0.0, 2.0, 1.5, 1.05, 1.0, 1.0])
    # total change 1, band 0.1: |k − 1| > 0.1 last at index 2 (0.5) → settled from t[3]
    assert rw.settle_time(t, k) == 1.5
    st = rw.gain_stats(t, k)
    assert (st["first"], st["max"], st["min"], st["final"], st["settle"]) == (0, 2, 0, 1, 1.5)
    assert rw.settle_time(t, np.ones(6)) == 0.0  # no change: settled at once
    assert math.isnan(rw.settle_time(t, np.full(6, np.nan)))


def test_determinism_looks_only_at_noiseless_plants_with_several_seeds():
    rows = [
        row(plant=NOMINAL, seed=0, iae=2.0),
        row(plant=NOMINAL, seed=1, iae=2.5),
        row(plant="noisy", seed=0, iae=1.0),
        row(plant="noisy", seed=1, iae=9.0),
    ]
    m = meta([ctl_def(BASE)], [NOMINAL, "noisy"], [0, 1], trajectories=["circle"])
    m["definition"]["plants"][1]["fields"] = {"noise_xy": 0.01}
    s = sweep("paper", rows, m)
    assert s.stochastic == {"noisy"}
    assert nb.determinism(s) == (1, 2.5 - 2.0)


def test_translation_dev_and_the_printed_laws_guard_count():
    c = [ctl_def(MIT), ctl_def(PAPER)]
    m = meta(c, [NOMINAL], [0], trajectories=["circle"], offsets=["(0,0)", "(5,-3)", "(9,9)"])
    rows = [
        row(controller=MIT, offset="(0,0)", iae=2.0),
        row(controller=MIT, offset="(5,-3)", iae=2.0 + 1e-9),
        row(controller=MIT, offset="(9,9)", iae=2.0 - 3e-9),
        row(controller=PAPER, offset="(0,0)", iae=2.0),
        row(controller=PAPER, offset="(5,-3)", iae=math.nan, status="diverged", kx_min=-7.0),
        row(controller=PAPER, offset="(9,9)", counters="guard_atanh=8;x=1", ky_min=-3.0),
    ]
    t = sweep("translation", rows, m)
    facts = nb.translation_facts(t)
    assert facts["dev"][MIT] == pytest.approx(3e-9)
    assert facts["dev"][PAPER] == math.inf  # finite at the origin, NaN translated
    assert facts["paper_translated"] == 2 and facts["paper_div_translated"] == 1
    assert facts["paper_kmin"] == -7.0
    # 2 s at T = 0.5 s: 5 ticks, two updates per tick, one run at the farthest offset
    assert (facts["paper_guard_far"], facts["paper_guard_far_of"]) == (8, 2 * 5 * 1)
    assert nb.translation_changed(facts["dev"]) == (True, [])
    assert nb.translation_changed({PAPER: 1.0, MIT: 2e-6}) == (False, [MIT])
    assert nb.counter("a=1;guard_atanh=8", "guard_atanh") == "8"
    assert nb.counter("", "guard_atanh") == "–"


def test_mit_against_the_best_fixed_gain_of_the_scan():
    p_rows = [
        row(controller=BASE, iae=9.0, final=0.9),
        row(controller=FIX1, iae=3.0, final=0.2, tv_w=4.0),
        row(controller=MIT, iae=4.0, final=0.1),
        row(controller=MITK1, iae=2.0, final=0.3, tv_w=1.0),
    ]
    p = sweep(
        "paper",
        p_rows,
        meta([ctl_def(c) for c in (BASE, FIX1, MIT, MITK1)], [NOMINAL], [0], ["circle"]),
    )
    f_def = [{"label": "fixed k=5", "law": "fixed", "params": {"kx": 5.0, "ky": 5.0}}]
    f_def.append({"label": "uneven", "law": "fixed", "params": {"kx": 5.0, "ky": 1.0}})
    f_rows = [
        row(controller="fixed k=5", iae=3.5, final=0.05),
        row(controller="uneven", iae=0.1, final=0.01),  # kx ≠ ky: not part of the scan
    ]
    f = sweep("fixed_gains", f_rows, meta(f_def, [NOMINAL], [0], ["circle"]))
    assert nb.scan_gains(f) == [0.1, 1.0, 5.0]
    best = nb.mit_vs_best(p, f)
    # best by IAE: k = 1 (3.0); best by final: k = 5 (0.05)
    _, _, bi, bf, _, _ = best["rows"][0]
    assert (bi[0], bf[0]) == (1.0, 5.0)
    assert (best["n"], best["mit_iae"], best["mit_final"]) == (1, 0, 0)
    assert (best["mitk1_iae"], best["mitk1_final"]) == (1, 0)
    assert nb.mit_lost(best) == [("circle", NOMINAL)]
    why = nb.best_fixed_why(p, f, best)
    assert (why["kmax"], why["at_max"], why["k1_vs_1"], why["rough"]) == (5.0, 1, 1, 1)
    assert why["rho0"] == 2.0


def test_claim_counts_per_plant_and_where_they_differ_from_nominal():
    p = synthetic()["paper"]
    counts = nb.claims_by_plant(p)
    names = [n for n, _ in nb.CLAIMS]
    # paper < k=0.1 on circle and lemniscate (diverged on the Lissajous curve); mit < k=0.1 on
    # all three; nobody adaptive beats fl or k = 1; paper's TV of ω 9 > 1 everywhere
    assert dict(zip(names, counts[NOMINAL], strict=True)) == {
        "paper < k=0.1": 2,
        "mit < k=0.1": 3,
        "paper < fl": 0,
        "mit < fl": 0,
        "mit < k=1": 0,
        "TVω paper > k=0.1": 3,
    }
    assert counts[LOW] == counts[NOMINAL]
    assert nb.claims_differ(p) == []
    assert nb.same_ranking(p) == (3, 3)
    assert rw.rank(p, "circle", NOMINAL) == [MITK1, FIX1, FL, MIT, PAPER, BASE]


def test_failure_numbers():
    p = synthetic()["paper"]
    div = rw.sel(p, controller=PAPER, status="diverged")
    assert nb.status_cells(div) == [("lissajous", LOW), ("lissajous", NOMINAL)]
    assert nb.negative_min_gain(div) == 2 * 2  # every diverged run (2 plants × 2 seeds): kx_min −1
    assert nb.count_status(p, "diverged")[PAPER] == 2 * 2  # 2 plants × 2 seeds
    bad = nb.not_ok_cells(p)
    # mit is unconverged on the low-gain circle (both seeds), with ω saturated 4 of 5 ticks
    assert [(b["controller"], b["trajectory"], b["plant"]) for b in bad] == [(MIT, "circle", LOW)]
    assert (bad[0]["unconverged"], bad[0]["runs"], bad[0]["sat_w_frac"]) == (2, 2, 4 / 5)
    assert nb.unconverged_elsewhere(p, MIT) == ([LOW], [])
    assert nb.plant_with_gain(p, 0.5) == LOW
    assert nb.above_axis(rw.sel(p, controller=PAPER)) == 4  # the diverged runs reach 12
    assert nb.relaunches({"paper": p}) == ([], True)


# ---------------------------------------------------------------------------------------------
# formatting
# ---------------------------------------------------------------------------------------------


def test_sig_keeps_three_significant_digits_and_marks_missing_numbers():
    assert sig(3.14159) == "3.14"
    assert sig(20.83) == "20.8"
    assert sig(1234.5) == "1.23e+03"
    assert sig(0.000123) == "1.23e-04"
    assert sig(0.0) == "0"
    assert sig(math.nan) == "–" and sig(None) == "–"
    assert sig(5) == "5" and sig(0.98, 2) == "0.98"
    assert markdown(["a", "b", "c"], [["x", "1", "y"]], left_at({0, 2})) == (
        "| a | b | c |\n|---|---:|---|\n| x | 1 | y |"
    )


def test_cell_text_ranges_and_cell_lists():
    assert tb.cell_text(rw.Cell(2.0, 0.0, "ok")) == "2"
    assert tb.cell_text(rw.Cell(2.0, 0.5, "diverged")) == "2 ±0.25 ✗"
    assert tb.cell_text(rw.Cell(1000.0, 1e-4, "unconverged")) == "1.00e+03 ~"  # spread negligible
    assert tb.ranges([3, 1, 2, 7]) == "rows 1–3, 7"
    assert tb.ranges(range(0, 20, 2)) == "10 rows"
    p = synthetic()["paper"]
    assert tb.cell_list(p, [("circle", NOMINAL)]) == f"circle / {NOMINAL}"
    seven = [(t, pl) for t in TRAJS for pl in (NOMINAL, LOW)][:5] + [("lissajous", LOW)] * 2
    assert (
        tb.cell_list(p, seven)
        == f"circle on all 2 plants; lemniscate on all 2 plants; lissajous / {NOMINAL}, {LOW}, {LOW}"
    )


# ---------------------------------------------------------------------------------------------
# the page
# ---------------------------------------------------------------------------------------------


def synthetic() -> dict[str, rw.Sweep]:
    """Paper sweep: the six controllers × three trajectories × two plants × two seeds; a
    translation sweep (mit, paper) at two offsets; a scan with k = 3."""
    rows = []
    for pl in (NOMINAL, LOW):
        for t in TRAJS:
            for c in MAIN_CTLS:
                for seed in (0, 1):
                    r = row(controller=c, trajectory=t, plant=pl, seed=seed, robot=f"{c}-{t}-{pl}")
                    r.update(iae=IAE[c] + (pl == LOW), tv_w=TV_W[c], final=IAE[c] / 10, kx=0.5)
                    if c == PAPER and t == "lissajous":
                        r.update(
                            status="diverged", iae=50.0, kx_min=-1.0, kx_max=12.0, note="max ρ"
                        )
                    if c == MIT and t == "circle" and pl == LOW:
                        r.update(status="unconverged", sat_w=4)
                    rows.append(r)
    p = sweep("paper", rows, meta([ctl_def(c) for c in MAIN_CTLS], [NOMINAL, LOW], [0, 1]))
    offs = ["(0,0)", "(5,-3)"]
    t_rows = [
        row(controller=c, trajectory=tr, offset=o, iae=2.0, robot=f"{c}-{tr}-{o}")
        for c in (MIT, PAPER)
        for tr in TRAJS
        for o in offs
    ]
    t = sweep(
        "translation", t_rows, meta([ctl_def(MIT), ctl_def(PAPER)], [NOMINAL], [0], offsets=offs)
    )
    f_def = [{"label": "fixed k=3", "law": "fixed", "params": {"kx": 3.0, "ky": 3.0}}]
    f_rows = [
        row(controller="fixed k=3", trajectory=tr, plant=pl)
        for tr in TRAJS
        for pl in (NOMINAL, LOW)
    ]
    f = sweep("fixed_gains", f_rows, meta(f_def, [NOMINAL, LOW], [0]))
    return {
        "paper": p,
        "translation": t,
        "fixed_gains": f,
        "fair": fair_sweep(),
        "physics": physics_sweep(),
    }


DRIFTING = "gain drift"
#: the fair sweep's IAE on the nominal plant (the low-gain plant and the drift add their own)
FAIR_IAE = {fr.FIXED_T: 2.0, MIT: 4.0, fr.MIT_T: 2.5, fr.GAIN_T: 2.0, FL: 3.0, BASE: 10.0}


def fair_sweep() -> rw.Sweep:
    """The six fair controllers × three paths × nominal, low-gain and drifting plants × two
    seeds.  gainadapt equals the fixed gain on the nominal plant, is 10 % lower on the
    low-gain plant and 20 % lower under drift; mit tuned is 25 % higher on the nominal plant
    and equal elsewhere; on the drifting plant the seeds differ (IAE + 0.1 · seed)."""
    rows = []
    for pl in (NOMINAL, LOW, DRIFTING):
        for t in TRAJS:
            for c in fr.FAIR_CTLS:
                for seed in (0, 1):
                    iae = FAIR_IAE[c]
                    if c == fr.GAIN_T and pl != NOMINAL:
                        iae = 2.0 * (0.9 if pl == LOW else 0.8)
                    if c == fr.MIT_T and pl != NOMINAL:
                        iae = 2.0
                    if pl == DRIFTING:
                        iae += 0.1 * seed
                    rows.append(
                        row(controller=c, trajectory=t, plant=pl, seed=seed, iae=iae, robot=c)
                    )
    defs = [
        {"label": fr.FIXED_T, "law": "fixed", "params": {"kx": 2.5, "ky": 2.5}},
        ctl_def(MIT),
        {"label": fr.MIT_T, "law": "mit", "params": {"kx0": 2.25, "ky0": 2.25}},
        {"label": fr.GAIN_T, "law": "gainadapt", "params": {"kx": 2.5, "ky": 2.5}},
        ctl_def(FL),
        ctl_def(BASE),
    ]
    m = meta(defs, [NOMINAL, LOW, DRIFTING], [0, 1])
    m["definition"]["plants"][2]["fields"] = {"events": [{"at": 1.0, "set": {"gain_v": 0.5}}]}
    return sweep("fair", rows, m)


def test_plant_kinds():
    assert cmp.plant_kind({"model": "kinematic"}) == "no mismatch"
    assert cmp.plant_kind({"model": "dynamic", "gain_w": 0.5}) == "actuator-gain error"
    assert cmp.plant_kind({"delay_ticks": 2}) == "delay"
    assert cmp.plant_kind({"noise_xy": 0.005}) == "noise"
    assert cmp.plant_kind({"delay_ticks": 2, "noise_theta": 0.005}) == "delay + noise"
    # events win over the rest: the plant changes during the run
    assert cmp.plant_kind({"gain_v": 0.5, "events": [{"at": 1.0}]}) == "changes during the run"


def test_fair_cells_carry_a_t_interval_only_where_the_seeds_differ():
    fs = fair_sweep()
    ci = cmp.iae_ci(fs, fr.FIXED_T, "circle", DRIFTING)
    # seeds 2.0 and 2.1: mean 2.05, s = 0.1/√2, t(0.975, 1) = tan(0.475π) = 12.706…;
    # half-width t·s/√2 = 12.706 × 0.05
    assert ci.mean == pytest.approx(2.05)
    assert ci.half == pytest.approx(math.tan(0.475 * math.pi) * 0.05, rel=1e-9)
    assert cmp.seeds_differ(ci)
    nominal = cmp.iae_ci(fs, fr.FIXED_T, "circle", NOMINAL)
    assert nominal.mean == 2.0 and not cmp.seeds_differ(nominal)
    assert cmp.iae_ci(fs, "nobody", "circle", NOMINAL) is None
    # 3 paths on the drifting plant
    assert cmp.n_seeds_differ(fs, fr.FAIR_CTLS) == 3
    assert tb.ci_text(ci, "ok") == f"2.05 ±{sig(ci.half, 2)}"
    assert tb.ci_text(nominal, "diverged") == "2 ✗"


def test_paired_comparison_with_the_tuned_fixed_gain_by_kind_of_plant():
    fs = fair_sweep()
    cs = cmp.comparisons(fs, fr.FAIR_ADAPTIVE, fr.FIXED_T)
    by = {c.group: c for c in cs[fr.GAIN_T]}
    assert list(by) == ["no mismatch", "actuator-gain error", "changes during the run", cmp.ALL]
    # nominal: equal on the 3 paths (ties); low gain: 1.8 vs 2.0 (−10 %) on 3 of 3
    assert (by["no mismatch"].lower, by["no mismatch"].ties) == (0, 3)
    assert by["actuator-gain error"].lower == 3
    assert by["actuator-gain error"].median_rel == pytest.approx(-0.1)
    # drift: seed means 1.65 vs 2.05: (1.65 − 2.05)/2.05
    assert by["changes during the run"].median_rel == pytest.approx(-0.4 / 2.05)
    # all 9 cells: 6 lower, 3 ties; the sign test over the 6: 2 · 2⁻⁶
    a = by[cmp.ALL]
    assert (a.n, a.lower, a.higher, a.ties) == (9, 6, 0, 3)
    assert a.p_sign == pytest.approx(2 / 2**6)
    # median of (0, 0, 0, −0.1 ×3, −0.195 ×3) is −0.1
    assert a.median_rel == pytest.approx(-0.1)
    v = cmp.verdict(cs[fr.GAIN_T])
    assert [c.group for c in v["wins"]] == ["actuator-gain error", "changes during the run"]
    assert [c.group for c in v["even"]] == ["no mismatch"] and v["losses"] == []
    # mit tuned: 2.5 vs 2 on the nominal plant (+25 %), equal on the low-gain plant, lower
    # under drift only by the seeds' means (2.05 vs 2.05 → tie)
    vm = cmp.verdict(cs[fr.MIT_T])
    assert [c.group for c in vm["losses"]] == ["no mismatch"]
    assert cmp.overall(cs[fr.MIT_T]).higher == 3
    assert tb.pct(-0.1) == "-10 %" and tb.pct(0.25) == "+25 %"


def test_paired_comparison_pairs_by_seed_and_counts_a_diverged_side_as_higher():
    """On the drifting plant (seeds 2.0/2.1 for the fixed gain, 1.6/1.7 for gainadapt):
    gainadapt's seed 1 diverges on the circle, and the fixed gain's seed 0 on the lemniscate
    is missing.  Before: each side averaged over its own finite seeds (1.6 vs 2.05 on the
    circle), the lemniscate 1.65 vs 2.1.  Now: the circle counts as gainadapt higher (it
    diverged), the lemniscate pairs seed 1 only (1.7 vs 2.1); a cell where gainadapt
    diverged on every seed and the fixed gain too is left out."""
    fs = fair_sweep()
    rows = []
    for r in fs.rows:
        cell = (r["controller"], r["trajectory"], r["seed"]) if r["plant"] == DRIFTING else None
        if cell == (fr.GAIN_T, "circle", 1):
            r = {**r, "iae": math.nan, "status": "diverged"}
        if cell == (fr.FIXED_T, "lemniscate", 0):
            continue
        if cell is not None and cell[0] in (fr.GAIN_T, fr.FIXED_T) and cell[1] == "lissajous":
            r = {**r, "iae": math.inf, "status": "diverged"}
        rows.append(r)
    fs = sweep("fair", rows, fs.meta)
    assert cmp.paired_cell(fs, fr.GAIN_T, fr.FIXED_T, "circle", DRIFTING)[0] == math.inf
    assert cmp.paired_cell(fs, fr.GAIN_T, fr.FIXED_T, "lemniscate", DRIFTING) == (
        pytest.approx(1.7),
        pytest.approx(2.1),
    )
    c = cmp.compare(fs, fr.GAIN_T, fr.FIXED_T, [DRIFTING], "drift")
    assert (c.n, c.lower, c.higher, c.ties) == (2, 1, 1, 0)
    assert (c.a_diverged, c.b_diverged, c.left_out) == (1, 0, 1)
    assert c.p_sign == pytest.approx(1.0)
    # the other way round: the fixed gain "lower" on the cell where gainadapt diverged
    r = cmp.compare(fs, fr.FIXED_T, fr.GAIN_T, [DRIFTING], "drift")
    assert (r.lower, r.higher, r.a_diverged, r.b_diverged) == (1, 1, 0, 1)
    assert "1 counted as higher where it diverged" in tb.comparison_text(c)
    assert "1 left out" in tb.comparison_text(c)


def test_fair_doc_writes_the_tuned_values_into_the_sweep(tmp_path):
    from zentrack.deploy.experiments import sweep as sweepmod
    from zentrack.deploy.experiments.study.cli import sweep_file

    _, paper = sweepmod.load_sweep(sweep_file("paper"))
    _, drift = sweepmod.load_sweep(sweep_file("drift"))
    tunes = {
        "fixed": {"best": {"params": {"k": 2.5}, "law_params": {"kx": 2.5, "ky": 2.5}}},
        "gainadapt": {"best": {"params": {"k": 3.0}, "law_params": {"kx": 3.0, "ky": 3.0}}},
        "mit": {"best": {"params": {"k0": 2.0}, "law_params": {"kx0": 2.0, "ky0": 2.0}}},
    }
    for rep in tunes.values():
        rep["best"].update(objective=1.0, number=0)
    path = tmp_path / "fair.toml"
    path.write_text(fr.fair_header(tunes) + sweepmod.to_toml(fr.fair_doc(paper, drift, tunes)))
    sw, _ = sweepmod.load_sweep(path)
    ctls = {c.label: c for c in sw.controllers}
    assert list(ctls) == list(fr.FAIR_CTLS)
    assert ctls[fr.FIXED_T].params == {"kx": 2.5, "ky": 2.5}
    assert ctls[fr.MIT_T].params == {"kx0": 2.0, "ky0": 2.0}
    assert ctls[fr.GAIN_T].law == "gainadapt"
    # the paper's plants and drift's three that change, with the fair seeds
    assert len(sw.plants) == len(paper["plants"]) + len(drift["plants"]) - 1
    assert list(sw.seeds) == list(fr.FAIR_SEEDS)


def fake_results(sweeps: dict[str, rw.Sweep]) -> dict[tuple[str, str, str], Any]:
    t = np.arange(5) * 0.5
    gains = {"kx": np.array([0.1, 0.4, 0.5, 0.5, 0.5]), "ky": np.full(5, 0.1)}
    res = SimpleNamespace(
        t=t, cmd={"c": gains}, ref={"y": np.array([0.0, -1.5, 1.0]), "w": np.array([0.2, -0.4])}
    )
    return {
        (s, r["log"], r["robot"]): res
        for s, r in rw.log_rows(sweeps["paper"], sweeps["translation"])
    }


def fake_tunes() -> dict[str, dict[str, Any]]:
    """tune.json reports: one trial each, the best with its cells."""
    cells = [{"trajectory": t, "iae": 3.0 + i} for i, t in enumerate(TRAJS)]
    best = {"number": 0, "objective": 4.0, "params": {"k": 2.5}, "cells": cells}
    objective = {
        "aggregate": "median",
        "penalties": {"saturation": 0.0, "tv": 0.1},
        "cells": [{"plant": "design", "trajectory": t, "seed": 0} for t in TRAJS],
        "duration": 12.0,
    }
    return {
        law: {
            "best": best,
            "trials": [best],
            "search": {"k": {"low": 0.5, "high": 7.0, "log": True}},
            "objective": objective,
            "sampler": {"name": "TPESampler", "seed": 3},
        }
        for law in fr.TUNED
    }


def page(tmp_path: Path, figures: dict[str, list[Path]] | None = None) -> str:
    sweeps = synthetic()
    ctx = rd.context(
        sweeps,
        fake_results(sweeps),
        figures or {},
        "runs/x",
        tmp_path / "r.md",
        "NOW",
        fake_tunes(),
    )
    return rd.render(ctx)


def test_the_page_fills_every_placeholder_from_the_numbers(tmp_path):
    text = page(tmp_path)
    assert "{{" not in text and "{%" not in text and "None" not in text
    assert text.startswith("# Reproducing") and text.endswith(".\n")
    for heading in ("## Headline findings", "## 1. What was run", "### 2.5", "## 9. Reproduce"):
        assert heading in text
    assert "## 5. A fair comparison: tuned fixed gain vs adaptation" in text
    # the fair section from fair_sweep(): gainadapt lower in 6 of 9, median −10 %, p = 2/64
    assert (
        "`gainadapt tuned`: lower IAE than the tuned fixed gain in **6 of 9** cells, higher in 0 "
        "(median -10 %, sign-test p = 0.031, significant at 0.05)."
    ) in text
    assert (
        "Ahead on actuator-gain error (lower IAE in 3 of 3 cells, median -10 %, p = 0.25)"
    ) in text
    # ties named: the nominal plant's 3 cells are equal
    assert "no mismatch (lower IAE in 0, tied in 3 of 3 cells, median 0 %, p = 1)" in text
    # per kind a trend (p = 0.25 on 3 cells), the sentence built from the groups
    assert "By kind, these are trends: none is significant at 0.05 on its own." in text
    assert "tends to lower the IAE where they differ from the model's or change during" in text
    assert "none of them significant at 0.05" in text
    # the tuning paragraph and table from the tune reports (not the current tune files)
    assert "the median of the IAE over the paths (circle, lemniscate, lissajous) on the " in text
    assert "design plant, 12 s from the spec's start, penalties tv = 0.1." in text
    assert "k ∈ [0.5, 7] (log)" in text and "sampler seed 3" in text
    assert "| nominal | circle | 2 | 4 | 2.5 | 2 | 3 | 10 |" in text
    assert "| `fixed` → `fixed tuned` | `deploy/tunes/study_fixed.toml` |" in text
    assert "kx = 2.5, ky = 2.5 | 4 | circle 3, lemniscate 4, lissajous 5 |" in text
    # worked out from synthetic(): 3 trajectories × 2 plants = 6 cells; paper beats k = 0.1
    # except on the Lissajous curve (diverged): 4 of 6; mit everywhere
    assert "`paper` has the lower IAE in 4 of 6 (trajectory × plant) cells, `mit` in 6 of 6" in text
    # nominal IAE of k = 0.1 on the three paths; the Lissajous cell of paper is diverged
    assert "k = 0.1 10 / 10 / 10; `paper` 5 / 5 / 50 ✗; `mit` 4 / 4 / 4" in text
    # 2 s at T = 0.5 s → 5 ticks; the spec's limits and start
    assert "2 s at T = 0.5 s (5 ticks), starting at h(0) = hd(0) − (2, 1) m, θ0 = 0" in text
    assert "|v| ≤ 1 m/s, |ω| ≤ 0.6 rad/s" in text
    # the printed law: 2 plants × 2 seeds diverged of 3 × 2 × 2 runs
    assert "`paper` diverged in 4 of 12 runs of the paper sweep" in text
    # the low-gain plant: 0.5 × 0.6 rad/s; mit's (final) gains there 0.5
    assert "at most 0.5 × 0.6 = 0.3 rad/s" in text
    # the gain table from the logs: kx 0.1 → 0.5, settled (within 0.04 of 0.5) from t = 1 s
    assert "| circle | `paper` | kx | 0.1 | 0.5 | 0.1 | 0.5 | 1 |" in text
    # |yd| from the fake log's reference (max |y| = 1.5)
    assert "|yd| = 1.5 m" in text
    assert "(the circle 1.5 m, the lemniscate 1.5 m, from the logs)" in text
    assert "Every other law gives the same metrics at every offset" in text
    assert "no other controller are unconverged too" in text  # mit alone on the low-gain plant


def test_figure_blocks_appear_only_with_figures(tmp_path):
    assert "![" not in page(tmp_path)
    figs = {"errors": [tmp_path / "r" / "circle_errors.png"]}
    text = page(tmp_path, figs)
    block = (
        "![circle_errors](r/circle_errors.png)\n\n"
        "*Position errors x̃, ỹ on the nominal plant (cf. Figs. 3, 7, 11); seed 0, from the "
        "runs' logs.*\n\n### 2.2"
    )
    assert block in text


#: what may carry a digit in the template's prose: section numbers, the paper's equations,
#: figures and year, names with digits (P3-DX, a1, k0, ROS 2), parameter assignments of the
#: controllers' labels (k = 0.1, k0 = 1), code and comments
ALLOWED = [
    r"\{\{.*?\}\}",  # placeholders
    r"\{%.*?%\}",
    r"`[^`]*`",  # code: commands, paths, labels
    r"^#+ \d+(\.\d+)*\.?",  # section headings
    r"^\d+\. ",  # the numbered findings
    r"§\d+(\.\d+)*",
    r"Figs?\. \d+([–/, ]+\d+)*",
    r"eqs?\. \(\d+\)(–\(\d+\))?",
    r"(?:sensitivity|update|eq\.) \(\d+\)",
    r"\((19|20)\d\d\)|et al\. (19|20)\d\d",
    # the controllers' labels: fixed k=0.1, fixed k=1, mit k0=1 (and mit's default k0)
    r"k = 0\.1 and 1\b|\bk0? = [01](\.1)?\b",
    r"\b(P3-DX|ROS 2|a1|b1|k0|θ0|h\(0\)|hd\(0\)|ρ\(0\)|1/k²|\(a\)|\(b\))",
    r"l = \(x − xm − 2xd\)/I|\|l\| ≥ 1",  # the paper's eq. (10) and the atanh domain
    r"g [<>≠] 1|\(g − 1\)",  # actuator gain against its ideal
]


def test_the_template_writes_no_result_number_by_hand():
    text = (Path(rd.__file__).parent / "template.md").read_text()
    text = re.sub(r"\{#.*?#\}", "", text, flags=re.S)
    text = re.sub(r"```.*?```", "", text, flags=re.S)  # the command block of §7
    bad = []
    for n, line in enumerate(text.splitlines(), 1):
        for pat in ALLOWED:
            line = re.sub(pat, "", line)
        if re.search(r"\d", line):
            bad.append(f"{n}: {line.strip()[:200]}")
    assert not bad, "digits in the template's prose:\n" + "\n".join(bad)


def test_launch_numbers_and_the_relaunch_sentence(tmp_path):
    sweeps = synthetic()
    f = sweeps["fixed_gains"]
    stats = [
        {"id": "s0-00", "wall_s": 4.0, "ticks_s": 1.0, "attempts": 2, "retried": [
            {"failures": ["r0/trajectory exited with -9 after a stop signal"], "folder": "a1"}
        ]},
        {"id": "s0-01", "wall_s": 6.0, "ticks_s": 0.0},
    ]  # fmt: skip
    f.meta["launch_stats"] = stats
    assert nb.relaunched(f.meta) == 2 - 1
    # a zero tick time is "not measured": the mean is over the launches that have one
    assert nb.launch_times(f.meta) == ((4.0 + 6.0) / 2, 1.0)
    why, shutdown = nb.relaunches(sweeps)
    assert why == [("fixed_gains", "s0-00", stats[0]["retried"][0]["failures"][0], "a1")]
    assert shutdown
    assert nb.inproc_check(sweeps) == (5 * 3, 0.0)  # five sweeps, three runs checked each
    text = rd.render(
        rd.context(sweeps, fake_results(sweeps), {}, "runs/x", tmp_path / "r.md", "NOW")
    )
    assert (
        "Here: `fixed_gains` s0-00: r0/trajectory exited with -9 after a stop signal (`a1`): a "
        "component that did not stop on SIGINT/SIGTERM"
    ) in text
    assert "The rerun's rows are the ones used.\n\n**Checks on the numbers.**" in text


def test_velocity_and_other_plant_summaries():
    p = synthetic()["paper"]
    # TV of v is 1 for everyone (not larger than k = 0.1's); TV of ω: paper 9 and mit 3 > 1,
    # and > fl's 0.5 everywhere; 6 cells
    assert nb.velocity_counts(p) == [
        {"law": PAPER, "metric": "v", "worse": 0, "below_fl": 6},
        {"law": PAPER, "metric": "ω", "worse": 6, "below_fl": 0},
        {"law": MIT, "metric": "v", "worse": 0, "below_fl": 6},
        {"law": MIT, "metric": "ω", "worse": 6, "below_fl": 0},
    ]
    assert nb.claims_elsewhere(p) == {"plants": 1, "same": 1, "differ": [], "gains": []}
    assert nb.span([3.0, -1.0, 2.0]) == (-1.0, 3.0)
    assert nb.actuator_gains(p, [NOMINAL, LOW]) == {LOW: 0.5}


def test_the_study_writes_its_fair_sweep_into_its_folder_not_the_source_tree(tmp_path, monkeypatch):
    """``run_sweeps`` writes the fair sweep into the study folder; the shipped
    deploy/sweeps/fair.toml is left as it is (only a docs run copies it there)."""
    from zentrack.deploy.experiments.study import cli

    shipped = cli.sweep_file("fair")
    before = shipped.read_bytes()
    ran: list[tuple[str, Path]] = []
    monkeypatch.setattr(cli, "run_one", lambda name, sw, folder, *a: ran.append((name, a[-1])))
    monkeypatch.setattr(cli, "run_tunes", lambda folder, jobs: {k: {} for k in fr.TUNED})
    monkeypatch.setattr(cli, "physics_header", lambda tunes: "# test\n")
    monkeypatch.setattr(cli, "fair_header", lambda tunes: "# test\n")
    doc = tomllib.loads(shipped.read_text())
    doc["description"] = "written by the test"
    monkeypatch.setattr(cli, "fair_doc", lambda paper, drift, tunes: doc)
    monkeypatch.setattr(cli, "physics_doc", lambda worlds, tunes: doc)
    cli.run_sweeps(tmp_path / "study", None, False)
    assert ran[-2] == ("fair", tmp_path / "study" / "fair.toml")
    assert ran[-1] == ("physics", tmp_path / "study" / "physics.toml")
    assert "written by the test" in (tmp_path / "study" / "fair.toml").read_text()
    assert shipped.read_bytes() == before
    assert cli.writes_docs(cli.docs_report()) and not cli.writes_docs(tmp_path / "r.md")


def test_the_verdict_names_a_plant_where_the_law_is_higher_on_every_path():
    fs = fair_sweep()
    assert rd._against(fs, fr.GAIN_T, [LOW]) == []  # 10 % lower there
    rows = [
        {**r, "iae": 2.5} if r["plant"] == LOW and r["controller"] == fr.GAIN_T else r
        for r in fs.rows
    ]
    (x,) = rd._against(sweep("fair", rows, fs.meta), fr.GAIN_T, [LOW, NOMINAL])
    assert (x["plant"], x["n"], x["iae"]) == (LOW, 3, "2.5 vs 2 / 2.5 vs 2 / 2.5 vs 2")
    assert x["gain"] == 0.5 and x["below_one"] and x["w_exec"] == pytest.approx(0.3)


# ---------------------------------------------------------------------------------------------
# the physics section (issue 26)
# ---------------------------------------------------------------------------------------------

WORLD, ODOM = "MuJoCo P3-DX", "MuJoCo P3-DX wheel odometry"
#: IAE on the analytic nominal plant; on the world mit diverges (NaN) and fl is 20 % higher
PHYS_IAE = {BASE: 10.0, PAPER: 5.0, MIT: 4.0, FL: 3.0, fr.FIXED_T: 2.0, fr.GAIN_T: 2.0}


def physics_sweep() -> rw.Sweep:
    """The six physics laws × three paths × the analytic nominal plant and two MuJoCo worlds
    × one seed.  On WORLD `mit` diverges on every path and `fl` is 20 % higher; on ODOM
    (wheel odometry) everything is as on the nominal plant."""
    from zentrack.deploy.experiments.study import physics as ph

    rows = []
    for pl in (NOMINAL, WORLD, ODOM):
        for t in TRAJS:
            for c in ph.PHYS_CTLS:
                r = row(controller=c, trajectory=t, plant=pl, iae=PHYS_IAE[c], robot=c)
                if pl == WORLD and c == MIT:
                    r.update(iae=math.nan, status="diverged")
                if pl == WORLD and c == FL:
                    r.update(iae=3.6)
                rows.append(r)
    defs = [
        ctl_def(BASE),
        ctl_def(PAPER),
        ctl_def(MIT),
        ctl_def(FL),
        {"label": fr.FIXED_T, "law": "fixed", "params": {"kx": 2.5, "ky": 2.5}},
        {"label": fr.GAIN_T, "law": "gainadapt", "params": {"kx": 2.5, "ky": 2.5}},
    ]
    m = meta(defs, [NOMINAL, WORLD, ODOM], [0])
    m["definition"]["trajectories"] = [{"label": t, "fields": {"shape": t}} for t in TRAJS]
    m["definition"]["plants"][1]["fields"] = {
        "backend": "mujoco",
        "backend_options": {"model": "p3dx"},
    }
    m["definition"]["plants"][2]["fields"] = {
        "backend": "mujoco",
        "backend_options": {"model": "p3dx", "odometry": "wheels"},
    }
    return sweep("physics", rows, m)


def test_physics_verdicts_and_the_changes_from_the_analytic_plants():
    from zentrack.deploy.experiments.study import physics as ph

    ps = physics_sweep()
    assert ph.worlds_of(ps) == [WORLD, ODOM]
    assert ph.groups(ps) == {
        ph.ANALYTIC: [NOMINAL],
        WORLD: [WORLD],
        ODOM: [ODOM],
        ph.ALL_WORLDS: [WORLD, ODOM],
    }
    res = {(r.law, r.ref): r for r in ph.pair_results(ps)}
    assert list(res) == list(ph.PAIRS)
    mb = res[(MIT, BASE)]
    # nominal: 4 vs 10 on 3 of 3 paths; WORLD: mit diverged on all 3 → higher; ODOM as nominal
    assert (mb.by_group[ph.ANALYTIC].lower, mb.by_group[ph.ANALYTIC].n) == (3, 3)
    assert mb.verdict(ph.ANALYTIC) == "lower" and mb.verdict(WORLD) == "higher"
    assert mb.by_group[WORLD].a_diverged == 3 and mb.verdict(ODOM) == "lower"
    # over both worlds: 3 lower (ODOM), 3 higher (WORLD); median of (−0.6 ×3, +inf ×3) = +inf
    allw = mb.by_group[ph.ALL_WORLDS]
    assert (allw.n, allw.lower, allw.higher) == (6, 3, 3) and ph.verdict_of(allw) == "even"
    # fl against the tuned fixed gain: higher everywhere (3 vs 2 nominal, 3.6 vs 2 on WORLD)
    assert res[(FL, fr.FIXED_T)].by_group[WORLD].median_rel == pytest.approx(0.8)
    ch = {(c.law, c.ref, c.world): (c.analytic, c.physics) for c in ph.changes(res.values())}
    # mit: lower than k = 0.1 on the analytic plant, higher on WORLD, neither over both
    # worlds; every other verdict (mit vs fl: higher on all; gainadapt vs fixed: tied) stays
    assert ch == {
        (MIT, BASE, WORLD): ("lower", "higher"),
        (MIT, BASE, ph.ALL_WORLDS): ("lower", "even"),
    }
    assert ph.diverged_worlds(ps, MIT) == {WORLD: 3} and ph.diverged_worlds(ps, FL) == {}
    assert ph.status_counts(ps, MIT, [WORLD, ODOM]) == {"diverged": 3, "ok": 3}
    # the P3-DX model reaches every path's speed; a TurtleBot3 does not
    assert ph.too_slow(ps) == []
    speeds = ph.path_speeds(ps)  # the circle: R·2π/period = 2π/25 m/s, at every tick
    assert speeds["circle"] == pytest.approx(2 * math.pi / 25)
    ps.plant_fields[ODOM]["backend_options"]["model"] = "turtlebot"
    (slow,) = ph.too_slow(ps)
    assert slow["world"] == ODOM and slow["top"] < speeds["circle"]
    assert slow["top"] == pytest.approx(ph.top_speed(ps.plant_fields[ODOM]))
    table = tb.verdicts_table(list(res.values()), ph.changes(res.values()))
    assert "| `mit` | `fixed k=0.1` | 3/3 -60 % ↓ | **0/3 – ↑** | 3/3 -60 % ↓ |" in table


def test_the_physics_section_of_the_page(tmp_path):
    text = page(tmp_path)
    assert "## 6. On physics plants: MuJoCo robots" in text
    assert "- MuJoCo P3-DX wheel odometry: `backend = \"mujoco\", model = \"p3dx\", odometry" in text
    assert "`gainadapt tuned` × 3 paths × 3 plants × 1 seeds = 54 runs" in text
    assert (
        "- `mit` against `fixed k=0.1` on MuJoCo P3-DX: higher, median Δ –; the law diverged "
        "on 3 of 3 cells (on the analytic plants: lower, -60 %)."
    ) in text
    assert "`mit` 3 of 6 on the worlds (MuJoCo P3-DX (3)), 0 of 3 on the analytic plants" in text
    assert "7. **On physics plants**" in text and "2 verdicts differ between" in text
    assert "On MuJoCo P3-DX wheel odometry the IAE is that of the pose the controllers saw" in text


def test_physics_doc_writes_the_worlds_with_the_tuned_laws(tmp_path):
    from zentrack.deploy.experiments import sweep as sweepmod
    from zentrack.deploy.experiments.study import physics as ph
    from zentrack.deploy.experiments.study.cli import sweep_file

    _, worlds = sweepmod.load_sweep(sweep_file(ph.WORLDS))
    tunes = {
        law: {"best": {"params": {"k": 2.5}, "law_params": {"kx": 2.5, "ky": 2.5}}}
        for law in ("fixed", "gainadapt")
    }
    path = tmp_path / "physics.toml"
    path.write_text(ph.physics_header(tunes) + sweepmod.to_toml(ph.physics_doc(worlds, tunes)))
    sw, _ = sweepmod.load_sweep(path)
    assert [c.label for c in sw.controllers] == list(ph.PHYS_CTLS)
    assert {c.label: c.params for c in sw.controllers}[fr.GAIN_T] == {"kx": 2.5, "ky": 2.5}
    assert list(sw.seeds) == list(fr.FAIR_SEEDS)
    kinds = [p.fields.get("backend", "sim") for p in sw.plants]
    assert kinds.count("mujoco") >= 4 and kinds[:2] == ["sim", "sim"]
    sweepmod.check_plan(sw, sweepmod.plan(sw))


def test_only_physics_reruns_the_physics_sweep_with_the_folders_tunes(tmp_path, monkeypatch):
    """``--from DIR --only physics``: the physics sweep written from DIR's tune reports and run
    into DIR; without the reports it stops naming them (exit 2)."""
    import json as _json

    from zentrack.deploy.experiments.study import cli

    ran: list[tuple[str, Any]] = []
    monkeypatch.setattr(cli, "run_one", lambda name, sw, folder, *a: ran.append((name, sw)))
    monkeypatch.setattr(cli, "write_report", lambda folder, out: out)
    folder = tmp_path / "study"
    (folder / "tune" / "fixed").mkdir(parents=True)
    rep = {"best": {"params": {"k": 2.5}, "law_params": {"kx": 2.5, "ky": 2.5}}}
    (folder / "tune" / "fixed" / "tune.json").write_text(_json.dumps(rep))
    with pytest.raises(SystemExit, match="^2$"):
        cli.main(["--from", str(folder), "--only", "physics", "--no-progress"])
    (folder / "tune" / "gainadapt").mkdir()
    (folder / "tune" / "gainadapt" / "tune.json").write_text(_json.dumps(rep))
    assert cli.main(["--from", str(folder), "--only", "physics", "--no-progress"]) == 0
    ((name, sw),) = ran
    assert name == "physics" and (folder / "physics.toml").exists()
    assert {c.label: c.params for c in sw.controllers}[fr.FIXED_T] == {"kx": 2.5, "ky": 2.5}
    with pytest.raises(SystemExit):
        cli.main(["--only", "physics"])  # needs --from
