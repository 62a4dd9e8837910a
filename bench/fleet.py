"""Fleet scale: N robots at 10 Hz in realtime (trajectory + controller + sim each, one logger,
one router), through ``zentrack launch --realtime``: the largest N with zero missed deadlines,
in coarse steps — 1, 5, 10, 20, 30 with a process per component per robot, then 20, 40, 60,
80, 100 with ``robots_per_process = 100`` (one sim, one trajectory and one controller process
for all of them; every key, token and summary still per robot).  Each series stops after the
first N with a miss a machine pause does not explain.

A missed deadline is a tick the sim's Ticker skipped (summary ``missed_ticks``) or a command
answering pose k logged after pose k+1 or never (deadman events, their consequence, are
reported beside).  Each miss in the log is checked against a stall monitor (a process that
sleeps 5 ms in a loop and records every oversleep > 25 ms): on this VM the whole machine
pauses for 20–160 ms several times a minute (both vCPUs at once), which no code inside can
avoid.  Latency = pose → the
answering command, both receive times at the logger.  Logger drops from its summary.

Long function: ``fleet_run`` is one step read top to bottom — start, wait, read the log,
attribute each miss to a machine pause or not, count CPU — and its pieces share the run's
log and stall record.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

from bench._common import StallMonitor, clean_run, dist_stats
from bench._topology import (
    Topology,
    attribute,
    launch,
    launcher_available,
    loop_metrics,
    read_log,
    scenario_toml,
)

NAME = "fleet"
#: series -> (robots_per_process, links, steps of N): a process per component per robot, then
#: every robot in one sim, one trajectory and one controller process (robots_per_process =
#: 100) through the router (a realtime run's default links), then the same with peer links
#: (scenario ``links = "peer"``: the five processes linked directly, no router hop)
SERIES: dict[str, tuple[int, str, tuple[int, ...]]] = {
    "1": (1, "router", (10, 20, 30)),
    "100": (100, "router", (60, 80, 100)),
    "100 peer": (100, "peer", (80, 100, 120, 140)),
}
STEPS = tuple(sorted({n for _, _, steps in SERIES.values() for n in steps}))


def fleet_run(
    n: int,
    duration: float,
    logdir: Path,
    via_launcher: bool,
    per_process: int = 1,
    links: str = "router",
) -> dict[str, Any]:
    d = logdir / f"fleet_{n}_{per_process}_{links}"
    d.mkdir(parents=True, exist_ok=True)
    sc = d / f"fleet_{n}.toml"
    sc.write_text(
        f'links = "{links}"\n'
        + scenario_toml(f"fleet_{n}", n, duration, timing="realtime", robots_per_process=per_process)
    )
    mon = StallMonitor(d)
    if via_launcher:
        lr = launch(sc, "realtime", d / "run", [], timeout=duration + 600)
        rc, out, how = lr.rc, lr.out, "zentrack launch --realtime"
        summaries = lr.summaries()
        children = lr.children
        cmd = " ".join(lr.argv)
        cores = lr.cores_used
    else:
        top = Topology(sc, d, "realtime").start()
        rc = max(top.wait(duration + 600).values())
        out, how, cmd = top.out, "manual launcher topology", top.commands()
        summaries = [s for p in top.all_procs() for s in p.summaries()]
        cores = None
        children = [
            {"label": p.name, "kind": p.kind, "hwm_kb": p.hwm_kb, "cpu_s": p.cpu_s}
            for p in top.all_procs()
        ]
    stalls = mon.stop()
    log = read_log(out)
    m = loop_metrics(log, 0.1)
    sp = m.pop("spans")
    m["spans_s"] = (
        (min(int(x[0]) for x in sp) / 1e9, max(int(x[1]) for x in sp) / 1e9) if sp else None
    )
    events = m.pop("miss_events")
    spans = m.get("spans_s")
    attr = attribute(events, stalls, 0.1, spans)
    steady = cores(*spans) if cores and spans else None
    n_missed_ticks = sum(
        s.get("missed_ticks", 0) or 0 for s in summaries if s.get("component") == "sim"
    )
    total = n_missed_ticks + m["late_cmds"] + m["missing_cmds"]
    attr["unexplained"] = max(attr["unexplained"], total - attr["coincide_with_stall"])
    sims = [s for s in summaries if s.get("component") == "sim"]
    lg = log.logger_stats()
    missed_ticks = sum(s.get("missed_ticks", 0) or 0 for s in sims)
    deadman = sum(s.get("deadman_events", 0) or 0 for s in sims)
    # deadman events are a consequence of late/missing answers: reported, not added
    misses = missed_ticks + m["late_cmds"] + m["missing_cmds"]
    by_kind: dict[str, dict[str, Any]] = {}
    for c in children:
        k = by_kind.setdefault(c["kind"], {"n": 0, "cpu_s": 0.0, "hwm_kb": []})
        k["n"] += 1
        k["cpu_s"] += c["cpu_s"]
        k["hwm_kb"].append(c["hwm_kb"])
    for k in by_kind.values():
        k["cpu_s"] = round(k["cpu_s"], 1)
        k["hwm_kb_max"] = max(k.pop("hwm_kb"))
    return {
        "robots": n,
        "robots_per_process": per_process,
        "links": links,
        "processes": sum(k["n"] for k in by_kind.values()),
        "duration_s": duration,
        "how": how,
        "rc": rc,
        "sims_reported": len(sims),
        "missed_ticks": missed_ticks,
        "late_cmds": m["late_cmds"],
        "missing_cmds": m["missing_cmds"],
        "deadman_events": deadman,
        "misses": misses,
        "skipped_ticks_in_log": m["skipped_ticks"],
        "attribution": attr,
        "miss_events_first50": events[:50],
        "sim_late_p99_ms": dist_stats([s.get("late_p99_ms", 0) or 0 for s in sims], 1, 3),
        "pose_to_cmd_us": m["pose_to_cmd_us"],
        "pose_period_jitter_us": m["pose_period_jitter_us"],
        "logger": {k: lg.get(k) for k in ("received", "dropped", "messages", "queue_high_water")},
        "cpu_by_kind": by_kind,
        "cores_used_while_running": steady,
        # every process of the run, the launcher's too, per robot and tick (10 Hz)
        "cpu_us_per_robot_tick": round(steady * 1e6 * 0.1 / n, 1) if steady else None,
        "command": cmd,
        "log": str(out),
    }


def _largest(runs: list[dict[str, Any]]) -> tuple[int, int]:
    """(largest N with zero misses, largest N with zero misses a machine pause does not
    explain) of one series, in step order."""
    strict = 0
    for r in runs:
        if r["misses"] or r["rc"] != 0:
            break
        strict = r["robots"]
    loose = 0
    for r in runs:
        if r["attribution"]["unexplained"] or r["rc"] != 0 or r["logger"]["dropped"]:
            break
        loose = r["robots"]
    return strict, loose


def run(opts: argparse.Namespace) -> dict[str, Any]:
    logdir = Path(tempfile.mkdtemp(prefix="bench-fleet-"))
    duration = 10.0 if opts.quick else 30.0
    via = launcher_available()
    runs = []
    series: dict[str, dict[str, Any]] = {}
    for label, (per, links, steps) in SERIES.items():
        mine = []
        for n in steps:
            r = clean_run(
                lambda n=n, per=per, links=links: fleet_run(n, duration, logdir, via, per, links),
                f"N={n} per process {per}, {links} links",
            )
            mine.append(r)
            a = r["attribution"]
            print(
                f"  N={n} ({per} per process, {r['processes']} processes): misses "
                f"{r['misses']} ({a['coincide_with_stall']} of {a['events']} logged ones "
                f"coincide with a machine-wide stall), pose→cmd p50 "
                f"{r['pose_to_cmd_us'].get('p50')} µs p99 {r['pose_to_cmd_us'].get('p99')} µs, "
                f"logger drops {r['logger']['dropped']}",
                flush=True,
            )
            # misses that a machine-wide pause explains do not say the fleet is too big; go
            # on until there are misses the pauses do not explain
            if a["unexplained"] or r["rc"] != 0 or r["logger"]["dropped"]:
                break
        strict, loose = _largest(mine)
        series[label] = {
            "robots_per_process": per,
            "links": links,
            "steps": list(steps),
            "largest_n_zero_miss": strict,
            "largest_n_zero_unexplained_miss": loose,
        }
        runs += mine
    return {
        "steps": list(STEPS),
        "series": series,
        "duration_s": duration,
        "runs": runs,
        "largest_n_zero_miss": max(s["largest_n_zero_miss"] for s in series.values()),
        "largest_n_zero_unexplained_miss": max(
            s["largest_n_zero_unexplained_miss"] for s in series.values()
        ),
        "logs": str(logdir),
    }


def table(res: dict[str, Any]) -> tuple[str, list[str], list[list[Any]]]:
    header = [
        "N",
        "per process",
        "misses",
        "skip/late/missing/deadman",
        "at a VM stall",
        "pose→cmd p50 µs",
        "p99 µs",
        "logger drops",
        "CPU s total",
    ]
    rows = []
    for r in res["runs"]:
        cpu = sum(k["cpu_s"] for k in r["cpu_by_kind"].values())
        a = r["attribution"]
        rows.append(
            [
                r["robots"],
                r.get("robots_per_process", 1),
                r["misses"],
                f"{r['missed_ticks']}/{r['late_cmds']}/{r['missing_cmds']}/{r['deadman_events']}",
                f"{a['coincide_with_stall']}/{a['events']}",
                r["pose_to_cmd_us"].get("p50"),
                r["pose_to_cmd_us"].get("p99"),
                r["logger"]["dropped"],
                round(cpu, 1),
            ]
        )
    return (
        f"fleet scale, 10 Hz realtime, {res['duration_s']:g} s per step; largest N with zero"
        f" misses: {res['largest_n_zero_miss']}; with zero misses not explained by a "
        f"machine-wide stall: {res['largest_n_zero_unexplained_miss']}",
        header,
        rows,
    )
