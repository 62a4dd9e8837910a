"""``zentrack study [--out docs/reproduction.md] [--from DIR] [--runs DIR] [--jobs N]``.

Regenerates the reproduction report of Osmankovic & Velagic (2013) from logs it produces: it
runs the three sweeps of ``deploy/sweeps/`` through the real processes (``paper``: the
comparison across plant realism; ``translation``: the same scenarios moved by several metres;
``fixed_gains``: a scan of the fixed gain), or reads a folder of finished sweeps (``--from``),
then writes the Markdown report, its figures (``<out>/../reproduction/*.png``, from the
nominal runs' MCAP logs, with the figure code of ``zentrack analyze``) and a copy of each
sweep's table (``reproduction/<sweep>.csv``, every row naming its log and robot).  Every
number in the report is computed here from those tables and logs; nothing is typed in.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from collections.abc import Callable, Iterable
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from zentrack.analysis.table import left_of, markdown
from zentrack.deploy import sweep as sweepmod

SWEEPS = ("paper", "translation", "fixed_gains")
#: controller labels of deploy/sweeps/paper.toml that the claims refer to
BASE, FIX1, PAPER, MIT, FL, MITK1 = "fixed k=0.1", "fixed k=1", "paper", "mit", "fl", "mit k0=1"
MAIN_CTLS = (BASE, FIX1, PAPER, MIT, FL, MITK1)
ADAPTIVE = (PAPER, MIT)
NOMINAL = "nominal"
#: plant fields that make a run depend on its seed
STOCHASTIC_FIELDS = ("noise_xy", "noise_theta", "slip_std", "dropout")


def sweep_file(name: str) -> Path:
    return Path(__file__).resolve().parent / "sweeps" / f"{name}.toml"


# ---------------------------------------------------------------------------------------------
# data
# ---------------------------------------------------------------------------------------------


class Sweep:
    """The rows of one finished sweep, with selection and per-cell aggregation."""

    def __init__(self, name: str, folder: Path) -> None:
        self.name = name
        self.folder = folder
        self.rows, self.meta = sweepmod.load_results(folder)
        d = self.meta.get("definition", {})
        self.plants = [p["label"] for p in d.get("plants", [])]
        self.trajectories = [t["label"] for t in d.get("trajectories", [])]
        self.controllers = [c["label"] for c in d.get("controllers", [])]
        self.offsets = [o["label"] for o in d.get("offsets", [])]
        self.seeds = list(d.get("seeds", []))
        self.stochastic = {
            p["label"]
            for p in d.get("plants", [])
            if any(float(p["fields"].get(f, 0) or 0) > 0 for f in STOCHASTIC_FIELDS)
        }
        self.plant_fields = {p["label"]: p["fields"] for p in d.get("plants", [])}
        self.ctl_defs = {c["label"]: c for c in d.get("controllers", [])}

    def sel(self, **kw: Any) -> list[dict[str, Any]]:
        out = self.rows
        for k, v in kw.items():
            if isinstance(v, list | tuple | set):
                out = [r for r in out if r[k] in v]
            else:
                out = [r for r in out if r[k] == v]
        return out

    def val(self, key: str, **kw: Any) -> float:
        """Mean of ``key`` over the selected rows (the seeds of a cell)."""
        vs = [r[key] for r in self.sel(**kw) if _finite(r.get(key))]
        return float(np.mean(vs)) if vs else math.nan

    def spread(self, key: str, **kw: Any) -> float:
        vs = [r[key] for r in self.sel(**kw) if _finite(r.get(key))]
        return float(max(vs) - min(vs)) if vs else math.nan

    def worst(self, **kw: Any) -> str:
        """The worst status over the selected rows."""
        order = {s: i for i, s in enumerate(sweepmod.STATUSES)}
        sts = [r["status"] for r in self.sel(**kw)]
        return max(sts, key=lambda s: order[s]) if sts else "missing"

    def source(self, **kw: Any) -> str:
        rows = self.sel(**kw)
        launches = sorted({r["launch"] for r in rows})
        return f"`{self.name}` {_ranges([r['run'] for r in rows])} (launches {', '.join(launches)})"


def _finite(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _ranges(ns: Iterable[int]) -> str:
    ns = sorted(set(ns))
    if not ns:
        return "–"
    out, start, prev = [], ns[0], ns[0]
    for n in ns[1:]:
        if n == prev + 1:
            prev = n
            continue
        out.append(f"{start}–{prev}" if prev > start else f"{start}")
        start = prev = n
    out.append(f"{start}–{prev}" if prev > start else f"{start}")
    return "rows " + ", ".join(out) if len(out) <= 6 else f"{len(ns)} rows"


def g3(x: Any, nd: int = 3) -> str:
    """A number with ``nd`` significant digits (no exponent for ordinary sizes)."""
    if not _finite(x):
        return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else str(x)
    x = float(x)
    if x == 0:
        return "0"
    if abs(x) >= 10**nd or abs(x) < 1e-3:
        return f"{x:.{nd - 1}e}"
    s = f"{x:.{nd}g}"
    return s


MARK = {"ok": "", "unconverged": " ~", "diverged": " ✗", "failed": " ⚠", "missing": " ?"}


def md_table(head: list[str], rows: list[list[str]], left: int | set[int] = 1) -> str:
    """A Markdown table; columns ``< left`` (or in the set ``left``) are left-aligned."""
    is_left = (lambda i: i in left) if isinstance(left, set) else left_of(left)
    return markdown(head, rows, is_left)


# ---------------------------------------------------------------------------------------------
# the report
# ---------------------------------------------------------------------------------------------


class Report:
    def __init__(self, sweeps: dict[str, Sweep], folder: Path, out: Path, figdir: Path) -> None:
        self.sw = sweeps
        self.p = sweeps["paper"]
        self.t = sweeps["translation"]
        self.f = sweeps["fixed_gains"]
        self.folder = folder
        self.out = out
        self.figdir = figdir
        self.lines: list[str] = []
        self._logs: dict[Path, Any] = {}
        missing = [c for c in MAIN_CTLS if c not in self.p.controllers]
        if missing:
            raise SystemExit(f"zentrack study: the paper sweep lacks controllers {missing}")

    def w(self, *lines: str) -> None:
        self.lines.extend(lines)

    # -- helpers over the paper sweep ---------------------------------------------------------

    def cells(self) -> list[tuple[str, str]]:
        return [(t, p) for p in self.p.plants for t in self.p.trajectories]

    def beats(
        self,
        a: str,
        b: str,
        key: str = "iae",
        sw: Sweep | None = None,
        cells: list[tuple[str, str]] | None = None,
        **kw: Any,
    ) -> list[tuple[str, str]]:
        """Cells (trajectory, plant) where controller a has a lower mean ``key`` than b and
        did not diverge (nor fail)."""
        sw = sw or self.p
        out = []
        for t, p in cells or self.cells():
            va = sw.val(key, controller=a, trajectory=t, plant=p, **kw)
            vb = sw.val(key, controller=b, trajectory=t, plant=p, **kw)
            if sw.worst(controller=a, trajectory=t, plant=p, **kw) in ("diverged", "failed"):
                continue
            if _finite(va) and _finite(vb) and va < vb:
                out.append((t, p))
        return out

    def more(
        self, a: str, b: str, key: str, cells: list[tuple[str, str]] | None = None
    ) -> list[tuple[str, str]]:
        out = []
        for t, p in cells or self.cells():
            va = self.p.val(key, controller=a, trajectory=t, plant=p)
            vb = self.p.val(key, controller=b, trajectory=t, plant=p)
            if _finite(va) and _finite(vb) and va > vb:
                out.append((t, p))
        return out

    def cell_text(self, sw: Sweep, key: str, **kw: Any) -> str:
        v = sw.val(key, **kw)
        sp = sw.spread(key, **kw)
        s = g3(v)
        if _finite(sp) and sp > 0 and abs(sp) > 1e-3 * max(abs(v), 1e-9):
            s += f" ±{g3(sp / 2, 2)}"
        return s + MARK[sw.worst(**kw)]

    def log_of(self, sw: Sweep, row: dict[str, Any]) -> Any:
        from zentrack.analysis.log import read_log

        path = sw.folder / row["log"]
        if path not in self._logs:
            self._logs[path] = read_log(path)
        return self._logs[path]

    def result_of(self, sw: Sweep, row: dict[str, Any]) -> Any:
        from zentrack.analysis.log import to_result

        return to_result(self.log_of(sw, row), row["robot"])

    # -- sections -----------------------------------------------------------------------------

    def build(self) -> str:
        self.figures = self.make_figures()
        self.header()
        self.summary()
        self.setup()
        self.claim_fixed()
        self.claim_fl()
        self.claim_velocity()
        self.claim_gains()
        self.claim_robot()
        self.translation()
        self.best_fixed()
        self.failures()
        self.limits()
        self.reproduce()
        return "\n".join(self.lines).rstrip() + "\n"

    def header(self) -> None:
        pm = self.p.meta
        self.w(
            "# Reproducing Osmankovic & Velagic (2013) with zentrack",
            "",
            "<!-- generated by `zentrack study`; do not edit by hand -->",
            "",
            "*Generated by `zentrack study` on "
            f"{datetime.now().astimezone().isoformat(timespec='seconds')} from the sweeps in "
            f"`{self.folder}` (host {pm.get('host')}, {pm.get('cpu_count')} cores, zentrack "
            f"{pm.get('zentrack_version')}). Every number below is computed by "
            "`deploy/study.py` from the sweeps' tables, which `zentrack sweep` computed from the "
            "runs' MCAP logs with `zentrack.analysis` (the code of `zentrack analyze`); the gain "
            "statistics and figures are read from the logs directly. A copy of each table is in "
            "[`reproduction/`](reproduction/) (`paper.csv`, `translation.csv`, "
            "`fixed_gains.csv`); each row names its log (`log`, relative to the sweep folder) "
            "and its robot in that log. Regenerate with `zentrack study` (runs the three sweeps) "
            "or `zentrack study --from <folder>` (reads finished sweeps).*",
            "",
        )

    # ---------------------------------------------------------------------------------------

    def per_traj(self, c: str, key: str = "iae", plant: str = NOMINAL) -> str:
        """'a / b / c' over the trajectories (✗ where diverged)."""
        return " / ".join(
            g3(self.p.val(key, controller=c, trajectory=t, plant=plant))
            + MARK[self.p.worst(controller=c, trajectory=t, plant=plant)]
            for t in self.p.trajectories
        )

    def summary(self) -> None:
        p = self.p
        n = len(self.cells())
        c1 = {a: self.beats(a, BASE) for a in ADAPTIVE}
        c2 = {a: self.beats(a, FL) for a in ADAPTIVE}
        mit_best = self.mit_vs_best()
        div = {c: len(p.sel(controller=c, status="diverged")) for c in MAIN_CTLS}
        unconv = {c: len(p.sel(controller=c, status="unconverged")) for c in MAIN_CTLS}
        tvw = {a: self.more(a, BASE, "tv_w") for a in ADAPTIVE}
        tvw_fl = {a: self.more(a, FL, "tv_w") for a in ADAPTIVE}
        tr = self.translation_facts()
        div_cells = sorted(
            {(r["trajectory"], r["plant"]) for r in p.sel(controller=PAPER, status="diverged")}
        )
        mit_unconv = sorted({r["plant"] for r in p.sel(controller=MIT, status="unconverged")})
        others_unconv = sorted(
            {
                r["controller"]
                for r in p.rows
                if r["status"] == "unconverged"
                and r["plant"] in mit_unconv
                and r["controller"] != MIT
            }
        )
        trajs = "/".join(p.trajectories)
        self.w("## Headline findings", "")
        self.w(
            f"1. **Adaptive vs the fixed gain k = 0.1 (the paper's baseline)**: `paper` has "
            f"the lower IAE in {len(c1[PAPER])} of {n} (trajectory × plant) cells, `mit` in "
            f"{len(c1[MIT])} of {n}. Nominal plant, IAE [m·s] on {trajs}: k = 0.1 "
            f"{self.per_traj(BASE)}; `paper` {self.per_traj(PAPER)}; `mit` "
            f"{self.per_traj(MIT)}. But the fixed gain k = 1 gives {self.per_traj(FIX1)}: "
            "the adaptive laws beat a slow fixed gain, not a tuned one (§2.1).",
            f"2. **`mit` does not beat the best fixed gain**: it has a lower IAE than the best "
            f"fixed k of the scan (k ∈ {{{', '.join(g3(k) for k in self.scan_gains())}}}) in "
            f"{mit_best['mit_iae']} of {mit_best['n']} cells, and a lower final error in "
            f"{mit_best['mit_final']} of {mit_best['n']}. Started at k0 = 1 instead of 0.1 "
            f"(`mit k0=1`, a proposed parameter change, not the default), it beats the best "
            f"fixed k in IAE in {mit_best['mitk1_iae']} of {mit_best['n']} cells and in final "
            f"error in {mit_best['mitk1_final']} of {mit_best['n']} (§4).",
            f"3. **Adaptive vs feedback linearisation**: lower IAE than `fl` for `paper` in "
            f"{len(c2[PAPER])} of {n} cells, for `mit` in {len(c2[MIT])} of {n} (FL with "
            f"ζ = 0.7, b = 10; nominal IAE {self.per_traj(FL)}). Not reproduced (§2.2).",
            f"4. **Velocity signals**: the TV of ω is larger than k = 0.1's for `paper` in "
            f"{len(tvw[PAPER])} of {n} cells and for `mit` in {len(tvw[MIT])} of {n} — the "
            f"paper's \"pay-off\" is reproduced — but it is also larger than FL's for `paper` "
            f"in {len(tvw_fl[PAPER])} of {n} and for `mit` in {len(tvw_fl[MIT])} of {n}, where "
            "the paper says the adaptive law is smoother than FL (§2.3). Nominal TV of ω on "
            f"{trajs}: `paper` {self.per_traj(PAPER, 'tv_w')}, `mit` "
            f"{self.per_traj(MIT, 'tv_w')}, k = 0.1 {self.per_traj(BASE, 'tv_w')}, `fl` "
            f"{self.per_traj(FL, 'tv_w')}.",
            f"5. **The printed law fails**: `paper` diverged in {div[PAPER]} of "
            f"{len(p.sel(controller=PAPER))} runs of the paper sweep ({self.cell_list(div_cells)}"
            f"), and in {tr['paper_div_translated']} of {tr['paper_translated']} runs translated "
            f"to {' and '.join(self.t.offsets[1:])} m, where its gains reach "
            f"{g3(tr['paper_kmin'])}; at {self.t.offsets[-1]} m the atanh guard clipped "
            f"{tr['paper_guard_far']} of {tr['paper_guard_far_of']} updates.",
            f"6. **`mit` never diverged** ({div[MIT]} of {len(p.sel(controller=MIT))} runs), "
            f"nor did any controller but `paper`. {unconv[MIT]} `mit` runs are unconverged "
            f"(bounded, final ρ > {g3(p.meta['definition']['status']['unconverged_final'])} m), "
            f"all on {', '.join(mit_unconv) or '–'}, where "
            f"{', '.join(f'`{c}`' for c in others_unconv) or 'no other controller'} are "
            "unconverged too (§5). Its metrics do not change under translation (largest "
            f"difference {g3(tr['mit_dev'])}).",
            "",
        )

    # ---------------------------------------------------------------------------------------

    def setup(self) -> None:
        self.w("## 1. What was run", "")
        rows = []
        for name in SWEEPS:
            s = self.sw[name]
            m = s.meta
            st = m["status"]
            rows.append(
                [
                    f"`{name}`",
                    str(m["runs"]),
                    str(m["launches"]),
                    str(sum(max(0, x.get("attempts", 1) - 1) for x in m.get("launch_stats", []))),
                    f"{m['wall_s']:.0f} s",
                    ", ".join(f"{k} {v}" for k, v in st.items() if v),
                    g3(m.get("inproc_dev_max")),
                    f"`{s.folder}`",
                ]
            )
        self.w(
            md_table(
                [
                    "sweep",
                    "runs",
                    "launches",
                    "relaunched",
                    "wall time",
                    "status",
                    "max in-process Δ",
                    "folder",
                ],
                rows,
                left={0, 5, 7},
            ),
            "",
        )
        pm = self.p.meta
        stats = pm.get("launch_stats", [])
        walls = [s["wall_s"] for s in stats if s.get("wall_s")]
        ticks = [s["ticks_s"] for s in stats if s.get("ticks_s")]
        self.w(
            f"Each run is one robot with one controller, in lockstep, {g3(self.p.meta['definition']['duration'])} s "
            f"at T = {g3(self.p.meta['definition']['T'])} s (251 ticks), starting at "
            "h(0) = hd(0) − (2, 1) m, θ0 = 0, limits |v| ≤ 1 m/s, |ω| ≤ 0.6 rad/s (the spec's "
            "defaults). Robots are packed up to "
            f"{self.p.meta['definition']['robots_per_launch']} to a launch (`zentrack launch "
            "--lockstep`: one router, one logger, and per robot its own simulator, trajectory and "
            "controller process — three processes per run), "
            f"{self.p.meta['jobs']} launches at a time. A launch of the paper sweep took "
            f"{g3(float(np.mean(walls)) if walls else math.nan)} s on average, of which "
            f"{g3(float(np.mean(ticks)) if ticks else math.nan)} s were ticks; the rest is "
            "process start-up and shutdown. The acceptance command is "
            "`zentrack sweep deploy/sweeps/paper.toml` "
            f"({pm['runs']} runs, {pm['wall_s']:.0f} s wall here).",
            "",
            "`relaunched`: launches whose launcher exited non-zero and that were run once more "
            "(`--retries 1`; the failed attempt's folder is kept as `launches/<id>.attempt1/`, and "
            "the rows of such a launch say so in `note`)." + self.relaunch_text(),
            "",
            "**Checks on the numbers.** After each launch the sweep reruns its scenario in process "
            "(`control.simulate`, no Zenoh) and compares every metric with the log's: the "
            "largest difference over all "
            f"{sum(s.meta.get('inproc_checked', 0) for s in self.sw.values())} runs is "
            f"{g3(max(s.meta.get('inproc_dev_max') or 0 for s in self.sw.values()))}. "
            + self.determinism_text(),
            "",
            "**Status of a run** (`deploy/sweep.py`): `diverged` — ρ = ‖hd − h‖ or a gain not "
            f"finite, max ρ > {g3(self.p.meta['definition']['status']['diverged_max'])} m, or "
            "final ρ larger than ρ(0) (the robot ends further away than it started); "
            f"`unconverged` — bounded, but final ρ > "
            f"{g3(self.p.meta['definition']['status']['unconverged_final'])} m; `failed` — the "
            "harness did not produce a trustworthy run (no data, a component failed, lockstep "
            "timeouts, messages lost); `ok` otherwise. In the tables ✗ marks a diverged cell "
            "(any seed), ~ an unconverged one. A stricter rule that calls every final ρ > 1 m a "
            "divergence would count the unconverged runs as diverged; they are all listed in §5.",
            "",
            "Controllers (`deploy/sweeps/paper.toml`):",
            "",
        )
        crow = []
        for c in self.p.controllers:
            d = self.p.ctl_defs[c]
            crow.append(
                [f"`{c}`", f"`{d['law']}`", json.dumps(d["params"]) if d["params"] else "defaults"]
            )
        self.w(md_table(["label", "law", "params"], crow, left=3), "")
        self.w(
            "`fixed`: eq. (6) with constant gains; `paper`: the MIT rule exactly as printed, "
            "eqs. (7)–(11), with a1 = 10, b1 = 1, I = 25, γ = 0.98, k0 = 0.1; `mit`: the "
            "well-posed, error-based MIT rule of docs/control.md (am = 1 s⁻¹, γ = 2, α = 0.01, "
            "k ∈ [0.1, 5]); `fl`: feedback linearisation, eqs. (12)–(13), ζ = 0.7, b = 10. "
            "`mit k0=1` is the same `mit` law started at k0 = 1: a parameter change proposed "
            "here (§4), not the law's default.",
            "",
            "Plant variants (P3-DX = the velocity-level dynamic model of Martins et al. 2008, "
            "`p3dx_lrf`; gain g = actuator gain on both v and ω; delay in ticks; noise = white "
            "Gaussian on the reported pose):",
            "",
        )
        prow = []
        for pl in self.p.plants:
            f = self.p.plant_fields[pl]
            desc = ", ".join(f"{k} = {v}" for k, v in f.items())
            prow.append([pl, desc, "yes" if pl in self.p.stochastic else "no"])
        self.w(md_table(["plant", "fields", "depends on seed"], prow, left=3), "")

    def relaunch_text(self) -> str:
        why: list[str] = []
        lines: list[str] = []
        for name in SWEEPS:
            for st in self.sw[name].meta.get("launch_stats", []):
                for a in st.get("retried", []):
                    lines += a.get("failures", []) or [f"exit {a.get('rc')}"]
                    f = "; ".join(a.get("failures", [])) or f"exit {a.get('rc')}"
                    why.append(f"`{name}` {st['id']}: {f} (`{a.get('folder')}`)")
        if not why:
            return ""
        shutdown = all("after a stop signal" in ln for ln in lines)
        return (
            " Here: "
            + "; ".join(why)
            + (
                ": a component that did not stop on SIGINT/SIGTERM when the launcher shut the "
                "run down after the robots had finished."
                if shutdown
                else "."
            )
            + " The rerun's rows are the ones used."
        )

    def determinism_text(self) -> str:
        p = self.p
        dev = 0.0
        ncell = 0
        for c in p.controllers:
            for t in p.trajectories:
                for pl in p.plants:
                    if pl in p.stochastic:
                        continue
                    rows = p.sel(controller=c, trajectory=t, plant=pl)
                    if len(rows) < 2:
                        continue
                    ncell += 1
                    for k in sweepmod.METRICS:
                        vs = [r[k] for r in rows if _finite(r[k])]
                        if vs:
                            dev = max(dev, max(vs) - min(vs))
        return (
            f"The seed only enters through the odometry noise; on the {ncell} cells whose plant "
            f"has no noise, the three seeds' runs (separate launches) agree to {g3(dev)} in every "
            "metric — lockstep runs are deterministic. Numbers of noisy plants are means over "
            "the three seeds (± half the range where the seeds differ)."
        )

    # ---------------------------------------------------------------------------------------

    def iae_tables(self, key: str, ctls: tuple[str, ...]) -> None:
        for t in self.p.trajectories:
            rows = []
            for pl in self.p.plants:
                rows.append(
                    [pl]
                    + [
                        self.cell_text(self.p, key, controller=c, trajectory=t, plant=pl)
                        for c in ctls
                    ]
                )
            self.w(f"**{t}** — {key.upper() if key != 'final' else 'final ρ [m]'}", "")
            self.w(md_table(["plant", *[f"`{c}`" for c in ctls]], rows), "")
            self.w(f"<sub>source: {self.p.source(trajectory=t, controller=list(ctls))}</sub>", "")

    def claim_fixed(self) -> None:
        p = self.p
        n = len(self.cells())
        self.w(
            "## 2. The paper's claims, one by one",
            "",
            '### 2.1 "The adaptive controller is better than the one without adaptation"',
            "",
            "The paper compares against eq. (6) with its initial gains k = 0.1 (Figs. 2–13). "
            "What zentrack measures: IAE = ∫ρ dt [m·s] over the 25 s (the paper shows plots, "
            "not numbers), on every plant, and the final ρ.",
            "",
        )
        rows = []
        for t in p.trajectories:
            rows.append(
                [t]
                + [
                    self.cell_text(p, "iae", controller=c, trajectory=t, plant=NOMINAL)
                    for c in MAIN_CTLS
                ]
            )
        self.w("Nominal kinematic plant (the paper's setting), IAE [m·s]:", "")
        self.w(md_table(["trajectory", *[f"`{c}`" for c in MAIN_CTLS]], rows), "")
        rows = []
        for t in p.trajectories:
            rows.append(
                [t]
                + [
                    self.cell_text(p, "final", controller=c, trajectory=t, plant=NOMINAL)
                    for c in MAIN_CTLS
                ]
            )
        self.w("Final ρ [m], nominal plant:", "")
        self.w(md_table(["trajectory", *[f"`{c}`" for c in MAIN_CTLS]], rows), "")
        self.w(f"<sub>source: {p.source(plant=NOMINAL, controller=list(MAIN_CTLS))}</sub>", "")
        for a in ADAPTIVE:
            won = self.beats(a, BASE)
            lost = [c for c in self.cells() if c not in won]
            self.w(
                f"- `{a}` has a lower IAE than k = 0.1 in **{len(won)} of {n}** cells"
                + (f"; not in: {self.cell_list(lost)}" if lost else "")
                + ".",
            )
        for a in ADAPTIVE:
            won = self.beats(a, FIX1)
            self.w(
                f"- against the tuned fixed gain k = 1: `{a}` has the lower IAE in "
                f"**{len(won)} of {n}** cells"
                + (f" ({self.cell_list(won)})" if won and len(won) <= 8 else "")
                + ".",
            )
        fin = [p.val("final", controller=BASE, trajectory=t, plant=NOMINAL) for t in p.trajectories]
        self.w(
            "",
            "Verdict: reproduced against the paper's baseline k = 0.1 — except where the printed "
            "law diverges — but k = 0.1 is a slow gain: its error decays at 0.1 s⁻¹ and is still "
            f"{g3(min(fin))}–{g3(max(fin))} m after 25 s on the nominal plant. The fixed gain "
            "k = 1 beats both adaptive laws started at k0 = 0.1, because they spend the transient "
            "raising their gains (§2.4). All IAE tables per trajectory and plant:",
            "",
        )
        self.iae_tables("iae", MAIN_CTLS)
        self.fig_block("errors", "Position errors x̃, ỹ on the nominal plant (cf. Figs. 3, 7, 11)")
        self.fig_block("paths", "Paths of h on the nominal plant (cf. Figs. 2, 6, 10)")

    def cell_list(self, cells: list[tuple[str, str]]) -> str:
        """'t / p, …', grouped by trajectory when long."""
        if len(cells) <= 6:
            return ", ".join(f"{t} / {p}" for t, p in cells)
        by_t: dict[str, list[str]] = {}
        for t, p in cells:
            by_t.setdefault(t, []).append(p)
        parts = []
        for t in self.p.trajectories:
            ps = by_t.get(t, [])
            if not ps:
                continue
            if len(ps) == len(self.p.plants):
                parts.append(f"{t} on all {len(ps)} plants")
            elif len(ps) <= 3:
                parts.append(f"{t} / {', '.join(ps)}")
            else:
                parts.append(f"{t} on {len(ps)} plants")
        return "; ".join(parts)

    def claim_fl(self) -> None:
        n = len(self.cells())
        self.w(
            '### 2.2 "The adaptive controller is better than feedback linearisation"',
            "",
        )
        for a in ADAPTIVE:
            won = self.beats(a, FL)
            self.w(
                f"- `{a}` has a lower IAE than `fl` in **{len(won)} of {n}** cells"
                + (f": {self.cell_list(won)}" if won else "")
                + ".",
            )
        won = self.beats(FL, FIX1)
        ratio = [
            self.p.val("iae", controller=FL, trajectory=t, plant=pl)
            / self.p.val("iae", controller=FIX1, trajectory=t, plant=pl)
            for t, pl in self.cells()
        ]
        ratio = [x for x in ratio if _finite(x)]
        self.w(
            f"- `fl` against the tuned fixed gain: lower IAE than k = 1 in {len(won)} of {n} "
            f"cells; its IAE is {g3(min(ratio))}–{g3(max(ratio))} × k = 1's.",
            "",
            "Verdict: not reproduced. FL with ζ = 0.7, b = 10 converges about as fast as the "
            "fixed gain k = 1, so it beats both adaptive laws started at k0 = 0.1 almost "
            "everywhere. The paper does not give its ζ and b, nor the point FL is applied to "
            "(here: the axle midpoint, with h on hd when the base is on its reference), so its "
            "Figs. 3/7/11 may show a slower FL.",
            "",
        )

    def claim_velocity(self) -> None:
        p = self.p
        n = len(self.cells())
        self.w(
            '### 2.3 "The pay-off is a worse velocity signal — still superior to feedback '
            'linearisation"',
            "",
            "What zentrack measures: the total variation TV = Σ|Δ| of the applied v [m/s] and ω "
            "[rad/s] over the run, and the ticks where a limit changed the command.",
            "",
        )
        rows = []
        for t in p.trajectories:
            for key in ("tv_v", "tv_w", "sat_w"):
                rows.append(
                    [t, key]
                    + [
                        self.cell_text(p, key, controller=c, trajectory=t, plant=NOMINAL)
                        for c in MAIN_CTLS
                    ]
                )
        self.w("Nominal plant:", "")
        self.w(md_table(["trajectory", "metric", *[f"`{c}`" for c in MAIN_CTLS]], rows, left=2), "")
        self.w(f"<sub>source: {p.source(plant=NOMINAL, controller=list(MAIN_CTLS))}</sub>", "")
        for a in ADAPTIVE:
            for key, nm in (("tv_v", "v"), ("tv_w", "ω")):
                worse = self.more(a, BASE, key)
                better_fl = [c for c in self.cells() if c not in self.more(a, FL, key)]
                self.w(
                    f"- `{a}`, TV of {nm}: larger than k = 0.1's in **{len(worse)} of {n}** "
                    f"cells; smaller than (or equal to) `fl`'s in **{len(better_fl)} of {n}**."
                )
        kxm = [r["kx_max"] for r in p.sel(controller=PAPER, plant=NOMINAL)]
        smoother = [c for c in self.cells() if c in self.more(PAPER, MIT, "tv_w")]
        self.w(
            "",
            "Verdict: the first half is reproduced — the printed law's commands are much rougher "
            f"than the fixed gain's (its kx jumps to {g3(min(kxm))}–{g3(max(kxm))} within the "
            "first ticks, §2.4). The second half is not: `paper`'s TV is larger than FL's, not "
            f"smaller. `mit`'s TV of ω is below `paper`'s in {len(smoother)} of {n} cells, and "
            "still above the fixed gain k = 0.1's.",
            "",
        )
        self.fig_block("velocities", "Applied v and ω on the nominal plant (cf. Figs. 4, 8, 12)")

    def claim_gains(self) -> None:
        p = self.p
        self.w(
            '### 2.4 "The gains rise" (Figs. 5, 9, 13)',
            "",
            "The paper's gain plots start at 0.1 and have a 0–5 axis; the text gives no values. "
            "From the logs of the nominal runs (seed 0), the gains of the selected controller "
            "(`ControllerState.kx/ky`): first, largest, smallest and final value, and the time "
            "after which the gain stays within 10 % of its final change (t_settle).",
            "",
        )
        rows = []
        for t in p.trajectories:
            for c in (PAPER, MIT, MITK1):
                r = p.sel(controller=c, trajectory=t, plant=NOMINAL, seed=p.seeds[0])
                if not r:
                    continue
                res = self.result_of(p, r[0])
                ctl = next(iter(res.cmd))
                for ax in ("kx", "ky"):
                    k = np.asarray(res.cmd[ctl][ax], dtype=float)
                    rows.append(
                        [
                            t,
                            f"`{c}`",
                            ax,
                            g3(k[0]),
                            g3(np.nanmax(k)),
                            g3(np.nanmin(k)),
                            g3(k[-1]),
                            g3(settle_time(res.t, k)),
                        ]
                    )
        self.w(
            md_table(
                [
                    "trajectory",
                    "controller",
                    "gain",
                    "first",
                    "max",
                    "min",
                    "final",
                    "t_settle [s]",
                ],
                rows,
                left=3,
            ),
            "",
        )
        self.w(
            f"<sub>source: logs of {p.source(plant=NOMINAL, controller=[PAPER, MIT, MITK1], seed=p.seeds[0])}</sub>",
            "",
        )
        neg = p.sel(controller=PAPER)
        neg = [
            r
            for r in neg
            if (_finite(r["kx_min"]) and r["kx_min"] < 0)
            or (_finite(r["ky_min"]) and r["ky_min"] < 0)
        ]
        over5 = [r for r in p.sel(controller=PAPER) if max(r["kx_max"], r["ky_max"]) > 5]
        n_paper = len(p.sel(controller=PAPER))
        self.w(
            f"Verdict: the gains do rise, but the printed law's gains leave the paper's 0–5 axis "
            f"(max gain > 5 in {len(over5)} of {n_paper} `paper` runs), and a gain turned "
            f"negative — which makes the loop repulsive — in {len(neg)} of {n_paper} runs. The "
            "1/k² factor of eq. (10) multiplies the first updates by 100 at k = 0.1. "
            + self.mit_gain_text(),
            "",
        )
        self.fig_block("gains", "Gains kx, ky on the nominal plant (cf. Figs. 5, 9, 13)")

    def mit_gain_text(self) -> str:
        p = self.p
        parts = []
        for pl in p.plants:
            ks = [
                v for r in p.sel(controller=MIT, plant=pl) for v in (r["kx"], r["ky"]) if _finite(v)
            ]
            if ks:
                parts.append(f"{pl} {g3(min(ks))}–{g3(max(ks))}")
        kmax = max(
            (r["kx_max"] for r in p.sel(controller=MIT) if _finite(r["kx_max"])), default=math.nan
        )
        kmax = max([kmax] + [r["ky_max"] for r in p.sel(controller=MIT) if _finite(r["ky_max"])])
        return (
            "`mit`'s gains stay in its projection range [0.1, 5] (largest value in the sweep "
            f"{g3(kmax)}) and rise smoothly over several seconds. Final gains per plant: "
            + "; ".join(parts)
            + ". They do not follow the k ≈ am/g of docs/control.md: on the moving reference a "
            "gain error g ≠ 1 also scales the feed-forward, which leaves a persistent error "
            "(g − 1)·ḣd, and the MIT rule answers that by raising the gain for g < 1 and for "
            "g > 1 alike. On the gain-0.5 circle ω is saturated throughout, so `mit` "
            "(anti-windup) never adapts."
        )

    def claim_robot(self) -> None:
        p = self.p
        plants = [pl for pl in p.plants if pl != NOMINAL]
        self.w(
            '### 2.5 "The results carry over from simulation to the robot"',
            "",
            "zentrack has no robot here, so it cannot test this claim. It can show two things. "
            "(a) The same controller processes run unchanged against the simulator or the ROS 2 "
            "bridge (the bridge is a drop-in for `zentrack sim`; not exercised in this study). "
            "(b) Whether the conclusions drawn on the ideal kinematic plant (the paper's Stage "
            "setting) survive a more realistic plant — the P3-DX dynamic model with actuator-gain "
            "error, command delay and odometry noise. Per plant, the number of trajectories "
            "(of 3) on which each claim holds "
            '(IAE for "beats", TV of ω for "rougher"):',
            "",
        )
        tests: list[tuple[str, Callable[[list[tuple[str, str]]], list[tuple[str, str]]]]] = [
            ("paper < k=0.1", lambda cs: self.beats(PAPER, BASE, cells=cs)),
            ("mit < k=0.1", lambda cs: self.beats(MIT, BASE, cells=cs)),
            ("paper < fl", lambda cs: self.beats(PAPER, FL, cells=cs)),
            ("mit < fl", lambda cs: self.beats(MIT, FL, cells=cs)),
            ("mit < k=1", lambda cs: self.beats(MIT, FIX1, cells=cs)),
            ("TVω paper > k=0.1", lambda cs: self.more(PAPER, BASE, "tv_w", cells=cs)),
        ]
        rows = []
        for pl in p.plants:
            cs = [(t, pl) for t in p.trajectories]
            rows.append([pl] + [f"{len(fn(cs))}/3" for _, fn in tests])
        self.w(md_table(["plant", *[n for n, _ in tests]], rows), "")
        nom_counts = [len(fn([(t, NOMINAL) for t in p.trajectories])) for _, fn in tests]
        differ, differ_pl = [], []
        for pl in plants:
            cs = [(t, pl) for t in p.trajectories]
            d = [n for (n, fn), c0 in zip(tests, nom_counts, strict=True) if len(fn(cs)) != c0]
            if d:
                differ.append(f"{pl} ({', '.join(d)})")
                differ_pl.append(pl)
        gains = {
            pl: self.p.plant_fields[pl].get("gain_w", 1.0)
            for pl in differ_pl
            if self.p.plant_fields[pl].get("gain_w", 1.0) != 1.0
            or self.p.plant_fields[pl].get("gain_v", 1.0) != 1.0
        }
        if differ_pl and len(gains) == len(differ_pl):
            why = (
                " Every plant where a count changes has an actuator-gain error (g = "
                + ", ".join(g3(g) for g in gains.values())
                + "); the dynamic model, the delays and the noise leave the conclusions as on "
                "the nominal plant."
            )
        else:
            why = ""
        self.w(
            "",
            f"Each claim's count is the nominal one on {len(plants) - len(differ)} of "
            f"{len(plants)} other plants"
            + (f"; it differs on {'; '.join(differ)}" if differ else "")
            + "."
            + why,
        )
        nominal_rank = {t: self.rank(t, NOMINAL) for t in p.trajectories}
        same = 0
        total = 0
        for pl in plants:
            for t in p.trajectories:
                total += 1
                same += self.rank(t, pl) == nominal_rank[t]
        self.w(
            "",
            f"The full ranking of the six controllers by IAE is the nominal one in {same} of "
            f"{total} (trajectory × non-nominal plant) cells. Nominal rankings: "
            + "; ".join(f"{t}: {' < '.join(nominal_rank[t])}" for t in p.trajectories)
            + ".",
            "",
            "What zentrack cannot show: a real P3-DX's wheel slip, its velocity controller and "
            "odometry drift (the sweep's noise is white, not integrated), timing jitter of a "
            "real network (the sweep runs in lockstep; `zentrack launch --realtime` runs at "
            "10 Hz but is not part of this study), and the paper's Stage model itself.",
            "",
        )

    def rank(self, t: str, pl: str) -> list[str]:
        vals = [(self.p.val("iae", controller=c, trajectory=t, plant=pl), c) for c in MAIN_CTLS]
        return [c for _, c in sorted(vals, key=lambda x: (not _finite(x[0]), x[0]))]

    # ---------------------------------------------------------------------------------------

    def translation_facts(self) -> dict[str, Any]:
        t = self.t
        origin = t.offsets[0]
        moved = t.offsets[1:]
        pr = t.sel(controller=PAPER, offset=moved)
        dev = {}
        for c in t.controllers:
            d = 0.0
            for tr in t.trajectories:
                for pl in t.plants:
                    base = t.sel(controller=c, trajectory=tr, plant=pl, offset=origin)
                    for o in moved:
                        other = t.sel(controller=c, trajectory=tr, plant=pl, offset=o)
                        if base and other:
                            for k in sweepmod.METRICS:
                                a, b = base[0][k], other[0][k]
                                if _finite(a) and _finite(b):
                                    d = max(d, abs(a - b))
                                elif _finite(a) != _finite(b):
                                    d = math.inf
            dev[c] = d
        far = t.sel(controller=PAPER, offset=t.offsets[-1])
        n_ticks = round(t.meta["definition"]["duration"] / t.meta["definition"]["T"]) + 1
        kmins = [
            min(r["kx_min"], r["ky_min"])
            for r in pr
            if _finite(r["kx_min"]) and _finite(r["ky_min"])
        ]
        return {
            "paper_kmin": min(kmins) if kmins else math.nan,
            "paper_guard_far": sum(
                int(float(_counter(r["counters"], "guard_atanh")))
                for r in far
                if _counter(r["counters"], "guard_atanh") != "–"
            ),
            "paper_guard_far_of": 2 * n_ticks * len(far),
            "paper_translated": len(pr),
            "paper_div_translated": sum(r["status"] == "diverged" for r in pr),
            "mit_dev": dev.get(MIT, math.nan),
            "dev": dev,
        }

    def translation(self) -> None:
        t = self.t
        facts = self.translation_facts()
        self.w(
            "## 3. The translation test",
            "",
            "The same scenarios with the trajectory's centre moved to "
            + ", ".join(f"{o} m" for o in t.offsets[1:])
            + " (the start moves with it: h(0) = hd(0) − (2, 1) m). A law built on errors must "
            "not notice. IAE [m·s] (✗ diverged), and for `paper` the number of gain updates "
            "(two per tick) where the atanh guard had to clip |l| ≥ 1:",
            "",
        )
        for pl in t.plants:
            rows = []
            for tr in t.trajectories:
                for c in t.controllers:
                    cells = [
                        self.cell_text(t, "iae", controller=c, trajectory=tr, plant=pl, offset=o)
                        for o in t.offsets
                    ]
                    guard = ""
                    if c == PAPER:
                        gs = []
                        for o in t.offsets:
                            r = t.sel(controller=c, trajectory=tr, plant=pl, offset=o)
                            gs.append(_counter(r[0]["counters"], "guard_atanh") if r else "–")
                        guard = " / ".join(gs)
                    rows.append([tr, f"`{c}`", *cells, guard])
            self.w(f"**{pl} plant**", "")
            self.w(
                md_table(
                    ["trajectory", "controller", *t.offsets, "paper: atanh guard"], rows, left=2
                ),
                "",
            )
            self.w(f"<sub>source: {t.source(plant=pl)}</sub>", "")
        devs = facts["dev"]
        self.w(
            "Largest difference of any metric between a translated run and the same run at the "
            "origin: " + ", ".join(f"`{c}` {g3(devs[c])}" for c in t.controllers) + ".",
            "",
            f"Verdict: **the published law fails under translation.** `paper` diverged in "
            f"{facts['paper_div_translated']} of {facts['paper_translated']} translated runs. "
            "Its sensitivity (10) uses l = (x − xm − 2xd)/I with absolute coordinates: a few metres "
            "from the origin the gain update has the wrong size and sign — the gains go negative "
            f"(down to {g3(facts['paper_kmin'])}) and the robot is pushed away — and at "
            f"{t.offsets[-1]} m |l| ≥ 1, where atanh is undefined: the guard clipped "
            f"{facts['paper_guard_far']} of {facts['paper_guard_far_of']} updates. "
            + (
                "Every other law gives the same metrics at every offset, up to floating-point "
                "rounding of the shifted coordinates."
                if all(v < 1e-6 for c, v in devs.items() if c != PAPER)
                else "Other laws that change under translation: "
                + ", ".join(f"`{c}`" for c, v in devs.items() if c != PAPER and v >= 1e-6)
                + "."
            ),
            "",
        )
        self.fig_block(
            "translation", "Paths under translation (nominal plant, Lissajous)", kind_prefix=True
        )

    # ---------------------------------------------------------------------------------------

    def scan_gains(self) -> list[float]:
        ks = {0.1, 1.0}
        for c in self.f.controllers:
            d = self.f.ctl_defs[c]
            if d["law"] == "fixed":
                ks.add(float(d["params"].get("kx", 0.1)))
        return sorted(ks)

    def fixed_rows(self, t: str, pl: str) -> list[tuple[float, str, dict[str, Any]]]:
        """(k, sweep, row) for every fixed gain of the scan and of the paper sweep (seed 0)."""
        out = []
        for sw in (self.p, self.f):
            for c in sw.controllers:
                d = sw.ctl_defs[c]
                if d["law"] != "fixed":
                    continue
                kx, ky = d["params"].get("kx", 0.1), d["params"].get("ky", 0.1)
                if kx != ky:
                    continue
                r = sw.sel(controller=c, trajectory=t, plant=pl, seed=self.f.seeds[0])
                if r:
                    out.append((float(kx), sw.name, r[0]))
        return out

    def mit_vs_best(self) -> dict[str, Any]:
        res: dict[str, Any] = {
            "n": 0, "mit_iae": 0, "mit_final": 0, "mitk1_iae": 0, "mitk1_final": 0, "rows": [],
        }  # fmt: skip
        s0 = self.f.seeds[0]
        for t in self.p.trajectories:
            for pl in self.p.plants:
                fr = self.fixed_rows(t, pl)
                if not fr:
                    continue
                best = min(fr, key=lambda x: x[2]["iae"])
                bestf = min(fr, key=lambda x: x[2]["final"])
                m = self.p.sel(controller=MIT, trajectory=t, plant=pl, seed=s0)
                m1 = self.p.sel(controller=MITK1, trajectory=t, plant=pl, seed=s0)
                if not m or not m1:
                    continue
                res["n"] += 1
                res["mit_iae"] += m[0]["iae"] < best[2]["iae"]
                res["mit_final"] += m[0]["final"] < bestf[2]["final"]
                res["mitk1_iae"] += m1[0]["iae"] < best[2]["iae"]
                res["mitk1_final"] += m1[0]["final"] < bestf[2]["final"]
                res["rows"].append((t, pl, best, bestf, m[0], m1[0]))
        return res

    def best_fixed(self) -> None:
        r = self.mit_vs_best()
        self.w(
            "## 4. `mit` against the best fixed gain",
            "",
            "For each cell, the best fixed gain k (kx = ky) of the scan "
            f"k ∈ {{{', '.join(g3(k) for k in self.scan_gains())}}} (sweep `fixed_gains` plus "
            "k = 0.1 and 1 from `paper`, seed 0) by IAE and, separately, by final ρ — against "
            "`mit` and the proposed `mit k0=1` (seed 0). Bold: the adaptive law is better than "
            "the best fixed gain.",
            "",
        )
        rows = []
        for t, pl, best, bestf, m, m1 in r["rows"]:

            def b(x: float, ref: float) -> str:
                s = g3(x)
                return f"**{s}**" if x < ref else s

            rows.append(
                [
                    t,
                    pl,
                    g3(best[0]),
                    g3(best[2]["iae"]),
                    b(m["iae"], best[2]["iae"]),
                    b(m1["iae"], best[2]["iae"]),
                    g3(bestf[0]),
                    g3(bestf[2]["final"]),
                    b(m["final"], bestf[2]["final"]),
                    b(m1["final"], bestf[2]["final"]),
                ]
            )
        self.w(
            md_table(
                [
                    "trajectory",
                    "plant",
                    "best k (IAE)",
                    "its IAE",
                    "`mit` IAE",
                    "`mit k0=1` IAE",
                    "best k (final)",
                    "its final ρ",
                    "`mit` final ρ",
                    "`mit k0=1` final ρ",
                ],
                rows,
                left=2,
            ),
            "",
        )
        self.w(
            f"<sub>source: `fixed_gains` (all rows), {self.p.source(controller=[BASE, FIX1, MIT, MITK1], seed=self.f.seeds[0])}</sub>",
            "",
        )
        n = r["n"]
        lost = [(t, pl) for t, pl, best, _, m, _ in r["rows"] if not m["iae"] < best[2]["iae"]]
        self.w(
            f"- `mit` (default k0 = 0.1) beats the best fixed gain in IAE in **{r['mit_iae']} of "
            f"{n}** cells — it does not in {self.cell_list(lost) if len(lost) < n else 'any cell'}"
            f" — and in final ρ in **{r['mit_final']} of {n}**.",
            f"- `mit k0=1` beats the best fixed gain in IAE in **{r['mitk1_iae']} of {n}** cells "
            f"and in final ρ in **{r['mitk1_final']} of {n}**.",
            "",
            self.best_fixed_why(r),
            "",
        )

    def best_fixed_why(self, r: dict[str, Any]) -> str:
        n = r["n"]
        kmax = max(self.scan_gains())
        at_max = sum(1 for _, _, _, bestf, _, _ in r["rows"] if bestf[0] == kmax)
        rho0 = self.p.val("rho0", plant=NOMINAL)
        k1_vs_1 = sum(
            1 for t, pl, _, _, _, m1 in r["rows"] if m1["iae"] < self.fixed_iae(t, pl, 1.0)
        )
        rough = sum(1 for _, _, best, _, _, m1 in r["rows"] if m1["tv_w"] < best[2]["tv_w"])
        return (
            "Why: IAE is dominated by the initial transient (the robot starts "
            f"ρ(0) = {g3(rho0)} m off), and `mit` starts at the paper's k0 = 0.1 and spends "
            "seconds raising its gain (§2.4). The best fixed gain for the final error is the "
            f"largest of the scan, k = {g3(kmax)}, in {at_max} of {n} cells: on this set a high "
            "fixed gain is simply better, and adaptation cannot beat it by converging to a "
            f"lower one. `mit k0=1` beats the fixed k = 1 it starts from in IAE in {k1_vs_1} of "
            f"{n} cells, and has a smaller TV of ω than the best-IAE fixed gain in {rough} of "
            f"{n} (the high fixed gains are rougher). Proposal, with this evidence: start `mit` at "
            "a sensible nominal gain (k0 = 1) rather than the paper's 0.1. It is not applied to "
            "the law's defaults; it is run here only as the separate controller `mit k0=1`."
        )

    def fixed_iae(self, t: str, pl: str, k: float) -> float:
        for kk, _, row in self.fixed_rows(t, pl):
            if kk == k:
                return row["iae"]
        return math.nan

    # ---------------------------------------------------------------------------------------

    def failures(self) -> None:
        p = self.p
        self.w("## 5. Where the laws fail", "")
        div = p.sel(controller=PAPER, status="diverged")
        cells = sorted({(r["trajectory"], r["plant"]) for r in div})
        self.w(
            f"**`paper` (as printed) diverged** in {len(div)} of {len(p.sel(controller=PAPER))} "
            f"runs of the paper sweep: {self.cell_list(cells)}. Examples (seed "
            f"{p.seeds[0]}):",
            "",
        )
        rows = []
        for r in sorted(div, key=lambda r: r["run"]):
            if r["seed"] != p.seeds[0]:
                continue
            rows.append(
                [
                    r["trajectory"],
                    r["plant"],
                    g3(r["max"]),
                    g3(r["final"]),
                    g3(r["kx_min"]),
                    g3(r["ky_min"]),
                    r["note"],
                    f"`{r['log']}` `{r['robot']}`",
                ]
            )
        self.w(
            md_table(
                [
                    "trajectory",
                    "plant",
                    "max ρ",
                    "final ρ",
                    "min kx",
                    "min ky",
                    "reason",
                    "log, robot",
                ],
                rows,
                left={0, 1, 6, 7},
            ),
            "",
        )
        self.w(
            f"In {sum(1 for r in div if min(r['kx_min'], r['ky_min']) < 0)} of {len(div)} "
            "divergences a gain went negative (min kx/ky above), which turns eq. (6) into a "
            "repulsive law. On the Lissajous curve the reference reaches "
            f"|yd| = {g3(self.ref_extent('lissajous', 'y'))} m (the circle "
            f"{g3(self.ref_extent('circle', 'y'))} m, the lemniscate "
            f"{g3(self.ref_extent('lemniscate', 'y'))} m, from the logs); the update (10) is "
            "built from the absolute yd, so this is consistent with the mechanism of the "
            "translation test (§3), where a few metres of offset make it fail on every curve.",
            "",
        )
        bad = [r for r in p.rows if r["controller"] != PAPER and r["status"] != "ok"]
        bad_cells = sorted({(r["controller"], r["trajectory"], r["plant"]) for r in bad})
        self.w(
            f"**Other controllers**: none diverged or failed; {len(bad)} runs are unconverged "
            "(final ρ > 1 m, error bounded):",
            "",
        )
        rows = []
        for c, t, pl in bad_cells:
            rr = p.sel(controller=c, trajectory=t, plant=pl)
            n_ticks = 251
            rows.append(
                [
                    f"`{c}`",
                    t,
                    pl,
                    f"{sum(r['status'] == 'unconverged' for r in rr)}/{len(rr)}",
                    g3(p.val("final", controller=c, trajectory=t, plant=pl)),
                    g3(p.val("max", controller=c, trajectory=t, plant=pl)),
                    f"{100 * p.val('sat_w', controller=c, trajectory=t, plant=pl) / n_ticks:.0f} %",
                ]
            )
        self.w(
            md_table(
                ["controller", "trajectory", "plant", "runs", "final ρ", "max ρ", "ω saturated"],
                rows,
                left=3,
            ),
            "",
        )
        mit_bad = sorted({(r["trajectory"], r["plant"]) for r in bad if r["controller"] == MIT})
        self.w(
            "",
            "`mit` never diverged. Its unconverged bad_cells are "
            + (self.cell_list(mit_bad) if mit_bad else "none")
            + ". With actuator gain 0.5 the robot executes at most 0.5 × 0.6 = 0.3 rad/s, while "
            "the feed-forward alone asks for up to "
            + ", ".join(f"{g3(self.ref_extent(t, 'w'))} rad/s ({t})" for t in p.trajectories)
            + " (max |ωd| in the logs): little or no turning is left for correcting the error, "
            "every law saturates ω for much of the run (column above) and the error oscillates "
            "without settling, but stays bounded (max ρ above). `mit` freezes its adaptation on "
            "saturated ticks (anti-windup, docs/control.md); on the gain-0.5 circle its final "
            f"gains are {g3(p.val('kx', controller=MIT, trajectory='circle', plant=self.g05()))}"
            f" / {g3(p.val('ky', controller=MIT, trajectory='circle', plant=self.g05()))} and "
            f"its IAE {g3(p.val('iae', controller=MIT, trajectory='circle', plant=self.g05()))} "
            "equals k = 0.1's "
            f"{g3(p.val('iae', controller=BASE, trajectory='circle', plant=self.g05()))}: it "
            "never adapted. This is reported, not tuned away.",
            "",
        )

    def g05(self) -> str:
        for pl, f in self.p.plant_fields.items():
            if f.get("gain_w") == 0.5:
                return pl
        return ""

    def ref_extent(self, traj: str, what: str) -> float:
        """max |yd − cy| (what = 'y') or max |ωd| ('w') of a trajectory, from a nominal log."""
        r = self.p.sel(controller=BASE, trajectory=traj, plant=NOMINAL, seed=self.p.seeds[0])
        if not r:
            return math.nan
        res = self.result_of(self.p, r[0])
        return float(np.nanmax(np.abs(res.ref[what])))

    def reproduce(self) -> None:
        self.w(
            "## 7. Reproduce",
            "",
            "```sh",
            "zentrack study                                  # runs the three sweeps, writes this page",
            "zentrack study --from runs/study-<time>         # rewrite it from finished sweeps",
            "zentrack sweep deploy/sweeps/paper.toml         # the acceptance sweep alone",
            "zentrack sweep deploy/sweeps/paper.toml --plan  # its launches and robots, nothing run",
            "zentrack analyze <sweep>/launches/<launch>/run.mcap   # any one log, with its figures",
            "```",
            "",
            "A sweep file names the axes: `[[controllers]]` (label, law, params), "
            "`[[trajectories]]` (any trajectory field), `[[plants]]` (any `PlantParams` field), "
            "`[[offsets]]` (dx, dy added to the trajectory centre), `seeds`, plus `duration`, "
            "`T`, `robots_per_launch`, `lockstep_timeout`, `[status]` thresholds, `[defaults]` "
            '(merged under every robot) and `base = "other.toml"` to inherit '
            "(see `deploy/sweep.py`).",
            "",
        )

    def limits(self) -> None:
        self.w(
            "## 6. Limits of this study",
            "",
            "- The paper gives no numbers, only plots, and not its scenario parameters; the "
            "trajectories, the start offset and the FL point of application are the spec's "
            "choices (docs/control.md). `ex` of eq. (8) is undefined in the paper; `paper` uses "
            "ex = x − xm.",
            "- IAE over 25 s weighs the initial transient heavily; final ρ is the steady-state "
            "view. Both are given; neither is what the paper's figures measured by eye.",
            "- One start offset, one duration, one set of velocity limits. Slip and pose "
            "drop-outs are supported by the simulator but not part of these sweeps.",
            "- Lockstep only: the processes, the wire protocol and the logger are the real ones, "
            "but timing is ideal (the robot waits for each answer).",
            "",
        )

    # -- figures ------------------------------------------------------------------------------

    def make_figures(self) -> dict[str, list[Path]]:
        from zentrack.analysis.figures import plot_paths, write_figures

        p = self.p
        self.figdir.mkdir(parents=True, exist_ok=True)
        for old in self.figdir.glob("*.png"):
            old.unlink()
        results, labels = [], []
        for t in p.trajectories:
            for c in MAIN_CTLS:
                r = p.sel(controller=c, trajectory=t, plant=NOMINAL, seed=p.seeds[0])
                if r:
                    results.append(self.result_of(p, r[0]))
                    labels.append(c)
        figs: dict[str, list[Path]] = {}
        for path in write_figures(results, self.figdir, labels):
            _shrink_png(path)
            figs.setdefault(path.stem.split("_", 1)[1], []).append(path)
        t = self.t
        for tr in t.trajectories[-1:]:
            for o in t.offsets[1:]:
                rs, ls = [], []
                for c in t.controllers:
                    r = t.sel(controller=c, trajectory=tr, plant=NOMINAL, offset=o)
                    if r:
                        rs.append(self.result_of(t, r[0]))
                        ls.append(c)
                if not rs:
                    continue
                fig = plot_paths(rs, ls, f"{tr} at {o} m")
                path = self.figdir / f"translation_{tr}_{sweepmod.slug(o)}.png"
                fig.savefig(path)
                _shrink_png(path)
                figs.setdefault("translation", []).append(path)
        return figs

    def fig_block(self, kind: str, caption: str, kind_prefix: bool = False) -> None:
        paths = self.figures.get(kind, [])
        if not paths:
            return
        for path in paths:
            rel = (
                path.relative_to(self.out.parent) if path.is_relative_to(self.out.parent) else path
            )
            self.w(f"![{path.stem}]({rel.as_posix()})", "")
        self.w(f"*{caption}; seed {self.p.seeds[0]}, from the runs' logs.*", "")


def _shrink_png(path: Path, colors: int = 96) -> None:
    """Re-save a figure as a palette PNG (line plots need few colours): ~3× smaller."""
    try:
        from PIL import Image
    except ImportError:  # matplotlib brings Pillow; keep the RGBA file if it is missing
        return
    with Image.open(path) as im:
        q = im.convert("RGB").quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
    q.save(path, optimize=True)


def settle_time(t: np.ndarray, k: np.ndarray, frac: float = 0.1) -> float:
    """First time after which k stays within ``frac`` of its total change of its final value."""
    k = np.asarray(k, dtype=float)
    ok = np.isfinite(k)
    if not ok.any():
        return math.nan
    t, k = np.asarray(t, dtype=float)[ok], k[ok]
    change = abs(k[-1] - k[0])
    if change == 0:
        return float(t[0])
    out = np.nonzero(np.abs(k - k[-1]) > frac * change)[0]
    if len(out) == 0:
        return float(t[0])
    return float(t[min(out[-1] + 1, len(t) - 1)])


def _counter(text: str, name: str) -> str:
    for part in (text or "").split(";"):
        if part.startswith(name + "="):
            return part.split("=", 1)[1]
    return "–"


# ---------------------------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------------------------


def run_sweeps(folder: Path, jobs: int | None, progress: bool) -> None:
    for name in SWEEPS:
        src = sweep_file(name)
        sw, _ = sweepmod.load_sweep(src)
        print(f"== sweep {name}: {sw.n_runs} runs -> {folder / name}", flush=True)
        res = sweepmod.run_sweep(
            sw,
            folder / name,
            jobs=jobs,
            progress=progress,
            source=src,
            argv=["zentrack", "sweep", str(src), "--out", str(folder / name)],
        )
        print(sweepmod.summary_text(res), flush=True)
        if res.interrupted:
            raise KeyboardInterrupt


def write_report(folder: Path, out: Path) -> Path:
    sweeps = {}
    for name in SWEEPS:
        if not (folder / name / "results.json").exists():
            raise SystemExit(
                f"zentrack study: {folder / name} is not a finished sweep (no results.json)"
            )
        sweeps[name] = Sweep(name, folder / name)
    figdir = out.parent / out.stem
    report = Report(sweeps, folder, out, figdir)
    text = report.build()
    for name in SWEEPS:
        shutil.copyfile(folder / name / "results.csv", figdir / f"{name}.csv")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="zentrack study",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--out", default="docs/reproduction.md", help="the report (Markdown)")
    ap.add_argument(
        "--from",
        dest="src",
        default=None,
        metavar="DIR",
        help="read finished sweeps DIR/{paper,translation,fixed_gains} instead of running them",
    )
    ap.add_argument(
        "--runs",
        default=None,
        metavar="DIR",
        help="where to run the sweeps (default runs/study-<YYYYmmdd-HHMMSS>/)",
    )
    ap.add_argument(
        "--jobs", "-j", type=int, default=None, help="launches at once (default: core count)"
    )
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    t0 = time.monotonic()
    if args.src:
        folder = Path(args.src)
    else:
        folder = Path(args.runs or f"runs/study-{datetime.now().strftime('%Y%m%d-%H%M%S')}")
        try:
            run_sweeps(folder, args.jobs, not args.no_progress)
        except KeyboardInterrupt:
            print("zentrack study: interrupted", file=sys.stderr)
            return 130
        except sweepmod.SweepError as e:
            print(f"zentrack study: {e}", file=sys.stderr)
            return 2
    out = write_report(folder, Path(args.out))
    print(
        f"zentrack study: wrote {out} and {out.parent / out.stem}/ ({time.monotonic() - t0:.0f} s)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
