"""The fair comparison (issue 16): the study tunes each law's own parameter on the nominal
plant with the code of ``zentrack tune`` (:func:`run_tunes`), writes a sweep with the tuned
values in (:func:`fair_doc` → ``deploy/sweeps/fair.toml``), and the page compares the laws on
it (:mod:`.comparison`).  This module is the shell of that step: files and the Dask client.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from zentrack.deploy import shipped
from zentrack.deploy.experiments.study.rows import BASE, FL, MIT
from zentrack.deploy.experiments.sweep.engine import open_client
from zentrack.deploy.experiments.tune import load_tune
from zentrack.deploy.experiments.tune.search import report, run_tune, write_outputs

#: the fair sweep's controllers (labels)
FIXED_T, MIT_T, GAIN_T = "fixed tuned", "mit tuned k0", "gainadapt tuned"
FAIR_CTLS = (FIXED_T, MIT, MIT_T, GAIN_T, FL, BASE)
#: the adaptive laws compared with the tuned fixed gain
FAIR_ADAPTIVE = (MIT, MIT_T, GAIN_T)
#: tuned law → (its tune file's stem, the fair controller it sets)
TUNED = {"fixed": ("study_fixed", FIXED_T), "gainadapt": ("study_gainadapt", GAIN_T),
         "mit": ("study_mit", MIT_T)}  # fmt: skip
#: seeds of the fair sweep (every plant gets them; on a noiseless plant they agree)
FAIR_SEEDS = (0, 1, 2, 3, 4)
#: the plants that change during the run come from this sweep (all but its nominal)
DRIFT = "drift"

def tune_file(stem: str) -> Path:
    return shipped("tunes", f"{stem}.toml")


def run_tunes(folder: Path, jobs: int | None, say: Any = print) -> dict[str, dict[str, Any]]:
    """Each law of :data:`TUNED` tuned with ``zentrack tune``'s code on one Dask client of the
    sweep engine; the outputs in ``folder/<law>/`` (tuned.toml, tune.json).  Returns the
    tune.json reports by law."""
    out: dict[str, dict[str, Any]] = {}
    with open_client(None, jobs) as client:
        for law, (stem, _) in TUNED.items():
            td, _ = load_tune(tune_file(stem))
            res = run_tune(td, client)
            write_outputs(res, folder / law)
            out[law] = report(res)
            best = res.best
            say(
                f"== tune {td.name}: "
                + ", ".join(f"{k} = {v:.4g}" for k, v in best["params"].items())
                + f", mean IAE {best['objective']:.4g} ({len(res.trials)} trials)"
            )
    return out


def load_tunes(folder: Path) -> dict[str, dict[str, Any]]:
    """The tune.json reports of a study folder (``folder/tune/<law>/``), those that exist."""
    out = {}
    for law in TUNED:
        p = folder / "tune" / law / "tune.json"
        if p.exists():
            out[law] = json.loads(p.read_text())
    return out


def fair_doc(
    paper: Mapping[str, Any], drift: Mapping[str, Any], tunes: Mapping[str, Mapping[str, Any]]
) -> dict[str, Any]:
    """The fair sweep (a self-contained sweep document): paper.toml's settings, trajectories
    and plants plus drift.toml's time-varying plants, :data:`FAIR_SEEDS`, and the controllers of
    :data:`FAIR_CTLS` with the tuned parameters written in (``tunes``: tune.json by law)."""
    doc = {k: copy.deepcopy(v) for k, v in paper.items() if k not in ("base",)}
    doc["name"] = "fair"
    doc["description"] = (
        "The fair comparison: the fixed gain, mit's k0 and gainadapt's k tuned on the nominal "
        "plant (mean IAE over the three paths, zentrack tune), against mit, fl and the paper's "
        "k = 0.1, on the paper's plants and on plants that change during the run."
    )
    doc["seeds"] = list(FAIR_SEEDS)
    labels = {p["label"] for p in paper["plants"]}
    doc["plants"] = [copy.deepcopy(p) for p in paper["plants"]] + [
        copy.deepcopy(p) for p in drift["plants"] if p["label"] not in labels
    ]
    doc["controllers"] = tuned_controllers(FAIR_CTLS, paper["controllers"], tunes)
    return doc


def tuned_controllers(
    labels: Sequence[str],
    controllers: Sequence[Mapping[str, Any]],
    tunes: Mapping[str, Mapping[str, Any]],
) -> list[dict[str, Any]]:
    """The sweep controllers of ``labels``: a tuned one (:data:`TUNED`) at ``tunes``' best
    values, any other as ``controllers`` (a sweep file's) has it."""
    by_label = {c["label"]: c for c in controllers}
    tuned_label = {lab: law for law, (_, lab) in TUNED.items()}
    ctls: list[dict[str, Any]] = []
    for label in labels:
        law = tuned_label.get(label)
        if law is not None:
            params = dict(tunes[law]["best"]["law_params"])
            ctls.append({"label": label, "name": law + "_tuned", "law": law, "params": params})
        else:
            ctls.append(copy.deepcopy(dict(by_label[label])))
    return ctls


def fair_header(tunes: Mapping[str, Mapping[str, Any]]) -> str:
    lines = [
        "# The fair comparison (issue 16) — WRITTEN BY `zentrack study`: do not edit; it is",
        "# rewritten with the parameters each run of the study tunes (deploy/tunes/study_*.toml,",
        "# on the nominal plant, mean IAE over the three paths):",
    ]
    for law, rep in tunes.items():
        b = rep["best"]
        ps = ", ".join(f"{k} = {v:.6g}" for k, v in b["params"].items())
        lines.append(f"#   {law}: {ps} (mean IAE {b['objective']:.6g}, trial {b['number']})")
    lines.append("# Run alone:  zentrack sweep deploy/sweeps/fair.toml")
    return "\n".join(lines) + "\n"


__all__ = [
    "FAIR_ADAPTIVE",
    "FAIR_CTLS",
    "FAIR_SEEDS",
    "FIXED_T",
    "GAIN_T",
    "MIT_T",
    "TUNED",
    "fair_doc",
    "fair_header",
    "load_tunes",
    "run_tunes",
    "tune_file",
]
