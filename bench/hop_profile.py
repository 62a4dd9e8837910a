"""Hop profile: where the controller's share of a hop goes — the time spent inside each of its
subscriber callbacks (decode, pairing, the law, encode + put of ControllerState and Twist),
measured in the unchanged ``zentrack controller`` with the real (msgspec) wire codec, by
wrapping its callbacks (``bench._instrument controller``).  One row,
``wire_codec``.  The robot harness drives it as in ``hop`` (Pose + Reference, wait for the Twist).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

from bench._common import PY, Proc, Router, clean_run, run_helper

NAME = "hop_profile"
#: the rows this benchmark measures (older results may hold rows since removed: table() shows
#: only these)
ROWS = ("wire_codec",)


def _run(opts: argparse.Namespace) -> dict[str, Any]:
    n = 1000 if opts.quick else 5000
    logdir = Path(tempfile.mkdtemp(prefix="bench-hopprof-"))
    out: dict[str, Any] = {}
    with Router(logdir) as r:
        cf = r.client_flags()
        for row in ROWS:
            robot = f"prof_{row}"
            argv = [
                PY,
                "-m",
                "bench._instrument",
                "controller",
                "--",
                "--robot",
                robot,
                "--law",
                "fixed",
                *cf,
                "--log-level",
                "WARNING",
            ]
            ctrl = Proc(f"controller_{row}", argv, logdir)
            hop = run_helper(
                f"robot_{row}",
                ["robot", *cf, "--robot", robot, "--n", str(n)],
                logdir,
                300,
            )
            ctrl.stop()
            prof = ctrl.result()["per_key_us"]
            out[row] = {
                "hop_latency_us": hop["latency_us"],
                "callback_us": prof,
                "controller_command": " ".join(argv),
            }
    return {"ticks": n, "rows": out, "logs": str(logdir)}


def run(opts: argparse.Namespace) -> dict[str, Any]:
    return clean_run(lambda: _run(opts), "hop_profile")


def table(res: dict[str, Any]) -> tuple[str, list[str], list[list[Any]]]:
    header = [
        "codec",
        "hop p50 µs",
        "pose callback p50 µs",
        "reference callback p50 µs",
        "(answers: cmd+state encode+put)",
    ]
    rows = []
    for name, r in res["rows"].items():
        if name not in ROWS:
            continue
        cb = r["callback_us"]
        pose = next((v for k, v in cb.items() if k.endswith("/pose")), {})
        ref = next((v for k, v in cb.items() if k.endswith("/reference")), {})
        rows.append(
            [
                name,
                r["hop_latency_us"]["p50"],
                pose.get("p50"),
                ref.get("p50"),
                "in the reference callback",
            ]
        )
    return f"hop profile ({res['ticks']} ticks)", header, rows
