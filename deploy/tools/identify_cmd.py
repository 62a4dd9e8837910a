"""``zentrack identify LOG [--robot R] [--model kinematic|dynamic] [--max-delay N]
[--out plant.toml] [--no-figures] [--json]``: a robot's plant identified from its log.

Fits the command delay (ticks, with a sub-tick part for the dynamic model), the static gains and the velocity time constants (and,
where the log identifies them, the dynamic model's cross terms θ3, θ5) from the Applied
commands and the measured velocities; prints the fit, its residuals and the pose drift of the
identified plant re-simulating the log's commands; ``--out`` writes the plant table (TOML,
usable as ``[robots.plant]``, as a sweep's ``[[plants]]`` entry with a ``label``, and as
``zentrack replay --plant``) and beside it the fit's figure, ``plant_fit.png`` and
``plant_fit.svg`` (the table's name + ``_fit``: the identified plant's v and ω under the logged
commands against the measured ones, and the residuals; ``--no-figures``: none).  Without
``--out`` both go to ``runs/identify-<YYYYmmdd-HHMMSS>/plant.toml`` (``--no-figures``: nothing
written).  A residual that says the model does not fit is a warning (in
the summary, the table's header and on stderr).  The fitting is ``analysis/identify.py``;
docs/replay.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import tomli_w

from zentrack.analysis.identify import (
    MAX_DELAY,
    Identification,
    IdentifyError,
    check_max_delay,
    identify,
    response,
    series,
)
from zentrack.analysis.log import NotALog, RunLog, read_log
from zentrack.analysis.plots import plot_identify, save
from zentrack.analysis.replay import ReplayError
from zentrack.analysis.report import command_out, jsonable
from zentrack.analysis.table import left_of, sig, text
from zentrack.options import Parser, add_json, add_out, examples, existing, fail

#: the plant table's name in the default folder
PLANT = "plant.toml"


def toml_text(ident: Identification, source: str) -> str:
    """The plant table with a comment header saying where it comes from and how well it fits."""
    d = ident.as_dict()
    head = [
        f"# plant of robot {ident.robot} identified from {source} (zentrack identify, "
        f"model {ident.model})",
        f"# delay {sig(ident.delay)} ticks ({sig(ident.delay * ident.T)} s); gain v {sig(ident.v.gain, 4)}, ω "
        f"{sig(ident.w.gain, 4)}; τ v {sig(ident.v.tau, 4)} s, ω {sig(ident.w.tau, 4)} s",
        f"# residual RMS v {sig(ident.v.sim_residual)} m/s, ω {sig(ident.w.sim_residual)} rad/s "
        f"(simulated); pose drift RMS {sig(d['drift']['rms'])} m "
        f"(nominal plant {sig(d['drift_nominal']['rms'])} m)",
        "# usable as [robots.plant] in a scenario or, with a label, as a sweep's [[plants]]",
    ]
    if ident.whole:
        w = ident.whole
        head.insert(
            3,
            f"# the table runs whole ticks: refitted with delay_ticks = {ident.delay_ticks}, "
            f"τ v {sig(w['tau_v'], 4)} s, ω {sig(w['tau_w'], 4)} s, gain v {sig(w['gain_v'], 4)}, "
            f"ω {sig(w['gain_w'], 4)}",
        )
    head += [f"# warning: {w}" for w in ident.warnings]
    head += [f"# note: {n}" for n in ident.notes]
    return "\n".join(head) + "\n" + tomli_w.dumps(ident.plant_table())


def summary(ident: Identification) -> str:
    rows = [
        [
            ax.name,
            sig(ax.gain, 4),
            sig(ax.tau, 4),
            sig(ax.residual),
            sig(ax.sim_residual),
            ax.method,
        ]
        for ax in (ident.v, ident.w)
    ]
    d = ident.as_dict()
    lines = [
        f"robot {ident.robot}: model {ident.model}, delay {sig(ident.delay)} ticks "
        f"({sig(ident.delay * ident.T)} s; {ident.samples} samples, T = {ident.T:g} s)",
        "",
        text(["axis", "gain", "tau [s]", "resid 1-step", "resid sim", "method"], rows, left_of(1)),
        "",
        f"θ3 = {sig(ident.theta3)}, θ5 = {sig(ident.theta5)}",
        f"pose drift (log's commands through the identified plant): RMS {sig(d['drift']['rms'])} m, "
        f"max {sig(d['drift']['max'])} m, final {sig(d['drift']['final'])} m; nominal plant: "
        f"RMS {sig(d['drift_nominal']['rms'])} m",
    ]
    if ident.drift_truth:
        t = ident.drift_truth
        lines.append(
            f"against the logged ground truth (truth key; the fit used the measured pose): "
            f"RMS {sig(t['rms'])} m, max {sig(t['max'])} m, final {sig(t['final'])} m"
        )
    lines += [f"warning: {w}" for w in ident.warnings]
    lines += [f"note: {n}" for n in ident.notes]
    return "\n".join(lines)


def fit_figure(log: RunLog, ident: Identification, stem: Path) -> list[Path]:
    """The identified plant's velocities under the logged commands against the measured ones,
    and the residuals (``stem``.png, .svg)."""
    _, s = series(log, ident.robot)
    resp = response(s, ident.plant())
    rms = {k: float(np.sqrt(np.nanmean((resp[f"y_{k}"] - resp[f"m_{k}"]) ** 2))) for k in "vw"}
    taus = (ident.whole.get(f"tau_{k}", ax.tau) for k, ax in (("v", ident.v), ("w", ident.w)))
    title = (
        f"Plant of robot {ident.robot} identified ({ident.model})\ndelay {ident.delay_ticks} "
        "tick(s), τ v {} s, ω {} s; residual RMS v {} m/s, ω {} rad/s".format(
            *(sig(x, 3) for x in taus), sig(rms["v"]), sig(rms["w"])
        )
    )
    return save(plot_identify(resp, title), stem)


DESCRIPTION = """\
Identify a robot's plant from its log: the command delay, the static gains,
the velocity time constants (and the dynamic model's cross terms) from the
Applied commands and the measured velocities.  Prints the fit and its
residuals; writes the plant table (TOML: [robots.plant], a sweep's [[plants]],
replay --plant) and the fit's figure beside it.  Details: docs/replay.md."""

PROG = "zentrack identify"


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(
        prog=PROG,
        description=DESCRIPTION,
        epilog=examples(
            "zentrack identify runs/mujoco_circle-20260101-120000",
            "zentrack identify run.mcap --model kinematic --out plant.toml --no-figures",
        ),
    )
    ap.add_argument("log", help="a zentrack MCAP log, or a run folder")
    ap.add_argument("--robot", help="the robot (default: the log's only one)")
    ap.add_argument("--model", choices=("dynamic", "kinematic"), default="dynamic")
    ap.add_argument(
        "--max-delay", type=int, default=MAX_DELAY, help="largest delay tried (ticks, ≥ 0)"
    )
    add_out(
        ap,
        "PLANT.toml",
        "write the plant table there, and its fit's figure beside it (PLANT_fit.png/.svg) "
        f"(default runs/identify-<YYYYmmdd-HHMMSS>/{PLANT})",
    )
    ap.add_argument(
        "--no-figures",
        action="store_true",
        help="no PLANT_fit.png/.svg (nor matplotlib); without --out: nothing written",
    )
    add_json(ap, "the identification")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        check_max_delay(args.max_delay)  # before reading a log
    except IdentifyError as e:
        fail(PROG, str(e))
    path = existing(PROG, args.log)
    try:
        log = read_log(path)
        ident = identify(log, args.robot, args.model, args.max_delay)
    except (ReplayError, NotALog) as e:
        fail(PROG, str(e))
    written = []
    out = Path(args.out) if args.out else None if args.no_figures else command_out("identify") / PLANT
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(toml_text(ident, path.name))
        written.append(out)
        if not args.no_figures:
            written += fit_figure(log, ident, out.with_name(f"{out.stem}_fit"))
    for w in ident.warnings:
        print(f"{PROG}: warning: {w}", file=sys.stderr)
    if args.json:
        print(json.dumps(jsonable(ident.as_dict()), allow_nan=False))
    else:
        print(summary(ident))
        if written:
            print(f"\nwritten: {', '.join(map(str, written))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
