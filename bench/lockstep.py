"""Lockstep speed: simulated seconds per wall second of a lockstep run through processes.

- ``paper_circle``: deploy/paper_circle.toml (3 robots, one controller each) in lockstep;
  ``one_robot``: a one-robot variant (robot ``r0``, law ``fixed``).  Both through
  ``zentrack launch --lockstep`` with its defaults (peer links and CPU placement:
  docs/runtime.md "Links").
  Speed = simulated time of the poses logged / (last − first pose ``log_time``), so process
  start-up is excluded.  The CPU each kind of process used meanwhile (the launcher's too),
  per tick.
- ``one_robot_router``: the same with ``links = "router"`` (every process a client of it);
  ``one_robot_unplaced``: with ``pin_cpus = "off"`` (the kernel places the processes).
- ``simulate``: the in-process run of the same scenario (``zentrack simulate``'s core, timed
  inside the process, best of 3).
- ``one_robot_no_logger`` (attribution): the topology started by bench/_topology.py (router
  links) without the logger.
- ``bounds``: one bare zenoh-python round trip per tick (same payload, same config): through
  the router (two tcp clients) and on one peer link (a unix socket); T / mean RTT.  With
  references ahead (``trajectory --lookahead 1``, the lockstep default) a tick is one pose and
  one command, i.e. this round trip; ``one_robot`` is judged on the peer link's.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

from bench._common import (
    REPO,
    Proc,
    Router,
    clean_run,
    helper_argv,
    run_helper,
    stop_all,
)
from bench._topology import (
    Topology,
    launch,
    launcher_available,
    loop_metrics,
    read_log,
    scenario_toml,
)

NAME = "lockstep"
TARGET = "≥ 250× real time for one robot and ≥ 0.7 of the bare bound"
#: the rows this benchmark measures, in order (older results may hold rows since removed:
#: table() and bench/report.py show only these)
ROWS = ("one_robot", "one_robot_router", "one_robot_unplaced", "paper_circle",
        "one_robot_no_logger")


def lockstep_run(
    name: str,
    scenario: Path,
    overrides: list[str],
    logdir: Path,
    via_launcher: bool,
) -> dict[str, Any]:
    d = logdir / name
    d.mkdir(parents=True, exist_ok=True)
    lr = None
    if via_launcher:
        lr = launch(scenario, "lockstep", d / "run", overrides, timeout=900)
        rc, out = lr.rc, lr.out
        how, cmds, mem = "zentrack launch --lockstep", {"launch": " ".join(lr.argv)}, lr.memory()
        sims = [s for s in lr.summaries() if s.get("component") == "sim"]
    else:
        top = Topology(scenario, d, "lockstep", overrides).start()
        rcs = top.wait(900)
        rc = max(rcs.values())
        out, how, cmds, mem = (
            top.out,
            "manual launcher topology (bench/_topology.py)",
            top.commands(),
            top.memory(),
        )
        sims = [s for p in top.sims for s in p.summaries()]
    log = read_log(out)
    m = loop_metrics(log, 0.1)
    per_robot = []
    for t0, t1, s0, s1 in m["spans"]:
        wall = (int(t1) - int(t0)) / 1e9
        per_robot.append(
            {
                "ticks": int(s1) - int(s0),
                "wall_s": round(wall, 3),
                "speed_x": round((int(s1) - int(s0)) * 0.1 / wall, 1),
            }
        )
    first = min(int(s[0]) for s in m["spans"])
    last = max(int(s[1]) for s in m["spans"])
    ticks = max(r["ticks"] for r in per_robot)
    wall = (last - first) / 1e9
    # the profile of where the CPU goes: each kind of process, during the run only
    cpu: dict[str, Any] = {}
    if lr is not None and lr.watch is not None:
        by_kind = lr.watch.cpu_between(first / 1e9, last / 1e9)
        n = max(1, sum(r["ticks"] for r in per_robot))
        cpu = {
            "cpu_s_by_kind": by_kind,
            "cpu_us_per_tick_by_kind": {k: round(1e6 * v / n, 1) for k, v in by_kind.items()},
            "cpu_us_per_tick": round(1e6 * sum(by_kind.values()) / n, 1),
            "cores_used": round(sum(by_kind.values()) / wall, 3) if wall > 0 else None,
        }
    return {
        **cpu,
        "how": how,
        "rc": rc,
        "robots": len(per_robot),
        "ticks_per_robot": ticks,
        "wall_s": round(wall, 3),
        "speed_x": round(ticks * 0.1 / wall, 1),
        "per_robot": per_robot,
        "pose_to_cmd_us": m["pose_to_cmd_us"],
        "timeouts": sum(s.get("timeouts", 0) for s in sims),
        "logger": {k: log.logger_stats().get(k) for k in ("received", "dropped", "messages")},
        "peak_rss_kb": mem,
        "log": str(out),
        "commands": cmds,
    }


def no_logger_run(scenario: Path, logdir: Path) -> dict[str, Any]:
    d = logdir / "one_robot_no_logger"
    d.mkdir(parents=True, exist_ok=True)
    top = Topology(scenario, d, "lockstep", logger_on=False).start()
    rc = max(top.wait(900).values())
    c = top.logger.result()
    ticks = c["received"] - 1
    return {
        "how": "bench/_topology.py without logger; probe on <prefix>/*/pose",
        "rc": rc,
        "robots": 1,
        "ticks_per_robot": ticks,
        "wall_s": c["span_s"],
        "speed_x": round(ticks * 0.1 / c["span_s"], 1),
        "timeouts": sum(s.get("timeouts", 0) for p in top.sims for s in p.summaries()),
        "peak_rss_kb": top.memory(),
        "commands": top.commands(),
    }


def _variant(logdir: Path, name: str, duration: float, top: str = "") -> Path:
    """The one-robot scenario, with top-level fields ``top`` (e.g. ``links = "router"``)."""
    path = logdir / f"{name}.toml"
    path.write_text(top + scenario_toml(name, 1, duration, timing="lockstep"))
    return path


def _bare_bound(logdir: Path, links: str) -> dict[str, Any]:
    """One bare zenoh-python round trip per tick: through the router (``router``: two
    clients of it, tcp) or on one peer link (``peer``: a unix socket, as a lockstep run's
    processes link)."""
    if links == "router":
        with Router(logdir) as r:
            return _ping_pong(logdir, r.client_flags(), r.client_flags(), links)
    sock = f"unixsock-stream/{tempfile.mkdtemp(prefix='zt-bench-')}/pong.sock"
    return _ping_pong(logdir, ["--listen", sock, "--mode", "peer"],
                      ["--connect", sock, "--mode", "peer"], links)  # fmt: skip


def _ping_pong(logdir: Path, pong_flags: list[str], ping_flags: list[str], tag: str) -> Any:
    pong = Proc(f"pong_{tag}", helper_argv("pong", *pong_flags), logdir)
    pong.wait_line("BENCH_READY", 30)
    try:
        return run_helper(f"ping_{tag}", ["ping", *ping_flags, "--n", "5000"], logdir, 300)
    finally:
        stop_all([pong])


def run(opts: argparse.Namespace) -> dict[str, Any]:
    logdir = Path(tempfile.mkdtemp(prefix="bench-lockstep-"))
    duration = 25.0 if opts.quick else 250.0
    over = [f"duration={duration}"]
    paper = REPO / "deploy" / "paper_circle.toml"
    one = _variant(logdir, "one_robot", duration)  # the defaults: peer links, CPU placement
    router = _variant(logdir, "one_robot_router", duration, 'links = "router"\n')
    unplaced = _variant(logdir, "one_robot_unplaced", duration, 'pin_cpus = "off"\n')
    via = launcher_available()
    rows = {
        name: clean_run(lambda n=name, sc=sc: lockstep_run(n, sc, [], logdir, via), name)
        for name, sc in (
            ("one_robot", one),
            ("one_robot_router", router),
            ("one_robot_unplaced", unplaced),
        )
    }
    rows["paper_circle"] = clean_run(
        lambda: lockstep_run("paper_circle", paper, over, logdir, via), "paper"
    )
    # attribution: the topology started by bench/_topology.py (router links)
    # without the logger (a probe subscribed to the poses only measures the speed)
    rows["one_robot_no_logger"] = clean_run(lambda: no_logger_run(one, logdir), "no logger")
    sim = {
        "one_robot": run_helper("simulate_one", ["simulate", str(one)], logdir, 600),
        "paper_circle": run_helper(
            "simulate_paper", ["simulate", str(paper), "--set", over[0]], logdir, 600
        ),
    }
    bounds: dict[str, Any] = {}
    for links in ("router", "peer"):
        bare = clean_run(lambda x=links: _bare_bound(logdir, x), f"bare {links}")
        rtt = bare["latency_us"]
        bounds[links] = {"round_trip_us": rtt, "speed_x": round(0.1 / (rtt["mean"] / 1e6), 1)}
    bound = bounds["peer"]["speed_x"]  # the run's own links
    return {
        "target": TARGET,
        "duration_s": duration,
        "rows": rows,
        "simulate": sim,
        "bounds": bounds,
        "bare_round_trip_us": bounds["peer"]["round_trip_us"],
        "bare_bound_speed_x": bound,
        "bare_bound_three_hops_x": round(bound * 2 / 3, 1),
        "target_met": rows["one_robot"]["speed_x"] >= 250
        and rows["one_robot"]["speed_x"] >= 0.7 * bound,
        "paper_circle_target_met": rows["paper_circle"]["speed_x"] >= 100,
        "logs": str(logdir),
        "scenario_one_robot": one.read_text(),
    }


def table(res: dict[str, Any]) -> tuple[str, list[str], list[list[Any]]]:
    header = [
        "scenario",
        "robots",
        "ticks",
        "wall s",
        "× real time",
        "simulate ×",
        "bare bound ×",
        "timeouts",
    ]
    rows = []
    for name, r in res["rows"].items():
        if name not in ROWS:
            continue
        s = res["simulate"]["paper_circle" if name == "paper_circle" else "one_robot"]
        rows.append(
            [
                name,
                r["robots"],
                r["ticks_per_robot"],
                r["wall_s"],
                r["speed_x"],
                s["speed_x_scenario"],
                res["bare_bound_speed_x"],
                r["timeouts"],
            ]
        )
    return f"lockstep speed (target {TARGET})", header, rows
