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

The true floor of a 10 Hz hop (issue 27): the same bare ping-pong paced at one round trip per
100 ms (``ping --period 0.1``; the warm-up runs back-to-back), next to ``bare`` in the same
run — the difference is the CPUs' wake-up (zenoh issue #1674) — and what was tried against it:

- ``bare_10hz``: paced, nothing else.  ``wake_up_share`` = (p50 10 Hz − p50 bare) / p50 10 Hz.
- ``bare_10hz_spin``: the pinger sleeps until ``SPIN_S`` before each deadline, then busy-waits.
- ``bare_10hz_poll``: the pinger receives by busy-polling a FIFO channel (``try_recv``) for
  up to ``POLL_S`` after each put, instead of a callback thread + Event.
- ``bare_10hz_pin_same`` / ``bare_10hz_pin_split``: ping, pong and the router pinned to one
  CPU / ping on one CPU and pong + router on the other (``os.sched_setaffinity``);
  ``bare_10hz_pin_spin``: pinned to one CPU and the spin.
- ``zentrack_10hz``: the ``zentrack`` row paced the same way; ``zentrack_10hz_pin_same``: with
  the robot harness, the controller and the router on one CPU.

Each row also reports the CPU its processes used over the measured part (``/proc/<pid>/stat``,
cores = CPU s / wall s): ``ping_cores`` (the pinger, every thread, over its measured part),
``peer_cores`` (pong or controller(s), plus the router, over the whole block: the pinger's
start-up and warm-up too).

Long function: ``_run`` measures every row in one interleaved order (so the rows of a run
see the same machine), and the rows share its helpers, blocks and CPU accounting.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import tempfile
import time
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
    proc_cpu_s,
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
    "bare_10hz",
    "bare_10hz_spin",
    "bare_10hz_poll",
    "bare_10hz_pin_same",
    "bare_10hz_pin_split",
    "bare_10hz_pin_spin",
    "zentrack_10hz",
    "zentrack_10hz_pin_same",
)
#: the paced rows' period (s): the robot loop's 10 Hz
PERIOD = 0.1
#: bare_10hz_spin: busy-wait this long before each deadline (s; 1 % of a core at 10 Hz)
SPIN_S = 0.001
#: bare_10hz_poll: busy-poll the answer's channel this long after each put (s)
POLL_S = 0.005


def _pin_tree(pid: int, cpus: set[int]) -> None:
    """Pin every thread of a live process (``sched_setaffinity`` of a pid is its main thread's
    only; threads started later inherit their creator's mask)."""
    for t in os.listdir(f"/proc/{pid}/task"):
        with contextlib.suppress(OSError):  # the thread ended meanwhile
            os.sched_setaffinity(int(t), cpus)


def _measure(
    role_args: list[str], logdir: Path, tag: str, n: int, warmup: int, peers: tuple[int, ...] = ()
) -> dict[str, Any]:
    """One block of a row; ``peers``: pids whose CPU over the block (the helper's start to its
    exit: ``peer_wall_s``) is ``peer_cpu_s``."""
    c0 = [proc_cpu_s(p) or 0.0 for p in peers]
    t0 = time.monotonic()
    res = run_helper(
        tag, [*role_args, "--n", str(n), "--warmup", str(warmup), "--raw"], logdir, timeout=300
    )
    res["peer_wall_s"] = time.monotonic() - t0
    res["peer_cpu_s"] = sum((proc_cpu_s(p) or 0.0) - c for p, c in zip(peers, c0, strict=True))
    return res


def run(opts: argparse.Namespace) -> dict[str, Any]:
    return clean_run(lambda: _run(opts), "hop")


def _run(opts: argparse.Namespace) -> dict[str, Any]:
    n = 500 if opts.quick else 2000
    reps = 2 if opts.quick else 5
    # paced rows: n_10hz · reps_10hz · PERIOD s each (quick 10 s, full 30 s)
    n_10hz, reps_10hz = (100, 1) if opts.quick else (150, 2)
    warmup = 300
    logdir = Path(tempfile.mkdtemp(prefix="bench-hop-"))
    raw: dict[str, list[int]] = {}
    meta: dict[str, dict[str, Any]] = {}
    cmds: dict[str, list[str]] = {}

    def add(row: str, res: dict[str, Any], argv: list[str]) -> None:
        raw.setdefault(row, []).extend(res.pop("raw_ns"))
        m = meta.setdefault(
            row,
            {"timeouts": 0, "round_trips_per_s": [], "_cpu": 0.0, "_wall": 0.0, "_peer": 0.0,
             "_peer_wall": 0.0},
        )  # fmt: skip
        m["timeouts"] += res["timeouts"]
        m["round_trips_per_s"].append(res["round_trips_per_s"])
        m["_cpu"] += res.get("cpu_s") or 0.0
        m["_peer"] += res["peer_cpu_s"]
        m["_wall"] += res["wall_s"]
        m["_peer_wall"] += res["peer_wall_s"]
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
        peers = {
            "bare": (procs[0].pid, r.proc.pid),
            "bare_pairs": (procs[1].pid, r.proc.pid),
            "zentrack": (procs[2].pid, r.proc.pid),
            "zentrack_full": (procs[3].pid, procs[4].pid, r.proc.pid),
        }
        for rep in range(reps):  # interleaved blocks: drift hits every row alike
            for row, argv in clients.items():
                add(row, _measure(argv, logdir, f"{row}{rep}", n, warmup, peers[row]), argv)
        # 10 Hz: the same pair, one round trip per PERIOD, and what was tried against wake-up
        pace = ["--period", str(PERIOD)]
        paced: dict[str, tuple[list[str], dict[int, set[int]]]] = {
            "bare_10hz": (["ping", *cf, *pace], {}),
            "bare_10hz_spin": (["ping", *cf, *pace, "--spin", str(SPIN_S)], {}),
            "bare_10hz_poll": (["ping", *cf, *pace, "--poll", str(POLL_S)], {}),
            "bare_10hz_pin_same": (
                ["ping", *cf, *pace, "--cpu", "0"], {procs[0].pid: {0}, r.proc.pid: {0}}
            ),
            "bare_10hz_pin_split": (
                ["ping", *cf, *pace, "--cpu", "0"], {procs[0].pid: {1}, r.proc.pid: {1}}
            ),
            "bare_10hz_pin_spin": (
                ["ping", *cf, *pace, "--cpu", "0", "--spin", str(SPIN_S)],
                {procs[0].pid: {0}, r.proc.pid: {0}},
            ),
            "zentrack_10hz": (["robot", *cf, "--robot", "bench", *pace], {}),
            "zentrack_10hz_pin_same": (
                ["robot", *cf, "--robot", "bench", *pace, "--cpu", "0"],
                {procs[2].pid: {0}, r.proc.pid: {0}},
            ),
        }
        every = os.sched_getaffinity(0)
        for rep in range(reps_10hz):
            for row, (argv, pins) in paced.items():
                for pid, cpus in pins.items():
                    _pin_tree(pid, cpus)
                try:
                    who = peers["zentrack" if row.startswith("zentrack") else "bare"]
                    res = _measure(argv, logdir, f"{row}{rep}", n_10hz, warmup, who)
                finally:
                    for pid in pins:
                        _pin_tree(pid, every)
                add(row, res, argv)
        cmds["pong"] = procs[0].argv
        stop_all(procs)

    # peer mode: one explicit tcp link, no router
    port = free_port()
    ep = endpoint(port)
    pong = Proc("pong_peer", helper_argv("pong", "--mode", "peer", "--listen", ep), logdir)
    pong.wait_line("BENCH_READY", 30)
    ping = ["ping", "--mode", "peer", "--connect", ep]
    add("bare_peer", _measure(ping, logdir, "ping_peer", n, warmup, (pong.pid,)), ping)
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
    add("zentrack_peer", _measure(robot, logdir, "robot_peer", n, warmup, (ctrl.pid,)), robot)
    stop_all([ctrl])

    rows: dict[str, Any] = {}
    for row, lat in raw.items():
        m = meta[row]
        wall, cpu = m.pop("_wall"), m.pop("_cpu")
        peer, peer_wall = m.pop("_peer"), m.pop("_peer_wall")
        rows[row] = {
            "latency_us": dist_stats(lat, 1e-3, 1),
            **m,
            "ping_cores": round(cpu / wall, 4) if wall else None,
            "peer_cores": round(peer / peer_wall, 4) if peer_wall else None,
        }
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
        "ticks_per_10hz_row": n_10hz * reps_10hz,
        "period_s": PERIOD,
        "spin_s": SPIN_S,
        "poll_s": POLL_S,
        "wake_up_share": {
            row: _share(rows[row]["latency_us"]["p50"], rows[base]["latency_us"]["p50"])
            for row, base in (("bare_10hz", "bare"), ("zentrack_10hz", "zentrack"))
        },
        "target_met": ratio["p50"] <= 1.5,
        "commands": {
            k: " ".join(v) if v[0] == PY else "python -m bench._helpers " + " ".join(v)
            for k, v in cmds.items()
        },
        "codec_us": run_helper("codec", ["codec"], logdir, 300)["per_message"],
        "logs": str(logdir),
    }


def _share(paced_p50: float, b2b_p50: float) -> float:
    """The part of a paced round trip's median that back-to-back does not pay (wake-up)."""
    return round((paced_p50 - b2b_p50) / paced_p50, 3)


def _pct(cores: float | None) -> float | None:
    """Cores as % of one core (the page and the table show it so)."""
    return None if cores is None else round(100 * cores, 2)


def base_row(name: str) -> str:
    """The row a row's p50 is compared with (same transport, back-to-back, bare)."""
    return "bare_peer" if name.endswith("_peer") else "bare"


def table(res: dict[str, Any]) -> tuple[str, list[str], list[list[Any]]]:
    header = ["row", "p50 µs", "p99 µs", "max µs", "×bare p50", "timeouts", "ping % core"]
    base = {k: base_row(k) for k in res["rows"]}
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
                _pct(r.get("ping_cores")),
            ]
        )
    return f"hop latency ({res['ticks_per_row']} ticks/row; target {TARGET})", header, rows
