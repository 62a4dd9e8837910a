"""Hop latency: pose published → command received back by the robot, through one controller
process and the router, next to a bare zenoh-python ping-pong with the same payload size and
the same session config (client of one ``zentrack router``, tcp/127.0.0.1, scouting off).

Rows (each measured in ``reps`` interleaved blocks, latencies pooled):

- ``bare``: ``ping`` ↔ ``pong`` helpers, one sample each way, payload = an encoded Pose.
- ``zentrack``: the robot harness publishes Pose + Reference (``pose_seq``), the
  ``zentrack controller`` (law ``fixed``) publishes Twist then ControllerState; latency is the
  Pose put → Twist received (decoded) in the harness.
- ``zentrack_full`` (extra): the harness publishes only the Pose; a ``zentrack trajectory``
  process answers with the Reference — the real loop's hop (pose → trajectory → controller).
- ``bare_pairs`` (extra): bare, but with the zentrack hop's shape — two samples out (Pose- and
  Reference-sized), both answered with two — to separate message count from Python cost.
- ``bare_peer`` / ``zentrack_peer`` (extra): the same without the router (peer mode, one
  explicit tcp link).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

from bench._common import (
    PY,
    Proc,
    Router,
    clean_run,
    dist_stats,
    endpoint,
    free_port,
    helper_argv,
    run_helper,
    stop_all,
    zentrack_argv,
)

NAME = "hop"
TARGET = "p50 ≤ 1.5× bare"
#: the rows this benchmark measures, in order (older results may hold rows since removed:
#: table() and bench/report.py show only these)
ROWS = (
    "bare",
    "bare_pairs",
    "zentrack",
    "zentrack_full",
    "bare_peer",
    "zentrack_peer",
)


def _measure(role_args: list[str], logdir: Path, tag: str, n: int, warmup: int) -> dict[str, Any]:
    return run_helper(
        tag, [*role_args, "--n", str(n), "--warmup", str(warmup), "--raw"], logdir, timeout=300
    )


def run(opts: argparse.Namespace) -> dict[str, Any]:
    return clean_run(lambda: _run(opts), "hop")


def _run(opts: argparse.Namespace) -> dict[str, Any]:
    n = 500 if opts.quick else 2000
    reps = 2 if opts.quick else 5
    warmup = 300
    logdir = Path(tempfile.mkdtemp(prefix="bench-hop-"))
    raw: dict[str, list[int]] = {}
    meta: dict[str, dict[str, Any]] = {}
    cmds: dict[str, list[str]] = {}

    def add(row: str, res: dict[str, Any], argv: list[str]) -> None:
        raw.setdefault(row, []).extend(res.pop("raw_ns"))
        m = meta.setdefault(row, {"timeouts": 0, "round_trips_per_s": []})
        m["timeouts"] += res["timeouts"]
        m["round_trips_per_s"].append(res["round_trips_per_s"])
        m["payload_bytes"] = res["payload_bytes"]
        cmds[row] = argv

    def ctrl_argv(robot: str, cf: list[str]) -> list[str]:
        return zentrack_argv(
            "controller", "--robot", robot, "--law", "fixed", *cf, "--log-level", "WARNING"
        )

    with Router(logdir) as r:
        cf = r.client_flags()
        cmds["router"] = r.proc.argv
        procs = [
            Proc("pong", helper_argv("pong", *cf), logdir),
            Proc(
                "pong_pairs",
                helper_argv("pong", *cf, "--in", "bench/ping2", "--out", "bench/pong2", "--pairs"),
                logdir,
            ),
        ]
        for p in procs:
            p.wait_line("BENCH_READY", 30)
        for row, robot in {"zentrack": "bench", "zentrack_full": "bfull"}.items():
            argv = ctrl_argv(robot, cf)
            procs.append(Proc(f"controller_{row}", argv, logdir))
            cmds[f"controller ({row})"] = argv
        traj_argv = zentrack_argv("trajectory", "--robot", "bfull", *cf, "--log-level", "WARNING")
        procs.append(Proc("trajectory", traj_argv, logdir))
        cmds["trajectory"] = traj_argv
        clients = {
            "bare": ["ping", *cf],
            "bare_pairs": ["ping", *cf, "--pairs", "--in", "bench/pong2", "--out", "bench/ping2"],
            "zentrack": ["robot", *cf, "--robot", "bench"],
            "zentrack_full": ["robot", *cf, "--robot", "bfull", "--pose-only"],
        }
        for rep in range(reps):  # interleaved blocks: drift hits every row alike
            for row, argv in clients.items():
                add(row, _measure(argv, logdir, f"{row}{rep}", n, warmup), argv)
        cmds["pong"] = procs[0].argv
        stop_all(procs)

    # peer mode: one explicit tcp link, no router
    port = free_port()
    ep = endpoint(port)
    pong = Proc("pong_peer", helper_argv("pong", "--mode", "peer", "--listen", ep), logdir)
    pong.wait_line("BENCH_READY", 30)
    ping = ["ping", "--mode", "peer", "--connect", ep]
    add("bare_peer", _measure(ping, logdir, "ping_peer", n, warmup), ping)
    stop_all([pong])
    port = free_port()
    ep = endpoint(port)
    ctrl_argv = zentrack_argv(
        "controller",
        "--robot",
        "bench",
        "--law",
        "fixed",
        "--mode",
        "peer",
        "--listen",
        ep,
        "--log-level",
        "WARNING",
    )
    ctrl = Proc("controller_peer", ctrl_argv, logdir)
    robot = ["robot", "--mode", "peer", "--connect", ep, "--robot", "bench"]
    add("zentrack_peer", _measure(robot, logdir, "robot_peer", n, warmup), robot)
    stop_all([ctrl])

    rows: dict[str, Any] = {}
    for row, lat in raw.items():
        rows[row] = {"latency_us": dist_stats(lat, 1e-3, 1), **meta[row]}
    b, z = rows["bare"]["latency_us"], rows["zentrack"]["latency_us"]
    bp, zp = rows["bare_peer"]["latency_us"], rows["zentrack_peer"]["latency_us"]
    ratio = {k: round(z[k] / b[k], 2) for k in ("p50", "p99", "max")}
    return {
        "target": TARGET,
        "ticks_per_row": n * reps,
        "warmup_per_block": warmup,
        "blocks": reps,
        "rows": rows,
        "ratio_zentrack_over_bare": ratio,
        "ratio_full_over_bare": {
            k: round(rows["zentrack_full"]["latency_us"][k] / b[k], 2) for k in ("p50", "p99")
        },
        "ratio_peer": {k: round(zp[k] / bp[k], 2) for k in ("p50", "p99")},
        "target_met": ratio["p50"] <= 1.5,
        "commands": {
            k: " ".join(v) if v[0] == PY else "python -m bench._helpers " + " ".join(v)
            for k, v in cmds.items()
        },
        "codec_us": run_helper("codec", ["codec"], logdir, 300)["per_message"],
        "logs": str(logdir),
    }


def table(res: dict[str, Any]) -> tuple[str, list[str], list[list[Any]]]:
    header = ["row", "p50 µs", "p99 µs", "max µs", "×bare p50", "timeouts"]
    base = {k: ("bare_peer" if k.endswith("_peer") else "bare") for k in res["rows"]}
    rows = []
    for name, r in res["rows"].items():
        if name not in ROWS:
            continue
        lat = r["latency_us"]
        b = res["rows"][base[name]]["latency_us"]
        rows.append(
            [
                name,
                lat["p50"],
                lat["p99"],
                lat["max"],
                round(lat["p50"] / b["p50"], 2),
                r["timeouts"],
            ]
        )
    return f"hop latency ({res['ticks_per_row']} ticks/row; target {TARGET})", header, rows
