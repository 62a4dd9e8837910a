"""Long sessions: the logger's writer (:class:`~zentrack.messages.logfile.McapLog`, what the
logger process runs on its writer thread) over a 1-hour 10 Hz session of 4 robots (Pose,
Reference, Twist, ControllerState, Applied each tick: 720,000 messages, log times 1 h apart),
once into one file and split (``--split-size 20`` MB and ``--split-duration 600`` s; and
``--split-size 1``).
Each variant runs in its own process: write speed (messages/s of wall time, encoding the
payloads included), the process' peak
RSS (``ru_maxrss``) over its RSS before writing, the files; then ``read_log`` of the result
(one run) and its message count.

It measures the writer alone, not the Zenoh receive path (``bench/logger_tp.py`` does).
``--quick``: a 10-minute session.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

NAME = "long_session"
ROBOTS = 4
RATE_HZ = 10


def _child(out: str, seconds: float, split_mb: float | None, split_s: float | None) -> None:
    from zentrack.analysis.log import read_log
    from zentrack.messages.logfile import McapLog, Split
    from zentrack.messages.wire import (
        Applied,
        ControllerState,
        Keys,
        Pose,
        Reference,
        Twist,
        encode,
    )

    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    size = None if split_mb is None else round(split_mb * 1e6)
    log = McapLog(
        out, metadata={"scenario": "{}"}, split=Split(max_bytes=size, max_seconds=split_s)
    )
    keys = [Keys(f"r{i}") for i in range(ROBOTS)]
    ticks = int(seconds * RATE_HZ)
    t0_ns = 1_700_000_000_000_000_000
    n = 0
    start = time.perf_counter()
    for k in range(ticks):
        t = k / RATE_HZ
        ns = t0_ns + k * (10**9 // RATE_HZ)
        for j, kk in enumerate(keys):
            x = 0.01 * k + j
            msgs = (
                (kk.pose, Pose(stamp=t, seq=k, x=x, y=0.5, theta=0.1, v=0.2, w=0.1)),
                (
                    kk.reference,
                    Reference(
                        stamp=t,
                        seq=k,
                        t=t,
                        x=x,
                        y=0.5,
                        vx=0.1,
                        vy=0.1,
                        theta=0.1,
                        v=0.2,
                        w=0.1,
                        shape="circle",
                        pose_seq=k,
                    ),
                ),
                (kk.cmd("c"), Twist(stamp=t, seq=k, v=0.2, w=0.1, controller="c", pose_seq=k)),
                (
                    kk.state("c"),
                    ControllerState(
                        stamp=t,
                        seq=k,
                        controller="c",
                        ex=0.01,
                        ey=0.02,
                        kx=1.0,
                        ky=1.0,
                        law="fixed",
                        pose_seq=k,
                    ),
                ),
                (
                    kk.applied,
                    Applied(
                        stamp=t,
                        seq=k,
                        v=0.2,
                        w=0.1,
                        controller="c",
                        saturated=False,
                        pose_seq=k,
                        selected="c",
                    ),
                ),
            )
            for i, (key, m) in enumerate(msgs):
                log.write(ns + 1000 * (5 * j + i), key, encode(m))
                n += 1
        if k % RATE_HZ == 0:
            log.flush()  # the logger closes a chunk every --flush-interval (1 s of the session)
    st = log.close()
    wall = time.perf_counter() - start
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    sizes = [Path(p).stat().st_size for p in log.paths]
    t1 = time.perf_counter()
    rl = read_log(Path(out).parent if len(log.paths) > 1 else out)
    read_s = time.perf_counter() - t1
    print(
        json.dumps(
            {
                "messages": n,
                "recorded": st["messages"],
                "write_s": round(wall, 2),
                "rate": round(n / wall),
                "rss_before_mb": round(rss0 / 1024, 1),
                "peak_rss_growth_mb": round((rss1 - rss0) / 1024, 1),
                "files": len(sizes),
                "largest_mb": round(max(sizes) / 1e6, 2),
                "total_mb": round(sum(sizes) / 1e6, 2),
                "read_log_s": round(read_s, 2),
                "read_messages": sum(len(c) for c in rl.channels.values()),
            }
        )
    )


def run(opts: argparse.Namespace) -> dict[str, Any]:
    seconds = 600.0 if getattr(opts, "quick", False) else 3600.0
    variants = {
        "one file": (None, None),
        "split 20 MB / 600 s": (20.0, 600.0),
        "split 1 MB": (1.0, None),
    }
    rows: dict[str, Any] = {}
    for label, (mb, s) in variants.items():
        with tempfile.TemporaryDirectory() as d:
            argv = [sys.executable, "-m", "bench.long_session", "--child", f"{d}/run.mcap"]
            argv += ["--seconds", str(seconds)]
            if mb is not None:
                argv += ["--split-mb", str(mb)]
            if s is not None:
                argv += ["--split-s", str(s)]
            r = subprocess.run(argv, capture_output=True, text=True, check=True)
            rows[label] = json.loads(r.stdout.strip().splitlines()[-1])
    return {"session_s": seconds, "robots": ROBOTS, "rate_hz": RATE_HZ, "variants": rows}


def table(res: dict[str, Any]) -> tuple[str, list[str], list[list[Any]]]:
    head = [
        "variant",
        "messages",
        "write s",
        "msg/s",
        "peak RSS +MB",
        "files",
        "largest MB",
        "read_log s",
    ]
    rows = [
        [
            k,
            v["messages"],
            v["write_s"],
            v["rate"],
            v["peak_rss_growth_mb"],
            v["files"],
            v["largest_mb"],
            v["read_log_s"],
        ]
        for k, v in res["variants"].items()
    ]
    return (
        f"Long session: {res['session_s']:g} s at {res['rate_hz']} Hz, {res['robots']} robots",
        head,
        rows,
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.long_session", description=__doc__)
    ap.add_argument("--child", metavar="OUT")
    ap.add_argument("--seconds", type=float, default=3600.0)
    ap.add_argument("--split-mb", type=float)
    ap.add_argument("--split-s", type=float)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    if a.child:
        _child(a.child, a.seconds, a.split_mb, a.split_s)
        return 0
    res = run(a)
    title, head, rows = table(res)
    print(title)
    for r in [head, *rows]:
        print("  ".join(str(x) for x in r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
