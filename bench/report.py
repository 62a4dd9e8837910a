"""``python -m bench.report``: rewrite the generated part of docs/performance.md (between the
``<!-- bench:begin -->`` and ``<!-- bench:end -->`` markers) from bench/results/*.json, so
that every number in the document is one a benchmark wrote.  No measurement happens here.

Long function: ``summary`` is one table, a row per benchmark in the page's order; each
row's few lines read that benchmark's JSON.
"""

from __future__ import annotations

import json
import sys
from typing import Any

from bench import hop as _hop
from bench import lockstep as _lockstep
from bench import sweep_time as _sweep
from bench._common import REPO, RESULTS
from zentrack.analysis.table import left_of, markdown

DOC = REPO / "docs" / "performance.md"
BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"


def _load(name: str) -> dict[str, Any] | None:
    p = RESULTS / f"{name}.json"
    return json.loads(p.read_text()) if p.is_file() else None


def _table(header: list[str], rows: list[list[Any]]) -> list[str]:
    """A Markdown table through the one renderer (analysis/table.py); None is "—"."""
    cells = [["—" if c is None else str(c) for c in r] for r in rows]
    return markdown(header, cells, left_of(len(header))).split("\n")


def _rows(r: dict[str, Any], known: tuple[str, ...]) -> list[tuple[str, Any]]:
    """The rows of a result the benchmark still measures (older JSON files may hold rows of
    experiments since removed: those are left out)."""
    return [(k, v) for k, v in r["rows"].items() if k in known]


def _itf(r: dict[str, Any]) -> str:
    i = r.get("interference") or {}
    q = " (quick run)" if r.get("quick") else ""
    return (
        f"`{r['command']}`{q}, finished {r['finished_utc']}; other processes on the machine "
        f"used {i.get('foreign_cores_avg')} cores on average meanwhile "
        f"(steal {i.get('steal_pct')} %)."
    )


def summary(res: dict[str, dict[str, Any] | None]) -> list[str]:
    out = [
        "### Summary",
        "",
        "Targets: the speed issues' (issue 11, then issue 27), judged here from each run's stored numbers.",
        "",
    ]
    rows = []
    h = res.get("hop")
    if h:
        z, b = h["rows"]["zentrack"]["latency_us"], h["rows"]["bare"]["latency_us"]
        rows.append(
            [
                "1 hop latency p50 (pose → command)",
                f"{z['p50']} µs",
                f"bare ping-pong {b['p50']} µs",
                f"{h['ratio_zentrack_over_bare']['p50']}×",
                "p50 ≤ 1.5× bare",
                _ok(h["ratio_zentrack_over_bare"]["p50"] <= 1.5),
            ]
        )
    if h and "bare_10hz" in h["rows"]:  # results before the 10 Hz rows lack it
        b10 = h["rows"]["bare_10hz"]["latency_us"]
        z10 = h["rows"]["zentrack_10hz"]["latency_us"]
        rows.append(
            [
                "1b hop at 10 Hz vs back-to-back, p50",
                f"zentrack {z10['p50']} µs, bare {b10['p50']} µs",
                f"back-to-back: zentrack {z['p50']} µs, bare {b['p50']} µs",
                f"{round(z10['p50'] / z['p50'], 2)}× / {round(b10['p50'] / b['p50'], 2)}× "
                f"(wake-up share {h['wake_up_share']['zentrack_10hz']} / "
                f"{h['wake_up_share']['bare_10hz']})",
                "measured and reported",
                "—",
            ]
        )
    lp = res.get("loop")
    if lp:
        t, f = lp["ticker"][0], lp["loop"][0]
        rows.append(
            [
                "2 10 Hz jitter p99, Ticker alone / full loop",
                f"{t['period_jitter_us']['p99']} / {f['pose_period_jitter_us']['p99']} µs",
                f"machine: {lp['machine_stalls']['stalls_gt_5ms_per_min']} pauses > 5 ms "
                f"per min, worst {lp['machine_stalls']['worst_ms']} ms",
                "—",
                "≤ 1 ms",
                _ok(lp["target_met"]["ticker_10hz"] and lp["target_met"]["loop_10hz"]),
            ]
        )
    ls = res.get("lockstep")
    if ls:
        o = ls["rows"]["one_robot"]
        rows.append(
            [
                "3 lockstep speed, one robot",
                f"{o['speed_x']}× real time",
                f"bare bound {ls['bare_bound_speed_x']}×; simulate "
                f"{ls['simulate']['one_robot']['speed_x_scenario']}×",
                f"{round(o['speed_x'] / ls['bare_bound_speed_x'], 2)} of bound",
                "≥ 250× and ≥ 0.7 of bound",
                _ok(o["speed_x"] >= 250 and o["speed_x"] / ls["bare_bound_speed_x"] >= 0.7),
            ]
        )
        pc, bounds = ls["rows"].get("paper_circle"), ls.get("bounds")
        if pc and bounds:
            rows.append(
                [
                    "3b lockstep, paper_circle (3 robots)",
                    f"{pc['speed_x']}× real time",
                    f"simulate {ls['simulate']['paper_circle']['speed_x_scenario']}×",
                    "—",
                    "≥ 100×",
                    _ok(pc["speed_x"] >= 100),
                ]
            )
            rows.append(
                [
                    "3c bare bound, peer link vs router",
                    f"peer {bounds['peer']['speed_x']}×",
                    f"router {bounds['router']['speed_x']}×",
                    f"{round(bounds['peer']['speed_x'] / bounds['router']['speed_x'], 2)}×",
                    "lower bound (faster)",
                    _ok(bounds["peer"]["speed_x"] > bounds["router"]["speed_x"]),
                ]
            )
    lg = res.get("logger")
    if lg:
        rows.append(
            [
                "4 logger, zero-drop rate",
                f"{lg['max_zero_drop_rate']['logger']} msg/s",
                f"bare subscriber {lg['max_zero_drop_rate']['bare']} msg/s",
                f"{lg['ratio_logger_over_bare']}",
                "≥ 0.9",
                _ok(
                    lg["ratio_logger_over_bare"] is not None and lg["ratio_logger_over_bare"] >= 0.9
                ),
            ]
        )
    an = res.get("analysis")
    if an:
        p = an["files"][an["primary"]]
        rows.append(
            [
                "5 analyze, 10 robots × 1 h",
                f"{p.get('analyze_s')} s ({p.get('analyze_no_figures_s')} s without figures)",
                f"raw mcap iteration {p['raw_s']} s",
                f"{p.get('ratio_analyze_over_raw')}× / "
                f"{p.get('ratio_analyze_no_figures_over_raw')}×",
                "≤ 3× raw, metrics alone ≤ 1.5×",
                _ok(_analysis_met(p)),
            ]
        )
    fl = res.get("fleet")
    if fl:
        rows.append(
            [
                "6 fleet, largest N at 10 Hz with zero misses",
                f"{fl['largest_n_zero_miss']} (strict); "
                f"{fl['largest_n_zero_unexplained_miss']} (misses not at a VM pause)"
                + (
                    "; per series (robots per process): "
                    + ", ".join(
                        f"{k}: {v['largest_n_zero_miss']}/{v['largest_n_zero_unexplained_miss']}"
                        for k, v in fl["series"].items()
                    )
                    if fl.get("series")
                    else ""
                ),
                "steps " + ", ".join(map(str, fl["steps"])),
                "—",
                "≥ 100 (misses not at a VM pause)",
                _ok(fl["largest_n_zero_unexplained_miss"] >= 100),
            ]
        )
    mem = res.get("memory")
    if mem:
        run = mem["runs"]["lockstep_paper_circle_250s"]["by_kind"]
        top = max(run.items(), key=lambda kv: kv[1]["max_mb"])
        floor = next(iter(mem["floor_mb"].values()))
        rows.append(
            [
                "7 peak RSS, largest component",
                f"{top[0]} {top[1]['max_mb']} MB",
                f"bare zenoh-python process {floor} MB",
                f"{round(top[1]['max_mb'] / floor, 2)}×",
                "≤ 1.3× bare",
                _ok(top[1]["max_mb"] / floor <= 1.3),
            ]
        )
    sw = res.get("sweep")
    if sw:
        alone = sw["cross_check_0"]
        rows.append(
            [
                "8 paper sweep (540 cells), with its cross-check",
                " / ".join(f"{r['wall_s']} s" for r in sw["runs"]),
                f"--cross-check 0: {alone['wall_s']} s",
                "—",
                _sweep.TARGET,
                _ok(sw["target_met"]),
            ]
        )
    out += _table(["benchmark", "zentrack", "limit (same run)", "ratio", "target", "met"], rows)
    return [*out, ""]


def _analysis_met(p: dict[str, Any]) -> bool | None:
    full, bare = p.get("ratio_analyze_over_raw"), p.get("ratio_analyze_no_figures_over_raw")
    if full is None or bare is None:
        return None
    return full <= 3.0 and bare <= 1.5


def _ok(v: Any) -> str:
    return "—" if v is None else ("yes" if v else "**no**")


def hop(r: dict[str, Any]) -> list[str]:
    out = ["### 1. Hop latency", "", _itf(r), ""]
    rows = []
    for name, x in _rows(r, _hop.ROWS):
        lat = x["latency_us"]
        base = r["rows"][_hop.base_row(name)]["latency_us"]
        rows.append(
            [
                name,
                lat["n"],
                lat["p50"],
                lat["p90"],
                lat["p99"],
                lat["max"],
                round(lat["p50"] / base["p50"], 2),
                x["timeouts"],
                _hop._pct(x.get("ping_cores")),
                _hop._pct(x.get("peer_cores")),
            ]
        )
    head = ["row", "n", "p50 µs", "p90 µs", "p99 µs", "max µs", "p50 × bare", "timeouts"]
    out += _table([*head, "ping % core", "peers % core"], rows)
    w = r.get("wake_up_share")
    if w:  # absent from results before the 10 Hz rows
        out += [
            "",
            f"`*_10hz` rows: one round trip per {r['period_s'] * 1e3:g} ms (the warm-up "
            f"back-to-back), {r['ticks_per_10hz_row']} per row; spin {r['spin_s'] * 1e3:g} ms "
            f"before each deadline, busy-poll {r['poll_s'] * 1e3:g} ms after each put.  "
            f"Wake-up share of the 10 Hz median, (p50 10 Hz − p50 back-to-back) / p50 10 Hz: "
            f"bare {w['bare_10hz']}, zentrack {w['zentrack_10hz']}.  `ping % core`: the "
            f"pinging process (every thread) over the measured part, `peers % core`: pong or "
            f"controller(s) + router over the whole block (the pinger's start-up too); CPU "
            f"from /proc/<pid>/stat.",
        ]
    c = r.get("codec_us") or {}
    if c:
        # v1 = the dataclass codec of tests/legacy_wire.py (absent from older results, and
        # when that file is missing); other keys of older results are ignored
        v1 = any("encode_v1_us" in v for v in c.values())
        cols = [
            ("encode", "encode_us"),
            *([("encode v1", "encode_v1_us")] if v1 else []),
            ("decode", "decode_us"),
            *([("decode v1", "decode_v1_us")] if v1 else []),
            ("msgpack.unpackb alone", "msgpack_unpackb_us"),
        ]
        what = "; `v1` = the dataclass codec of tests/legacy_wire.py" if v1 else ""
        out += ["", f"Codec cost per message, in process (µs{what}):", ""]
        out += _table(
            ["message", "bytes", *(h for h, _ in cols)],
            [[k, v.get("bytes"), *(v.get(key) for _, key in cols)] for k, v in c.items()],
        )
    return [*out, ""]


def loop(r: dict[str, Any]) -> list[str]:
    out = ["### 2. Loop steadiness", "", _itf(r), ""]
    rows = []
    for t in r["ticker"]:
        j, a = t["period_jitter_us"], t["attribution"]
        rows.append(
            [
                "Ticker alone",
                round(1 / t["period_s"], 1),
                t["ticks"],
                j["p50"],
                j["p90"],
                j["p99"],
                j["max"],
                t["missed"],
                a["coincide_with_stall"],
            ]
        )
    for f in r["loop"]:
        j, a = f["pose_period_jitter_us"], f["attribution"]
        rows.append(
            [
                "full loop (launch --realtime)",
                f["rate_hz"],
                f["poses"],
                j.get("p50"),
                j.get("p90"),
                j.get("p99"),
                j.get("max"),
                f["missed_deadlines"],
                a["coincide_with_stall"],
            ]
        )
    out += _table(
        [
            "what",
            "Hz",
            "ticks",
            "jitter p50 µs",
            "p90 µs",
            "p99 µs",
            "max µs",
            "missed",
            "of which at a VM pause",
        ],
        rows,
    )
    st = r["machine_stalls"]
    f0 = r["loop"][0]
    out += [
        "",
        f"Full loop at 10 Hz: pose → command p50 {f0['pose_to_cmd_us'].get('p50')} µs, "
        f"p99 {f0['pose_to_cmd_us'].get('p99')} µs; the sim's own Ticker lateness p99 "
        f"{f0['sim_late_p99_ms']} ms; logger drops {f0['logger_dropped']}; the loop's "
        f"processes used {f0.get('cores_used_while_running')} cores.",
        "",
        f"The machine itself: two processes sleeping 2 ms in a loop, pinned to CPU "
        f"{st['cpus']}, for {st['duration_s']:g} s saw {st['stalls_gt_5ms']} oversleeps "
        f"> 5 ms (worst {st['worst_ms']} ms); {st['cpu0_stalls_coinciding_with_cpu1']} of "
        f"CPU 0's happened on CPU 1 at the same moment — the whole VM pauses.",
        "",
        f"Highest rate with zero misses: Ticker {r['ticker_max_rate_zero_miss_hz']} Hz, full "
        f"loop {r['loop_max_rate_zero_miss_hz']} Hz; counting only misses not at a VM pause: "
        f"Ticker {r['ticker_max_rate_zero_unexplained_miss_hz']} Hz, full loop "
        f"{r['loop_max_rate_zero_unexplained_miss_hz']} Hz.",
    ]
    return [*out, ""]


def lockstep(r: dict[str, Any]) -> list[str]:
    out = ["### 3. Lockstep speed", "", _itf(r), ""]
    rows = []
    for name, x in _rows(r, _lockstep.ROWS):
        sim = r["simulate"]["paper_circle" if name == "paper_circle" else "one_robot"]
        per = ", ".join(f"{p['speed_x']}" for p in x.get("per_robot", []))
        rows.append(
            [
                name,
                x["how"],
                x["robots"],
                x["ticks_per_robot"],
                x["wall_s"],
                x["speed_x"],
                per or "—",
                sim["speed_x_scenario"],
                x["timeouts"],
            ]
        )
    out += _table(
        [
            "run",
            "how",
            "robots",
            "ticks",
            "wall s (first→last pose)",
            "× real time",
            "per robot ×",
            "in-process simulate ×",
            "timeouts",
        ],
        rows,
    )
    bounds = r.get("bounds")
    if bounds:  # measured both ways
        names = {"router": "through the router (two tcp clients)",
                 "peer": "on one peer link (a unix socket, as the run's processes link)"}
        out += ["", "Bare bounds, one zenoh-python round trip per tick (mean → × real time): "
                + "; ".join(f"{names.get(k, k)} {v['round_trip_us']['mean']} µs → "
                            f"{v['speed_x']}×" for k, v in bounds.items())
                + f". The one-robot run is judged on the last ({r['bare_bound_speed_x']}×): with "
                "references ahead a tick is one pose and one command, this round trip."]
    else:
        out += [
            "",
            f"Bare bound: one zenoh-python round trip per tick through the router, mean "
            f"{r['bare_round_trip_us']['mean']} µs → {r['bare_bound_speed_x']}× real time "
            f"(with references ahead a tick is one pose and one command through the router — "
            f"this round trip; the three sequential hops of answering each pose would bound "
            f"it at {r['bare_bound_three_hops_x']}×).",
        ]
    one = dict(_rows(r, ("one_robot",))).get("one_robot") or {}
    if one.get("cpu_us_per_tick_by_kind"):
        parts = sorted(one["cpu_us_per_tick_by_kind"].items(), key=lambda kv: -kv[1])
        out += [
            "",
            f"Where the CPU goes (one_robot, first → last pose, every process): "
            f"{one['cpu_us_per_tick']} µs of CPU per tick ("
            + ", ".join(f"{k} {v}" for k, v in parts)
            + f"), {one['cores_used']} of 2 cores busy.",
        ]
    return [*out, ""]


def logger(r: dict[str, Any]) -> list[str]:
    out = ["### 4. Logger throughput", "", _itf(r), ""]
    rows = [
        [
            s["kind"],
            s["offered_rate"],
            s["pub_rate"],
            s["received"],
            s["dropped"],
            s.get("queue_high_water", "—"),
            "pass" if s["passed"] else "fail",
        ]
        for s in r["steps"]
    ]
    out += _table(
        [
            "receiver",
            "offered msg/s",
            "published msg/s",
            "received",
            "dropped",
            "queue high water",
            "",
        ],
        rows,
    )
    sb, sl = r["saturated"]["bare"], r["saturated"]["logger"]
    w = r["mcaplog_write_in_process"]
    out += [
        "",
        f"Unpaced publisher ({sb['sent']} messages): bare subscriber {sb['rx_rate']} "
        f"msg/s, logger callback {sl['rx_rate']} msg/s with {sl['dropped']} dropped "
        f"(queue {sl.get('queue_high_water')} high water). The logger's writer alone "
        f"(`McapLog.write`, in process): {w['rate']} msg/s ({w['us_per_msg']} µs/msg).",
        "",
        f"Max zero-drop rate over {r['duration_s_per_step']:g} s steps: logger "
        f"{r['max_zero_drop_rate']['logger']} msg/s, bare {r['max_zero_drop_rate']['bare']} "
        f"msg/s → {r['ratio_logger_over_bare']}.",
    ]
    return [*out, ""]


def analysis(r: dict[str, Any]) -> list[str]:
    out = ["### 5. Analysis speed", "", _itf(r), ""]
    src = r["source"]
    out += [
        f"Log: 10 robots × {r['log_duration_s']:g} s; primary = **{r['primary']}** "
        f"({src.get('kind') or src.get('why_not_lockstep')}; lockstep probe "
        f"{src.get('lockstep_probe')}, generation wall {src.get('wall_s')} s). The "
        f"`writer` file is the same scenario written by `McapLog` from the in-process "
        f"simulation.",
        "",
    ]
    rows = []
    for name, f in r["files"].items():
        rows.append(
            [
                name,
                f["messages"],
                f["mb"],
                f["raw_s"],
                f["raw_unpack_s"],
                f["read_log_in_process_s"],
                f["to_result_in_process_s"],
                f.get("analyze_s"),
                f.get("ratio_analyze_over_raw"),
                f.get("analyze_no_figures_s"),
                f.get("ratio_analyze_no_figures_over_raw"),
            ]
        )
    out += _table(
        [
            "log",
            "messages",
            "MB",
            "raw iteration s",
            "raw + msgpack s",
            "read_log s",
            "to_result s",
            "analyze s",
            "× raw",
            "analyze --no-figures s",
            "× raw",
        ],
        rows,
    )
    return [*out, ""]


def fleet(r: dict[str, Any]) -> list[str]:
    out = ["### 6. Fleet scale", "", _itf(r), ""]
    rows = []
    for x in r["runs"]:
        a = x["attribution"]
        rows.append(
            [
                x["robots"],
                x.get("robots_per_process", 1),
                x.get("links", "router"),
                x.get("processes"),
                x["misses"],
                x["missed_ticks"],
                x["late_cmds"],
                x["missing_cmds"],
                x["deadman_events"],
                f"{a['coincide_with_stall']}/{a['events']} (chance {a.get('chance_coincidence')})",
                x["pose_to_cmd_us"].get("p50"),
                x["pose_to_cmd_us"].get("p99"),
                x["logger"]["dropped"],
                x.get("cores_used_while_running"),
                x.get("cpu_us_per_robot_tick", "—"),
            ]
        )
    out += _table(
        [
            "N",
            "robots per process",
            "links",
            "processes",
            "misses",
            "skipped ticks",
            "late cmds",
            "missing cmds",
            "deadman events",
            "misses at a VM pause",
            "pose→cmd p50 µs",
            "p99 µs",
            "logger drops",
            "cores used",
            "CPU µs per robot-tick",
        ],
        rows,
    )
    return [*out, ""]


def memory(r: dict[str, Any]) -> list[str]:
    out = ["### 7. Memory (peak RSS, VmHWM)", "", _itf(r), ""]
    names = list(r["runs"])
    kinds = sorted({k for x in r["runs"].values() for k in x["by_kind"]})
    rows = [[k, *[r["runs"][n]["by_kind"].get(k, {}).get("max_mb") for n in names]] for k in kinds]
    out += _table(["kind, MB", *names], rows)
    out += ["", "Floor: " + "; ".join(f"{k} {v} MB" for k, v in r["floor_mb"].items()) + "."]
    return [*out, ""]


def sweep(r: dict[str, Any]) -> list[str]:
    out = ["### 8. The paper sweep", "", _itf(r), ""]
    _title, header, rows = _sweep.table(r)
    out += _table(header, rows)
    t = r["tables"]
    launches = [
        ", ".join(f"{x['id']} {x['robots']} robots {x['wall_s']} s" for x in run_["launches"])
        for run_ in (run["cross_check"] for run in r["runs"])
    ]
    out += [
        "",
        "Every run's table against the first's: largest metric difference "
        f"{t['largest_difference']}, {t['n_disagree']} cells disagree.  Cross-check launches "
        "per run: " + "; ".join(launches) + ".",
    ]
    return [*out, ""]


def machine(res: dict[str, dict[str, Any] | None]) -> list[str]:
    r = next((x for x in res.values() if x), None)
    if not r:
        return []
    m = r["machine"]
    return [
        "### Machine",
        "",
        f"{m['cores']} cores, {m['cpu_model']}, {m['mem_total_mb']} MB, "
        f"kernel {m['kernel']}; Python {m['python']}, eclipse-zenoh {m['zenoh']}, numpy "
        f"{m['numpy']}, mcap {m['mcap']}, msgpack {m['msgpack']}; zentrack at "
        f"{m['git']['commit'][:10]} ({m['git']['dirty_files']} files changed in the work "
        "tree by other engineers while measuring).",
        "",
    ]


def main() -> int:
    names = ("hop", "loop", "lockstep", "logger", "analysis", "fleet", "memory", "sweep")
    res = {n: _load(n) for n in names}
    lines = [BEGIN, "", *machine(res), *summary(res)]
    for n in names:
        if res[n]:
            lines += globals()[n](res[n])
        else:
            lines += [f"### {n}", "", "Not measured yet (no bench/results/{n}.json).", ""]
    lines.append(END)
    text = DOC.read_text() if DOC.is_file() else f"# Performance\n\n{BEGIN}\n{END}\n"
    if BEGIN not in text:
        text += f"\n{BEGIN}\n{END}\n"
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1] if END in rest else ""
    DOC.write_text(head + "\n".join(lines) + tail)
    print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
