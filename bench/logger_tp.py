"""Logger throughput: messages/s the ``zentrack logger`` records with zero drops, next to a
bare subscriber's rate on the same publisher load.

One publisher process (``bench._helpers blast``) puts pre-encoded valid Poses on
``zentrack/b<i>/pose`` (10 keys, ~80 B, congestion control BLOCK as every zentrack publisher)
at an offered rate for ``D`` s, through the router.  Receivers, one at a time:

- ``bare``: a subscriber on ``zentrack/**`` that only counts (``bench._helpers count``);
- ``logger``: ``zentrack logger --out FILE`` (default queue 100 000, zstd chunks, 1 s flush).

Logger rates are messages over the recorded file's log_time span.  A rate *passes* when the publisher achieved ≥ 98 % of the offered rate (BLOCK congestion
control turns a slow receiver into a slow publisher instead of losses), the receiver got every
message sent, and (logger) nothing was dropped and every message is in the file.  Offered rates
step up until both fail — coarse to 50 k msg/s, then 10 k apart up to 150 k (so a 0.9 ratio
is resolvable near a 100 k bare rate), then coarse again; then one unpaced run ("as fast as the
publisher can") gives each receiver's saturated rate.  A step is 5 s of load (the interference
retry waits at most 20 s for a quiet machine), so the whole benchmark takes ~6–8 min.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

from bench._common import Proc, Router, clean_run, helper_argv, run_helper, zentrack_argv

NAME = "logger"
TARGET = "≥ 0.9 of bare"
#: the offered rates (msg/s), in order
RATES = [10_000, 30_000, 50_000, *range(60_000, 150_001, 10_000), 175_000, 200_000, 300_000]
#: seconds of load per step (quick: 2)
STEP_S = 5.0
#: an interference retry waits at most this long (s) for a quiet machine
QUIET_WAIT_S = 20.0
TOKEN_BARE = "zentrack/@run/alive/bench/counter"
TOKEN_LOGGER = "zentrack/@run/alive/logger/logger"


def _recorded_rate(path: Path) -> float | None:
    """Messages per second over the file's log_time span (the logger's receive clock), from
    the MCAP statistics record."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        st = make_reader(f).get_summary().statistics
    span = (st.message_end_time - st.message_start_time) / 1e9
    return round((st.message_count - 1) / span, 1) if span > 0 else None


def _settle(rx: Proc, out: Path | None, quiet_s: float = 2.5, bound_s: float = 60.0) -> None:
    def level() -> int:
        if out is not None:
            return out.stat().st_size if out.exists() else 0
        lines = [x for x in rx.stdout().splitlines() if x.startswith("BENCH_PROGRESS ")]
        return int(lines[-1].split()[1]) if lines else 0

    t_end = time.monotonic() + bound_s
    last, since = level(), time.monotonic()
    while time.monotonic() < t_end:
        time.sleep(0.25)
        now = level()
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= quiet_s:
            return


def one(
    kind: str, rate: float, duration: float, logdir: Path, tag: str, count: int = 0
) -> dict[str, Any]:
    with Router(logdir, name=f"router_{tag}") as r:
        cf = r.client_flags()
        out = logdir / f"{tag}.mcap"
        if kind == "bare":
            rx = Proc(f"count_{tag}", helper_argv("count", *cf), logdir)
            token = TOKEN_BARE
        else:
            rx = Proc(
                f"logger_{tag}",
                zentrack_argv("logger", "--out", str(out), *cf, "--log-level", "WARNING"),
                logdir,
            )
            token = TOKEN_LOGGER
        args = [
            "blast",
            *cf,
            "--rate",
            str(rate),
            "--duration",
            str(duration),
            "--wait-token",
            token,
        ]
        if count:
            args += ["--count", str(count)]
        t0 = time.monotonic()
        pub = run_helper(f"blast_{tag}", args, logdir, timeout=duration * 5 + 120)
        # let the receiver catch up: wait until what it has (received count, or the file,
        # which the logger flushes every second) stops growing for 2.5 s (bounded: 60 s)
        _settle(rx, out if kind != "bare" else None)
        rx.sample_now()
        rc = rx.stop(timeout=120)
        wall = time.monotonic() - t0
        res: dict[str, Any] = {
            "kind": kind,
            "offered_rate": rate,
            "sent": pub["sent"],
            "pub_rate": pub["achieved_rate"],
            "pub_wall_s": pub["wall_s"],
            "rc": rc,
            "rx_cpu_s": round(rx.cpu_s, 2),
            "rx_peak_rss_kb": rx.hwm_kb,
            "wall_s": round(wall, 2),
        }
        if kind == "bare":
            c = rx.result()
            res.update(received=c["received"], rx_rate=c["rate"], dropped=0, recorded=c["received"])
        else:
            s = next(x for x in rx.summaries() if x.get("component") == "logger")
            res.update(
                received=s["received"],
                dropped=s["dropped"],
                recorded=s["messages"],
                queue_high_water=s["queue_high_water"],
                rx_rate=_recorded_rate(out),
                file_mb=round(out.stat().st_size / 1e6, 2),
            )
            out.unlink(missing_ok=True)
        res["passed"] = (
            bool(
                res["pub_rate"] >= 0.98 * rate
                and res["received"] == res["sent"]
                and res["dropped"] == 0
                and res["recorded"] == res["sent"]
            )
            if rate > 0
            else None
        )
        res["command"] = " ".join(rx.argv)
        return res


def run(opts: argparse.Namespace) -> dict[str, Any]:
    t_start = time.monotonic()
    logdir = Path(tempfile.mkdtemp(prefix="bench-logger-"))
    duration = 2.0 if opts.quick else STEP_S
    rates = RATES
    steps: list[dict[str, Any]] = []
    best = {"bare": 0.0, "logger": 0.0}
    alive = {"bare": True, "logger": True}
    for rate in rates:
        for kind in ("bare", "logger"):
            if not alive[kind]:
                continue
            r = clean_run(
                lambda k=kind, x=rate: one(k, x, duration, logdir, f"{k}_{x}"),
                f"{kind} {rate}",
                quiet_wait=QUIET_WAIT_S,
            )
            steps.append(r)
            if r["passed"]:
                best[kind] = rate
            else:
                alive[kind] = False
        if not any(alive.values()):
            break
    n_sat = 200_000 if opts.quick else 1_000_000
    sat = {
        k: clean_run(
            lambda k=k: one(k, 0, 0, logdir, f"{k}_saturated", count=n_sat),
            k,
            quiet_wait=QUIET_WAIT_S,
        )
        for k in ("bare", "logger")
    }
    writer = run_helper("writer", ["writer", "--n", str(n_sat // 2)], logdir, 600)
    ratio = round(best["logger"] / best["bare"], 3) if best["bare"] else None
    ratio_sat = round(sat["logger"]["rx_rate"] / sat["bare"]["rx_rate"], 3)
    return {
        "target": TARGET,
        "duration_s_per_step": duration,
        "keys": 10,
        "payload": "encoded Pose (~80 B)",
        "max_zero_drop_rate": best,
        "ratio_logger_over_bare": ratio,
        "saturated": sat,
        "ratio_saturated": ratio_sat,
        "mcaplog_write_in_process": writer,
        "target_met": ratio is not None and ratio >= 0.9,
        "wall_s": round(time.monotonic() - t_start, 1),
        "steps": steps,
        "publisher_command": "python -m bench._helpers blast --connect <router> --mode client "
        "--rate R --duration D --wait-token <receiver token>",
        "logs": str(logdir),
    }


def table(res: dict[str, Any]) -> tuple[str, list[str], list[list[Any]]]:
    header = [
        "receiver",
        "max zero-drop msg/s (stepped)",
        "saturated rx msg/s",
        "pub msg/s (saturated)",
        "drops (saturated)",
    ]
    rows = []
    for k in ("bare", "logger"):
        s = res["saturated"][k]
        rows.append(
            [k, res["max_zero_drop_rate"].get(k), s["rx_rate"], s["pub_rate"], s["dropped"]]
        )
    w = res["mcaplog_write_in_process"]
    rows.append(["McapLog.write in process", "", w["rate"], "", ""])
    return (
        f"logger throughput (target {TARGET}); logger/bare = "
        f"{res['ratio_logger_over_bare']} stepped, {res['ratio_saturated']} saturated",
        header,
        rows,
    )
