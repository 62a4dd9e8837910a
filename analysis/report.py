"""Analysis of one run's log: metrics rows, the paper's figures, ``report.md``.

:func:`analyze_run` is the one entry point (``zentrack analyze`` and the demo call it).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from zentrack import __version__
from zentrack.analysis.align import to_result
from zentrack.analysis.log import RunLog, read_log
from zentrack.analysis.metrics import (
    EXTRA_METRIC_NAMES,
    ID_COLUMNS,
    LOG_COUNT_NAMES,
    SHORT_METRIC_NAMES,
    TABLE_COLUMNS,
    extra_metrics,
    format_table,
    result_row,
    trapezoid,
)
from zentrack.analysis.style import (
    EVENT_CATEGORIES,
    Controllers,
    controller_label,
    gain_heads,
    law_of,
    row_laws,
    run_label,
    scenario_controllers,
)
from zentrack.analysis.table import cell, left_in, markdown
from zentrack.messages.wire import DEFAULT_PREFIX, WireError, parse_key

#: the main table (same columns as ``zentrack simulate``)
MAIN_COLUMNS = list(TABLE_COLUMNS)
#: the second table
EXTRA_COLUMNS = [
    "robot",
    "settle_5cm",
    "effort_v",
    "effort_w",
    "saturated",
    "sat_dv",
    "sat_dw",
    "deadman",
    "timeouts",
    "late",
    "switches",
    *LOG_COUNT_NAMES[:-1],
]
AXIS_COLUMNS = ["robot", *(n for n in EXTRA_METRIC_NAMES if n[-2:] in ("_x", "_y"))]
#: a robot whose pose is odometry and whose ground truth is in the log (the ``truth`` key):
#: how far the pose the controllers saw was from the truth (m, rad), and the tracking error of
#: the true point h (``iae`` above is the one the controllers saw)
TRUTH_COLUMNS = ["robot", "odom_err_rms", "odom_err_max", "odom_err_final", "odom_dtheta_max", "iae_truth"]


def run_rows(log: RunLog) -> tuple[list[dict[str, Any]], list[Any]]:
    """One metrics row per robot (and the SimResult arrays rebuilt from the log)."""
    rows: list[dict[str, Any]] = []
    results: list[Any] = []
    for name in _robot_order(log):
        res = to_result(log, name)
        row = {**result_row(res), **extra_metrics(res), **truth_metrics(log, name, res)}
        chans = [c for c in log.channels.values() if c.robot == name]
        row["seq_gaps"] = sum(c.seq_loss() for c in chans)
        drops = logger_drops(log)
        row["logger_dropped"] = (
            sum(n for k, n in drops.items() if _key_robot(log, k) == name)
            if drops is not None
            else math.nan
        )
        row["rejected"] = sum(c.rejected for c in chans)
        row["messages"] = sum(len(c) for c in chans)
        rows.append(row)
        results.append(res)
    return rows, results


def truth_metrics(log: RunLog, robot: str, res: Any) -> dict[str, float]:
    """Odometry against ground truth, tick by tick (seq), for a robot with a ``truth``
    channel; {} for one without."""
    tr = log.robots[robot].truth
    pose = log.robots[robot].pose
    if tr is None or not tr.msgs or pose is None:
        return {}
    at = {int(q): i for i, q in enumerate(tr.col("seq", int, -1))}
    ps = pose.col("seq", int, -1)
    both = [(i, at[int(q)]) for i, q in enumerate(ps) if int(q) in at]
    if not both:
        return {}
    pi, ti = (np.array(x) for x in zip(*both, strict=True))
    px, py, pth = (pose.col(k)[pi] for k in ("x", "y", "theta"))
    tx, ty, tth = (tr.col(k)[ti] for k in ("x", "y", "theta"))
    err = np.hypot(px - tx, py - ty)
    dth = np.abs(np.angle(np.exp(1j * (pth - tth))))
    # the true point h against the reference of the same tick (res: the log on its ticks)
    a = log.a(robot)
    T = log.T()
    tick = {round(float(t) / T): k for k, t in enumerate(res.t)}
    stamps = pose.col("stamp")
    pairs = [(tick.get(round(float(stamps[i]) / T)), j) for i, j in both]
    pairs = [(k, j) for k, j in pairs if k is not None and math.isfinite(res.ref["x"][k])]
    iae_truth = math.nan
    if len(pairs) > 1:
        k_, j_ = (np.array(x) for x in zip(*pairs, strict=True))
        th = tr.col("theta")[j_]
        hx, hy = tr.col("x")[j_] + a * np.cos(th), tr.col("y")[j_] + a * np.sin(th)
        e = np.hypot(res.ref["x"][k_] - hx, res.ref["y"][k_] - hy)
        iae_truth = trapezoid(e, res.t[k_])
    return {
        "odom_err_rms": float(np.sqrt(np.mean(err**2))),
        "odom_err_max": float(np.max(err)),
        "odom_err_final": float(err[-1]),
        "odom_dtheta_max": float(np.max(dth)),
        "iae_truth": iae_truth,
    }


def logger_drops(log: RunLog) -> dict[str, int] | None:
    """The samples the logger received and did not write, per key (its ``dropped_per_key``:
    queue full, writer failed); None when the log holds no such record (not written by the
    logger, or cut short before its first record)."""
    per_key = log.logger.get("dropped_per_key")
    if not isinstance(per_key, dict):
        return None
    return {str(k): int(v) for k, v in per_key.items() if isinstance(v, int | float)}


def _key_robot(log: RunLog, key: str) -> str | None:
    c = log.channels.get(key)
    if c is not None:
        return c.robot
    try:
        return parse_key(key, log.run.get("prefix") or DEFAULT_PREFIX).robot
    except WireError:
        return None


def _robot_order(log: RunLog) -> list[str]:
    """Robots in scenario order, then any others in the log (with poses) by name."""
    have = [r for r, rl in log.robots.items() if rl.pose is not None and rl.pose.msgs]
    order = [r.get("name") for r in (log.scenario or {}).get("robots", []) if isinstance(r, dict)]
    return [r for r in order if r in have] + sorted(r for r in have if r not in order)


#: the one name of a report's folder: a run's (``<run folder>/report/``, what ``zentrack
#: analyze`` writes by default and the demo writes per run) and a demo's (``<demo>/report/``)
REPORT_DIR = "report"
#: the file in a report folder that says which log(s) it is the report of (and how it was
#: made): a second log's report is refused there instead of mixing with the first's
REPORT_RECORD = "report.json"


class OutputTaken(Exception):
    """A report folder that holds the report of other logs (the message names them)."""


def default_out(paths: Sequence[str | Path]) -> Path:
    """Where the report of a log goes when no ``--out`` is given: ``report/`` in its run
    folder — the folder given, or the folder of a ``run*.mcap`` (launch's, the demo's) —
    and ``<stem>.report/`` beside any other file, so that two logs of one folder never share
    a report folder."""
    first = Path(paths[0])
    if first.is_dir():
        return first / REPORT_DIR
    if first.name.startswith("run.") or first.name == "run.mcap":
        return first.parent / REPORT_DIR
    return first.parent / f"{first.stem}.{REPORT_DIR}"


def command_out(command: str, name: str | None = None) -> Path:
    """Where a command that reads several logs (or runs many) writes when no ``--out`` is
    given: ``runs/<command>[-<name>]-<YYYYmmdd-HHMMSS>/`` (``compare``, ``sweep``, ``tune``,
    ``identify``, ``replay``); a folder already there (two in one second) gets ``-2``, ``-3`` …
    rather than being written over."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / "-".join(p for p in (command, name, stamp) if p)
    out, n = base, 1
    while out.exists():
        n += 1
        out = base.with_name(f"{base.name}-{n}")
    return out


def _logs_of(log: RunLog) -> list[str]:
    return [str(Path(p).resolve()) for p in (log.paths or [log.path])]


def check_out(out: Path, logs: Sequence[str]) -> None:
    """Refuse (:class:`OutputTaken`) a report folder holding the report of other logs."""
    rec = out / REPORT_RECORD
    if not rec.is_file():
        return
    try:
        had = json.loads(rec.read_text()).get("logs")
    except (OSError, ValueError, AttributeError):
        had = None
    if isinstance(had, list) and sorted(map(str, had)) != sorted(logs):
        raise OutputTaken(
            f"{out} holds the report of {', '.join(map(str, had)) or 'another log'}; "
            "give another --out (or remove it)"
        )


def analyze_run(
    mcap_path: str | Path | Sequence[str | Path],
    out_dir: str | Path | None,
    command: Sequence[str] | None = None,
) -> list[dict[str, Any]]:
    """Metrics of every robot of a log (a file, a run folder or the files of one run:
    :func:`~zentrack.analysis.log.read_log`); with ``out_dir``, also the report there
    (:func:`analyze_log`).  Returns the rows (``zentrack analyze --json``)."""
    return analyze_log(read_log(mcap_path), out_dir, command)


def analyze_log(
    log: RunLog, out_dir: str | Path | None, command: Sequence[str] | None = None
) -> list[dict[str, Any]]:
    """:func:`analyze_run` of a log already read.  With ``out_dir``: the figures (PNG and
    SVG), ``metrics.json``, ``report.md`` and the same page as ``report.html`` (figures
    embedded) and ``report.json`` (the logs, ``command``: how the report was asked for);
    :class:`OutputTaken` before anything is written when ``out_dir`` holds another log's."""
    rows, results = run_rows(log)
    if out_dir is not None:
        # imported here, not at the top: matplotlib only when this runs
        from zentrack.analysis.figures import write_figures

        out = Path(out_dir)
        logs = _logs_of(log)
        check_out(out, logs)
        out.mkdir(parents=True, exist_ok=True)
        figs = (
            write_figures(
                results, out, controllers=scenario_controllers(log.scenario), events=run_events(log)
            )
            if results
            else []
        )
        (out / "metrics.json").write_text(json.dumps(jsonable(rows), indent=2) + "\n")
        prov = provenance(log, command)
        blocks = run_blocks(log, rows, figs, out, prov)
        write_page(out, f"Run report: {log.name}", blocks)
        record = {"kind": "run", "logs": logs, "report_command": prov["report"]}
        (out / REPORT_RECORD).write_text(json.dumps(jsonable(record), indent=2) + "\n")
    return rows


def provenance(log: RunLog, command: Sequence[str] | None) -> dict[str, str]:
    """Where a run came from: the command that ran it (the launcher's argv in the log's
    metadata), the zentrack that ran it and the one that made the report, the seed, the
    start time and host; and the command that made the report."""
    import shlex


    meta: dict[str, Any] = {}
    raw = log.run.get("scenario")
    if isinstance(raw, str):
        try:
            got = json.loads(raw)
            meta = got if isinstance(got, dict) else {}
        except ValueError:
            meta = {}
    argv = meta.get("argv")
    sc = log.scenario or {}
    run_cmd = (
        "zentrack launch " + shlex.join(map(str, argv))
        if isinstance(argv, list)
        else "– (not in the log's metadata: not a launched run)"
    )
    run = log.run
    return {
        "run": run_cmd,
        "report": shlex.join(map(str, command)) if command else "– (a library call)",
        "seed": str(sc.get("seed", "–")),
        "ran with": (
            f"zentrack {run.get('zentrack_version', '–')}, zenoh {run.get('zenoh_version', '–')}, "
            f"python {run.get('python_version', '–')}"
        ),
        "report by": f"zentrack {__version__}",
        "started": str(run.get("start_time", "–")),
        "host": str(run.get("host", "–")),
    }

def jsonable(x: Any) -> Any:
    """``x`` for ``json.dumps``: every non-finite float (in any dict, list or tuple) as
    ``None`` (JSON has no NaN), numpy scalars as Python numbers, keys as strings; the one such
    rule for every JSON zentrack writes."""
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    return x


def run_events(log: RunLog) -> dict[str, list[tuple[float, str, str]]]:
    """Per robot, its events (t, kind, detail) in time order: the log's Event messages and
    the scenario's scheduled plant changes (``plant_change`` at their start)."""
    out: dict[str, list[tuple[float, str, str]]] = {}
    for name, r in log.robots.items():
        if r.event is not None:
            out[name] = [(float(m.stamp), str(m.kind), str(m.detail)) for m in r.event.msgs]  # type: ignore[attr-defined]
    for r in (log.scenario or {}).get("robots", []) or []:
        if not isinstance(r, dict) or not isinstance(r.get("name"), str):
            continue
        for ev in ((r.get("plant") or {}).get("events") or []) if isinstance(r.get("plant"), dict) else []:
            if not isinstance(ev, dict):
                continue
            at = ev.get("at", ev.get("t0"))
            what = ev.get("set") or ev.get("ramp") or {}
            if isinstance(at, int | float):
                how = "set" if "set" in ev and ev.get("set") else f"ramp to t = {ev.get('t1')}"
                out.setdefault(r["name"], []).append(
                    (float(at), "plant_change", f"plant {how}: {_fields(what)}")
                )
    return {k: sorted(v, key=lambda e: e[0]) for k, v in out.items()}


def _fields(d: Any) -> str:
    if not isinstance(d, dict):
        return str(d)
    return ", ".join(f"{k} = {v}" for k, v in d.items() if v is not None)


FIG_CAPTIONS = {
    "paths": "Paths of the point h against the reference (cf. the paper's Figs. 2, 6, 10)",
    "errors": "Position errors x̃ = xd − x and ỹ = yd − y (cf. Figs. 3, 7, 11)",
    "velocities": "Applied linear and angular velocities (cf. Figs. 4, 8, 12)",
    "gains": "Gains of the selected controller, by its law's names: kx, ky of eq. (6); "
    "FL's k1 = k3 and k2 of eqs. (12)–(13) (cf. Figs. 5, 9, 13)",
    "accel": "Change per tick of the applied command against the acceleration limits",
    "events": "Tracking error ρ and the run's events (switches, fallbacks, deadman stops, faults) on one time axis",
}

# ---------------------------------------------------------------------------------------------
# a page: blocks rendered as Markdown and as self-contained HTML
# ---------------------------------------------------------------------------------------------

#: a page's content, rendered alike by :func:`markdown_page` and :func:`html_page`:
#: ("h1"|"h2"|"p", text), ("ul", [text]), ("table", (head, rows, left-aligned columns)),
#: ("figure", (png, caption)), ("figrow", (titles, [(png | None, caption)])); text may hold
#: Markdown's ``code``, **strong** and *emphasis*
Block = tuple[str, Any]


def table_block(rows: list[dict[str, Any]], columns: list[str], text: set[str] | None = None) -> Block:
    """A table of rows, numbers with 4 significant digits, an empty value as
    :data:`~zentrack.analysis.table.EMPTY`."""
    cells = [[cell(r.get(c)) for c in columns] for r in rows]
    return ("table", (columns, cells, set(ID_COLUMNS) | (text or set())))


def _md_table(rows: list[dict[str, Any]], columns: list[str]) -> str:
    _, (head, cells, left) = table_block(rows, columns)
    return markdown(head, cells, left_in(head, left))


def _rel(p: Path, out: Path) -> str:
    """``p`` as a link from a page in ``out``."""
    import os

    return Path(os.path.relpath(p, out)).as_posix()


def markdown_page(blocks: Sequence[Block], out: Path) -> str:
    lines: list[str] = []
    for kind, v in blocks:
        if kind == "h1":
            lines += [f"# {v}", ""]
        elif kind == "h2":
            lines += [f"## {v}", ""]
        elif kind == "p":
            lines += [v, ""]
        elif kind == "ul":
            lines += [f"- {x}" for x in v] + [""]
        elif kind == "table":
            head, cells, left = v
            md = [[c.replace("|", "\\|") for c in row] for row in cells]
            lines += [markdown(head, md, left_in(head, left)), ""]
        elif kind == "figure":
            png, cap = v
            svg = png.with_suffix(".svg")
            vec = f" ([SVG]({_rel(svg, out)}))" if svg.exists() else ""
            lines += [f"![{png.stem}]({_rel(png, out)})", "", f"*{png.stem}: {cap}.*{vec}", ""]
        elif kind == "figrow":
            titles, figs = v
            lines.append("| " + " | ".join(titles) + " |")
            lines.append("|" + "---|" * len(titles))
            lines.append(
                "| "
                + " | ".join(f"![{p.stem}]({_rel(p, out)})" if p else "–" for p, _ in figs)
                + " |"
            )
            lines += ["", f"*{figs[0][1]}.*" if figs else "", ""]
    return "\n".join(lines).rstrip() + "\n"


def _inline(text: str) -> str:
    """Markdown's inline ``code``, **strong**, *emphasis* as HTML (the rest escaped)."""
    import html
    import re

    parts = re.split(r"(`[^`]*`)", text)
    out = []
    for part in parts:
        if part.startswith("`") and part.endswith("`") and len(part) >= 2:
            out.append(f"<code>{html.escape(part[1:-1])}</code>")
            continue
        s = html.escape(part, quote=False)
        s = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", s)
        s = re.sub(r"(?<![\w*])\*(?!\s)(.+?)(?<!\s)\*(?![\w*])", r"<em>\1</em>", s)
        out.append(s)
    return "".join(out)


def data_uri(png: Path) -> str:
    """A figure as a data URI: its SVG beside it when there is one (vector, smaller), else
    the PNG."""
    import base64

    svg = png.with_suffix(".svg")
    if svg.exists():
        return "data:image/svg+xml;base64," + base64.b64encode(svg.read_bytes()).decode()
    return "data:image/png;base64," + base64.b64encode(png.read_bytes()).decode()


HTML_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 76rem; margin: 2rem auto; padding: 0 1rem;
       line-height: 1.45; color: #222; }
table { border-collapse: collapse; margin: 0.5rem 0 1rem; font-size: 0.9rem; }
th, td { border: 1px solid #ccc; padding: 0.2rem 0.5rem; }
th { background: #f3f3f3; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 1rem 0; }
figure img { max-width: 100%; height: auto; }
figcaption { font-size: 0.9rem; color: #444; }
.row { display: grid; grid-template-columns: repeat(auto-fit, minmax(20rem, 1fr)); gap: 0.75rem; }
.row figure { margin: 0; }
code { background: #f3f3f3; padding: 0 0.2rem; }
"""


def html_page(title: str, blocks: Sequence[Block]) -> str:
    """The page as one HTML file: figures embedded as data URIs, the style inline, nothing
    fetched (no script, font or image from elsewhere)."""
    import html

    body: list[str] = []
    for kind, v in blocks:
        if kind in ("h1", "h2"):
            body.append(f"<{kind}>{_inline(v)}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{_inline(v)}</p>")
        elif kind == "ul":
            body.append("<ul>" + "".join(f"<li>{_inline(x)}</li>" for x in v) + "</ul>")
        elif kind == "table":
            head, cells, left = v
            th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
            trs = []
            for row in cells:
                tds = "".join(
                    f"<td>{_inline(c)}</td>" if h in left else f'<td class="num">{_inline(c)}</td>'
                    for h, c in zip(head, row, strict=True)
                )
                trs.append(f"<tr>{tds}</tr>")
            body.append(f"<table><thead><tr>{th}</tr></thead><tbody>{''.join(trs)}</tbody></table>")
        elif kind == "figure":
            png, cap = v
            body.append(
                f'<figure><img src="{data_uri(png)}" alt="{html.escape(png.stem)}">'
                f"<figcaption>{_inline(f'{png.stem}: {cap}.')}</figcaption></figure>"
            )
        elif kind == "figrow":
            titles, figs = v
            cells_ = []
            for t, (p, _cap) in zip(titles, figs, strict=True):
                img = (
                    f'<img src="{data_uri(p)}" alt="{html.escape(p.stem)}">' if p else "<p>–</p>"
                )
                cells_.append(f"<figure>{img}<figcaption>{_inline(t)}</figcaption></figure>")
            cap = f"<p><em>{_inline(figs[0][1])}.</em></p>" if figs else ""
            body.append(f'<div class="row">{"".join(cells_)}</div>{cap}')
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{html.escape(title)}</title>\n<style>{HTML_STYLE}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )


def write_page(out: Path, title: str, blocks: Sequence[Block], stem: str = "report") -> list[Path]:
    """``<stem>.md`` and ``<stem>.html`` of the same blocks in ``out``."""
    md, page = out / f"{stem}.md", out / f"{stem}.html"
    md.write_text(markdown_page(blocks, out))
    page.write_text(html_page(title, blocks))
    return [md, page]


# ---------------------------------------------------------------------------------------------
# a run's page
# ---------------------------------------------------------------------------------------------


def robot_rows(log: RunLog) -> list[dict[str, Any]]:
    """Per robot of the scenario: trajectory, start, controllers (with their legend text),
    selected at start, plant model."""
    out = []
    for r in (log.scenario or {}).get("robots", []) or []:
        if not isinstance(r, dict):
            continue
        tr = r.get("trajectory") or {}
        traj = str(tr.get("shape", "–"))
        if isinstance(tr.get("period"), int | float):
            traj += f", period {tr['period']:g} s"
        st = r.get("start") or {}
        if st.get("x") is not None:
            start = f"base at ({st.get('x')}, {st.get('y')}) m, θ = {st.get('theta', 0)}"
        else:
            start = f"h(0) = hd(0) + ({st.get('offset_x', '–')}, {st.get('offset_y', '–')}) m, θ0 = {st.get('theta', 0)}"
        ctls = []
        for c in r.get("controllers") or []:
            if isinstance(c, dict) and isinstance(c.get("law"), str):
                params = c.get("params") if isinstance(c.get("params"), dict) else {}
                try:
                    lab = controller_label(c["law"], params)
                except (TypeError, ValueError):
                    lab = c["law"]
                ctls.append(f"`{c.get('name')}`: {lab}")
        plant = r.get("plant") or {}
        out.append(
            {
                "robot": r.get("name", "–"),
                "trajectory": traj,
                "start": start,
                "controllers (law, parameters)": "; ".join(ctls) or "–",
                "selected": r.get("selected") or (r.get("controllers") or [{}])[0].get("name", "–"),
                "plant": str(plant.get("model", "–")) if isinstance(plant, dict) else "–",
            }
        )
    return out


def _scenario_blocks(log: RunLog) -> list[Block]:
    """The title, the description, the scenario's facts and the robots."""
    sc = log.scenario or {}
    blocks: list[Block] = [("h1", f"Run report: {log.name}")]
    if sc.get("description"):
        blocks.append(("p", str(sc["description"])))
    files = str(log.path) if len(log.paths) < 2 else f"{log.path} and {len(log.paths) - 1} more"
    facts = [
        ("log", files),
        ("timing", sc.get("timing", "–")),
        ("T", f"{log.T():g} s"),
        ("duration", f"{sc['duration']:g} s" if "duration" in sc else "–"),
        ("seed", sc.get("seed", "–")),
    ]
    blocks += [("h2", "Scenario"), ("ul", [f"**{k}**: {v}" for k, v in facts])]
    robots = robot_rows(log)
    if robots:
        cols = list(robots[0])
        blocks.append(("table", (cols, [[str(r[c]) for c in cols] for r in robots], set(cols))))
    return blocks


def _figure_blocks(log: RunLog, figs: list[Path]) -> list[Block]:
    """The figures, then the events: their figure (or a line saying there were none) and list."""
    blocks: list[Block] = []
    by_kind = [(p, p.stem.split("_", 1)[1] if "_" in p.stem else p.stem) for p in figs]
    if figs:
        blocks.append(("h2", "Figures"))
        for p, kind in by_kind:
            if kind != "events":
                blocks.append(("figure", (p, FIG_CAPTIONS.get(kind, kind))))
    blocks.append(("h2", "Events"))
    drawn = [p for p, kind in by_kind if kind == "events"]
    blocks += [("figure", (p, FIG_CAPTIONS["events"])) for p in drawn]
    if not drawn:
        blocks.append(("p", "No switches, fallbacks, deadman stops or faults."))
    ev_lines = _events(log)
    if ev_lines:
        blocks.append(("ul", ev_lines))
    return blocks


def _message_blocks(log: RunLog) -> list[Block]:
    """Every channel's message counts, the logger's record and the notes from reading the log."""
    blocks: list[Block] = [("h2", "Messages")]
    drops = logger_drops(log)
    msg_rows = []
    for key in sorted({*log.channels, *(drops or {})}):
        c = log.channels.get(key)
        dropped: Any = math.nan if drops is None else drops.get(key, 0)
        if c is None:  # every sample of the key dropped by the logger
            msg_rows.append({"channel": f"`{key}`", "messages": 0, "seq gaps": 0, "logger dropped": dropped, "rejected": 0})
        else:
            msg_rows.append(
                {"channel": f"`{key}`", "messages": len(c), "seq gaps": c.seq_loss(), "logger dropped": dropped, "rejected": c.rejected}
            )
    blocks.append(table_block(msg_rows, ["channel", "messages", "seq gaps", "logger dropped", "rejected"], {"channel"}))
    lg = log.logger
    if lg:
        blocks.append(
            (
                "p",
                f"Logger: {lg.get('messages', '–')} messages recorded, "
                f"{lg.get('dropped', '–')} dropped (queue), malformed {lg.get('malformed', {})}, "
                f"unparsed keys {lg.get('unparsed', {})}.",
            )
        )
    if log.notes:
        blocks += [("p", "Reading the log:"), ("ul", list(log.notes))]
    return blocks


def run_blocks(
    log: RunLog,
    rows: list[dict[str, Any]],
    figs: list[Path],
    out: Path,
    prov: dict[str, str] | None = None,
) -> list[Block]:
    """A run's page: the scenario, the metrics, the figures, the events, the messages and
    where it came from."""
    blocks = _scenario_blocks(log)
    blocks += [
        ("h2", "Tracking metrics"),
        (
            "p",
            "ρ = ‖hd − h‖ at every tick; IAE = ∫ρ dt, ISE = ∫ρ² dt, ITAE = ∫tρ dt (trapezoid), RMS,"
            " max and final ρ [m]; tv_v/tv_w = Σ|Δ| of the applied command; sat_v/sat_w = ticks"
            " where a limit changed the command; kx/ky = final gains of the selected controller"
            " (FL: k1, k2).  An empty value is –.",
        ),
        table_block(rows, MAIN_COLUMNS),
    ]
    blocks += _figure_blocks(log, figs)
    blocks += [
        ("h2", "More metrics"),
        ("p", "Per axis (|x̃|, |ỹ|):"),
        table_block(rows, AXIS_COLUMNS),
        (
            "p",
            "settle_5cm: time after which ρ stays below 5 cm (– if never); effort_v/effort_w ="
            " ∫v² dt, ∫ω² dt; saturated: ticks with any limit active; sat_dv/sat_dw: ticks where"
            " the acceleration limit changed v/ω (0 without acceleration limits); deadman/timeouts:"
            " ticks stopping (zero twist, or a ramp to it) for that reason; late: ticks whose selected controller's answer was missing"
            " or arrived after the robot decided; switches: controller changes; seq_gaps: messages"
            " missing by seq on the robot's channels (lost on the way, never published, or dropped"
            " by the logger); logger_dropped: samples the logger received and did not write (– when"
            " the log has no logger record); rejected: samples that failed strict decoding.",
        ),
        table_block(rows, EXTRA_COLUMNS),
    ]
    truth = [r for r in rows if "odom_err_rms" in r]
    if truth:
        blocks += [
            ("p", "Odometry (the published pose) against ground truth (the truth key):"),
            table_block(truth, TRUTH_COLUMNS),
        ]
    blocks += _message_blocks(log)
    facts_ = prov if prov is not None else provenance(log, None)
    blocks += [
        ("h2", "Provenance"),
        ("ul", [f"**{k}**: `{v}`" if k in ("run", "report") else f"**{k}**: {v}" for k, v in facts_.items()]),
    ]
    return blocks


def render_report(log: RunLog, rows: list[dict[str, Any]], figs: list[Path], out: Path) -> str:
    """A run's page as Markdown (:func:`run_blocks`)."""
    return markdown_page(run_blocks(log, rows, figs, out), out)


def _events(log: RunLog) -> list[str]:
    """Event counts per robot and kind, and every switch/refusal/deadman/fallback/fault in
    time order (at most 20 per robot)."""
    out: list[str] = []
    for name, evs in sorted(run_events(log).items()):
        counts: dict[str, int] = {}
        for _, kind, _ in evs:
            counts[kind] = counts.get(kind, 0) + 1
        line = f"**{name}**: " + ", ".join(f"{k} × {n}" for k, n in sorted(counts.items()))
        shown = [e for e in evs if e[1] in EVENT_CATEGORIES]
        lines = [f"t = {t:.2f} s, {kind} ({EVENT_CATEGORIES[kind]}): {detail}" for t, kind, detail in shown[:20]]
        if len(shown) > 20:
            lines.append(f"… and {len(shown) - 20} more")
        out += [line, *(f"{name} — {x}" for x in lines)]
    return out

def print_table(rows: list[dict[str, Any]], controllers: Controllers | None = None) -> str:
    """``zentrack analyze``'s table; the gain columns headed by the names of the rows' laws
    (``controllers``: ``style.scenario_controllers`` of the log's scenario)."""
    return format_table(rows, MAIN_COLUMNS, gain_heads(row_laws(rows, controllers or {})))


# ---------------------------------------------------------------------------------------------
# the paper's comparison (``zentrack demo``): the three paths on one page
# ---------------------------------------------------------------------------------------------

#: the demo table's columns (after the path and the controller)
DEMO_COLUMNS = list(SHORT_METRIC_NAMES)
#: the figures the demo page sets side by side, one row per kind, one column per path
DEMO_FIGURES = ("paths", "errors", "velocities", "gains", "events")
#: final ρ below this: the robot ends on the reference
ON_PATH = 0.05


def demo_text(runs: Sequence[Mapping[str, Any]]) -> str:
    """The demo's terminal table: every run's metrics rows (``robot``, ``controller``,
    ``trajectory`` and :data:`DEMO_COLUMNS` but ``max``), the gain columns headed by the
    names of the rows' laws; "" when no run was analysed."""
    rows = [r for run in runs for r in run["rows"]]
    if not rows:
        return ""
    laws = [law for run in runs for law in row_laws(run["rows"], run.get("controllers") or {})]
    cols = [*ID_COLUMNS, *(c for c in DEMO_COLUMNS if c != "max")]
    return format_table(rows, [c for c in cols if c in rows[0]], gain_heads(laws))


def start_errors(scenario: Mapping[str, Any] | None) -> dict[str, float]:
    """ρ(0) per robot of a scenario whose start is relative (h(0) = hd(0) + offset)."""
    out = {}
    for r in (scenario or {}).get("robots", []) or []:
        st = r.get("start") if isinstance(r, dict) else None
        if isinstance(st, dict) and st.get("x") is None:
            ox, oy = st.get("offset_x"), st.get("offset_y")
            if isinstance(ox, int | float) and isinstance(oy, int | float):
                out[str(r.get("name"))] = math.hypot(ox, oy)
    return out


def _law_rows(run: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """A demo run's rows by the law of the controller each robot ran first."""
    out: dict[str, dict[str, Any]] = {}
    for r in run["rows"]:
        first = str(r.get("controller", "")).split(">")[0]
        out.setdefault(law_of(first, run["controllers"].get(r["robot"])), r)
    return out


def _vs(a: dict[str, Any] | None, b: dict[str, Any] | None, what: str) -> str:
    """'**yes** (IAE 7.79 vs 20.8 fixed, −63 %)' when ``a``'s IAE is below ``b``'s."""
    if a is None or b is None:
        return "– (not in this run)"
    ia, ib = float(a.get("iae", math.nan)), float(b.get("iae", math.nan))
    if not (math.isfinite(ia) and math.isfinite(ib)) or ib == 0:
        return "–"
    rel = 100.0 * (ia / ib - 1.0)
    word = "yes" if ia < ib else "no"
    return f"**{word}** (IAE {ia:.3g} vs {ib:.3g} {what}, {'−' if rel < 0 else '+'}{abs(rel):.0f} %)"


def demo_blocks(
    runs: Sequence[Mapping[str, Any]], command: Sequence[str] | None, notes: Sequence[str] = ()
) -> list[Block]:
    """The demo's page: the paper's comparison on its three paths — what ran, one table,
    the verdicts on the paper's claims, the figures side by side, where each run came from.

    ``runs``: per path, ``name`` (scenario), ``shape``, ``rows`` (its metrics rows),
    ``controllers`` (style.scenario_controllers of its scenario), ``figs`` (its report's
    PNGs), ``report`` (its report folder or None), ``duration`` and ``period`` (s),
    ``seconds`` (wall time), ``rc`` (the launch's exit status), ``command`` (how it ran),
    ``rho0`` (:func:`start_errors`)."""
    blocks: list[Block] = [
        ("h1", "The paper's comparison: fixed gains, the MIT rule as printed, feedback linearisation"),
        (
            "p",
            "Osmankovic & Velagic (2013) compare three trajectory-tracking controllers of a "
            "differential-drive robot on three paths.  Here each ran as separate processes over "
            "Zenoh in lockstep, recorded to MCAP, and was analysed from its log.",
        ),
    ]
    blocks += _what_ran(runs, notes)
    blocks += _demo_table(runs)
    blocks += _demo_verdicts(runs)
    blocks += _demo_figures(runs)
    blocks += _demo_provenance(runs, command)
    return blocks


def _what_ran(runs: Sequence[Mapping[str, Any]], notes: Sequence[str]) -> list[Block]:
    """What ran: per path, its span, exit and wall time; then ``notes``."""
    facts = []
    for run in runs:
        d, per = run.get("duration"), run.get("period")
        span = f"{d:g} s" if isinstance(d, int | float) else "–"
        if isinstance(d, int | float) and isinstance(per, int | float):
            span += " (one whole period)" if d >= per - 1e-9 else f" of its {per:g} s period"
        state = "ok" if run.get("rc") == 0 else f"FAILED (exit {run.get('rc')})"
        facts.append(f"**{run['name']}** ({run.get('shape', '–')}): {span}; {state}, {run.get('seconds', math.nan):.1f} s wall")
    return [("h2", "What ran"), ("ul", facts + list(notes))]


def _demo_table(runs: Sequence[Mapping[str, Any]]) -> list[Block]:
    """The comparison: one table, a row per path and controller."""
    head = ["path", "controller", *DEMO_COLUMNS]
    cells = []
    for run in runs:
        for r in run["rows"]:
            sel = str(r.get("controller", "")).split(">")
            lab = run_label(sel, run["controllers"].get(r["robot"]))
            cells.append([str(run.get("shape", run["name"])), lab, *(cell(r.get(c)) for c in DEMO_COLUMNS)])
    return [
        ("h2", "The comparison"),
        (
            "p",
            "ρ = ‖hd − h‖ [m]; IAE = ∫ρ dt; rms, max, final ρ; tv = Σ|Δ| of the applied v, ω; "
            "sat = ticks a velocity limit changed the command; kx, ky = final gains (FL: k1 = k3, "
            "k2).  An empty value is –.",
        ),
        ("table", (head, cells, {"path", "controller"})),
    ]


def _demo_verdicts(runs: Sequence[Mapping[str, Any]]) -> list[Block]:
    """The verdicts on the paper's claims, one column per path."""
    by = [_law_rows(run) for run in runs]
    vhead = ["claim", *(str(run.get("shape", run["name"])) for run in runs)]
    vrows = [
        ["the MIT rule as printed has a lower IAE than fixed gains (the paper's claim)", *(_vs(b.get("paper"), b.get("fixed"), "fixed") for b in by)],
        ["FL has a lower IAE than the MIT rule as printed", *(_vs(b.get("fl"), b.get("paper"), "printed") for b in by)],
        ["FL has a lower IAE than fixed gains", *(_vs(b.get("fl"), b.get("fixed"), "fixed") for b in by)],
    ]
    stays = _no_divergence(runs, by)
    vrows.append(["ρ never exceeds its start value ρ(0) (no divergence)", *stays])
    lowest = []
    for run in runs:
        ok = [r for r in run["rows"] if math.isfinite(float(r.get("iae", math.nan)))]
        best = min(ok, key=lambda r: float(r["iae"]), default=None)
        lowest.append(
            run_label(str(best.get("controller", "")).split(">"), run["controllers"].get(best["robot"]))
            if best is not None
            else "–"
        )
    vrows.append(["lowest IAE", *lowest])
    return [
        ("h2", "Verdicts"),
        (
            "p",
            "The paper's claim is that the adaptive (MIT-rule) controller tracks better than the "
            "one with fixed gains.  Judged here by IAE, per path, from these runs alone (one run "
            "each, no noise: `zentrack study` tests the claim over many starts and plants).",
        ),
        ("table", (vhead, vrows, set(vhead))),
    ]


def _no_divergence(runs: Sequence[Mapping[str, Any]], by: Sequence[dict[str, Any]]) -> list[str]:
    """Per path, whether each law's ρ stayed at or below its start value ρ(0)."""
    stays = []
    for b, run in zip(by, runs, strict=True):
        run_rho0 = run.get("rho0") or {}
        parts = []
        for law in ("fixed", "paper", "fl"):
            r = b.get(law)
            if r is None:
                continue
            big = float(r.get("max", math.nan))
            first = float(run_rho0.get(r["robot"], math.nan))
            title = {"fixed": "fixed", "paper": "printed", "fl": "FL"}[law]
            if big <= first * (1 + 1e-6):
                parts.append(f"{title}: yes")
            else:
                parts.append(f"{title}: **no** (max {cell(big)} m)")
        stays.append("; ".join(parts) or "–")
    return stays


def _demo_figures(runs: Sequence[Mapping[str, Any]]) -> list[Block]:
    """The figures side by side, one row per kind, one column per path."""
    blocks: list[Block] = [("h2", "Figures (paper's Figs. 2–13)")]
    for kind in DEMO_FIGURES:
        row = []
        for run in runs:
            got = [p for p in run.get("figs", []) if p.stem.endswith(f"_{kind}")]
            row.append((got[0] if got else None, FIG_CAPTIONS[kind]))
        if any(p is not None for p, _ in row):
            blocks.append(("figrow", ([str(run.get("shape", run["name"])) for run in runs], row)))
    return blocks


def _demo_provenance(runs: Sequence[Mapping[str, Any]], command: Sequence[str] | None) -> list[Block]:
    """Where the demo and each of its runs came from."""
    import shlex


    prov = [f"**demo**: `{shlex.join(map(str, command)) if command else '– (a library call)'}`", f"**zentrack**: {__version__}"]
    for run in runs:
        where = f"; its report: `{run['report']}`" if run.get("report") else ""
        prov.append(f"**{run['name']}**: `{run.get('command', '–')}`, seed {run.get('seed', '–')}{where}")
    return [("h2", "Provenance"), ("ul", prov)]


def write_demo_page(
    out: Path, runs: Sequence[Mapping[str, Any]], command: Sequence[str] | None, notes: Sequence[str] = ()
) -> list[Path]:
    """The demo's page (:func:`demo_blocks`) as ``report.md`` and ``report.html`` in ``out``
    (the HTML holds every figure; the Markdown links them in the runs' report folders)."""
    out.mkdir(parents=True, exist_ok=True)
    written = write_page(out, "The paper's comparison (zentrack demo)", demo_blocks(runs, command, notes))
    record = {"kind": "demo", "logs": sorted(str(Path(r["run_dir"]).resolve() / "run.mcap") for r in runs if r.get("run_dir"))}
    (out / REPORT_RECORD).write_text(json.dumps(record, indent=2) + "\n")
    return written
