"""Analysis speed: ``zentrack analyze`` on a 1-hour, 10-robot log, next to a raw iteration
over the same file with the mcap reader.

The log: 10 robots (laws fixed, paper, mit, fl in turn, circle), 3600 s at T = 0.1 s — run in
lockstep through ``zentrack launch`` when the launcher gets there within ``LOCKSTEP_BUDGET_S`` (600 s)
(estimated from a 30 s run first); otherwise written by the logger's writer
(:class:`zentrack.messages.logfile.McapLog`) from the in-process simulation, which gives the
same channels, message types and counts (``bench._helpers genlog``).  The JSON says which.

Timed as whole processes (interpreter start-up and imports included on both sides), best of
``REPEAT``:

- ``raw``: ``python -m bench._helpers rawread FILE`` — iterate every message (mcap reader,
  zstd chunks decompressed), and ``--unpack`` (+ msgpack decode of every payload);
- ``analyze``: ``zentrack analyze FILE --out DIR`` (metrics, the paper's figures, report), and
  ``--no-figures`` (metrics only);
- ``read_log`` (attribution): ``zentrack.analysis.log.read_log`` + ``to_result`` in process;
  ``figures_s`` = ``analyze`` − ``analyze --no-figures`` (the figures, ``metrics.json`` and
  ``report.md``; ``--no-figures`` imports no matplotlib).

``raw`` is the mcap reader's ``iter_messages(log_time_order=False)``, which turns every chunk
of the file into ``Message`` objects before it yields the first one; ``read_log`` does not go
through it (``zentrack.analysis.mcapread``: message indexes → numpy offsets → one msgspec
decode per channel batch), so it can be faster than ``raw``.
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

from bench._common import PY, REPO, Proc, clean_run, helper_argv, run_helper, zentrack_argv
from bench._topology import analyze_available, launch, launcher_available, loop_metrics, read_log

NAME = "analysis"
TARGET = "≤ 3× raw, metrics alone (--no-figures) ≤ 1.5×"
LOCKSTEP_BUDGET_S = 600.0
REPEAT = 3
REPEAT_ANALYZE = 2
LAWS = ("fixed", "paper", "mit", "fl")


def scenario_text(n: int = 10, duration: float = 3600.0) -> str:
    lines = [
        'name = "analysis_10x1h"',
        f"duration = {duration!r}",
        "T = 0.1",
        'timing = "lockstep"',
        "seed = 0",
        "",
        "[defaults.trajectory]",
        'shape = "circle"',
        "",
    ]
    for i in range(n):
        law = LAWS[i % len(LAWS)]
        lines += [
            "[[robots]]",
            f'name = "r{i}"',
            "[[robots.controllers]]",
            f'name = "{law}"',
            f'law = "{law}"',
            "",
        ]
    return "\n".join(lines)


def timed(argv: list[str], logdir: Path, tag: str, timeout: float) -> tuple[float, Proc]:
    t0 = time.perf_counter()
    p = Proc(tag, argv, logdir)
    rc = p.wait(timeout)
    wall = time.perf_counter() - t0
    if rc != 0:
        raise RuntimeError(f"{tag}: rc {rc}: {p.stderr()[-2000:]}")
    return wall, p


def _best(argv: list[str], logdir: Path, tag: str, n: int) -> dict[str, Any]:
    return {"s": round(min(timed(argv, logdir, f"{tag}{i}", 3600)[0] for i in range(n)), 2)}


def analyze_argv(log: Path, out: Path) -> list[str]:
    help_text = subprocess.run(
        zentrack_argv("analyze", "--help"), capture_output=True, text=True, cwd=REPO, timeout=60
    ).stdout
    argv = zentrack_argv("analyze", str(log))
    if "--out" in help_text:
        argv += ["--out", str(out)]
    return argv


def run(opts: argparse.Namespace) -> dict[str, Any]:
    logdir = Path(tempfile.mkdtemp(prefix="bench-analysis-"))
    duration = 300.0 if opts.quick else 3600.0
    sc = logdir / "analysis_10x1h.toml"
    sc.write_text(scenario_text(10, duration))
    source: dict[str, Any] = {}
    log: Path | None = None
    if launcher_available():
        probe = launch(sc, "lockstep", logdir / "probe", ["duration=30"], timeout=600)
        spans = loop_metrics(read_log(probe.out), 0.1)["spans"]
        speed = 30.0 / max((int(b) - int(a)) / 1e9 for a, b, _, _ in spans)
        predicted = duration / speed
        source["lockstep_probe"] = {"speed_x": round(speed, 1), "predicted_s": round(predicted)}
        if predicted <= LOCKSTEP_BUDGET_S:
            t0 = time.perf_counter()
            lr = launch(sc, "lockstep", logdir / "run", [], timeout=predicted * 3 + 300)
            source.update(
                kind="lockstep (zentrack launch --lockstep)",
                rc=lr.rc,
                wall_s=round(time.perf_counter() - t0, 1),
                command=" ".join(lr.argv),
            )
            st = read_log(lr.out).logger_stats()
            source["logger"] = {k: st.get(k) for k in ("received", "dropped", "messages")}
            log = lr.out
        else:
            source["why_not_lockstep"] = (
                f"predicted {predicted:.0f} s > budget {LOCKSTEP_BUDGET_S:.0f} s"
            )
    else:
        source["why_not_lockstep"] = "zentrack launch not installed"
    gen_path = logdir / "generated.mcap"
    gen = run_helper("genlog", ["genlog", str(sc), "--out", str(gen_path)], logdir, 1800)
    source["generated"] = gen
    files = {"lockstep": log, "writer": gen_path} if log is not None else {"writer": gen_path}
    primary = "lockstep" if log is not None else "writer"
    results: dict[str, Any] = {}
    for name, f in files.items():
        r: dict[str, Any] = {"file": str(f), "mb": round(f.stat().st_size / 1e6, 1)}
        itf: dict[str, Any] = {}
        for tag, extra in (("raw", []), ("raw_unpack", ["--unpack"])):
            m = clean_run(
                lambda t=tag, e=extra, f=f, nm=name: _best(
                    helper_argv("rawread", str(f), *e), logdir, f"{nm}_{t}", REPEAT
                ),
                tag,
            )
            r[f"{tag}_s"] = m["s"]
            itf[tag] = m["interference"]["foreign_cores_avg"]
        res = run_helper(f"{name}_count", ["rawread", str(f)], logdir, 600)
        r["messages"] = res["messages"]
        rl = run_helper(f"{name}_readlog", ["readlog", str(f)], logdir, 1800)
        r["read_log_in_process_s"] = rl["read_log_s"]
        r["to_result_in_process_s"] = rl["to_result_s"]
        if analyze_available():
            for tag, extra in (("analyze", []), ("analyze_no_figures", ["--no-figures"])):
                out = logdir / f"{tag}_{name}"
                argv = [*analyze_argv(f, out), *extra]
                m = clean_run(
                    lambda a=argv, t=tag, nm=name: _best(a, logdir, f"{nm}_{t}", REPEAT_ANALYZE),
                    tag,
                )
                r[f"{tag}_s"] = m["s"]
                itf[tag] = m["interference"]["foreign_cores_avg"]
                r[f"{tag}_command"] = " ".join(argv)
                r[f"ratio_{tag}_over_raw"] = round(r[f"{tag}_s"] / r["raw_s"], 2)
                r[f"ratio_{tag}_over_raw_unpack"] = round(r[f"{tag}_s"] / r["raw_unpack_s"], 2)
        else:
            r["analyze_s"] = None
            r["analyze_missing"] = "zentrack analyze (zentrack.analysis.cli) is not installed"
        if r.get("analyze_s") and r.get("analyze_no_figures_s"):
            r["figures_s"] = round(r["analyze_s"] - r["analyze_no_figures_s"], 2)
        r["foreign_cores_during"] = itf
        results[name] = r
    p = results[primary]
    return {
        "target": TARGET,
        "log_duration_s": duration,
        "robots": 10,
        "primary": primary,
        "source": source,
        "files": results,
        "ratio_analyze_over_raw": p.get("ratio_analyze_over_raw"),
        "target_met": (
            p["ratio_analyze_over_raw"] <= 3.0
            and (p.get("ratio_analyze_no_figures_over_raw") or 99.0) <= 1.5
        )
        if p.get("analyze_s")
        else None,
        "python": PY,
        "logs": str(logdir),
    }


def table(res: dict[str, Any]) -> tuple[str, list[str], list[list[Any]]]:
    header = [
        "log",
        "messages",
        "MB",
        "raw s",
        "raw+unpack s",
        "read_log s (in proc)",
        "analyze s",
        "× raw",
        "--no-figures s",
        "× raw",
    ]
    rows = []
    for name, r in res["files"].items():
        rows.append(
            [
                name,
                r["messages"],
                r["mb"],
                r["raw_s"],
                r["raw_unpack_s"],
                r["read_log_in_process_s"],
                r.get("analyze_s"),
                r.get("ratio_analyze_over_raw"),
                r.get("analyze_no_figures_s"),
                r.get("ratio_analyze_no_figures_over_raw"),
            ]
        )
    return (
        f"analysis speed, {res['robots']} robots × {res['log_duration_s']:g} s "
        f"(target {TARGET}); primary log: {res['primary']}",
        header,
        rows,
    )
