"""Memory: peak RSS (``VmHWM`` from ``/proc/<pid>/status``, polled every 0.25 s and just before
each process ends) of each component kind, in

- a lockstep run of deploy/paper_circle.toml (3 robots; laws fixed, paper, fl) at 25 s and at
  250 s (growth with run length), and
- a realtime one-robot run (30 s),

all through ``zentrack launch``.  The floor, each process on the same router with the same
session config (client, explicit endpoint, scouting off), one subscriber on ``zentrack/**`` and
a liveliness token, idle for 1 s:

- ``bare zenoh-python subscriber``: ``import zenoh`` and nothing else (:data:`BARE`) — the
  "bare process" of the target (``≤ 1.3× bare``, the largest component of the 250 s run);
- ``zenoh + zentrack session layer``: the same plus ``zentrack.components.common`` (msgspec,
  the wire types, the session helpers every component imports);
- ``bench._helpers count``: the other benchmarks' bare counter (it imports the scenario
  module, and with it numpy, since the config floor moved: no longer a bare process).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

from bench._common import PY, REPO, Proc, Router, helper_argv, stop_all
from bench._topology import Topology, launch, launcher_available, scenario_toml

NAME = "memory"
TARGET = "≤ 1.3× bare"

#: a bare zenoh-python subscriber: ``python -c BARE CONFIG_JSON PREFIX [MODULE]`` (MODULE:
#: imported first, for the floor with zentrack's session layer)
BARE = """
import json, signal, sys, threading
if len(sys.argv) > 3:
    __import__(sys.argv[3])
import zenoh
conf = zenoh.Config()
for k, v in json.loads(sys.argv[1]).items():
    conf.insert_json5(k, v)
stop = threading.Event()
for sig in (signal.SIGINT, signal.SIGTERM):
    signal.signal(sig, lambda *_: stop.set())
with zenoh.open(conf) as s:
    sub = s.declare_subscriber(sys.argv[2] + "/**", lambda _s: None)
    tok = s.liveliness().declare_token(sys.argv[2] + "/@run/alive/bench/bare")
    print("BENCH_READY", flush=True)
    while not stop.wait(0.5):
        pass
    tok.undeclare()
    sub.undeclare()
"""


def _kinds(children: list[dict[str, Any]], launcher_kb: int | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for c in children:
        k = c["kind"] if c["kind"] != "controller" else f"controller ({c['label'].split('/')[-1]})"
        out.setdefault(k, []).append(c["hwm_kb"])
    res = {
        k: {"n": len(v), "max_mb": round(max(v) / 1024, 1), "min_mb": round(min(v) / 1024, 1)}
        for k, v in sorted(out.items())
    }
    if launcher_kb:
        res["launcher"] = {
            "n": 1,
            "max_mb": round(launcher_kb / 1024, 1),
            "min_mb": round(launcher_kb / 1024, 1),
        }
    return res


def one(name: str, scenario: Path, timing: str, overrides: list[str], logdir: Path) -> dict:
    d = logdir / name
    d.mkdir(parents=True, exist_ok=True)
    if launcher_available():
        lr = launch(scenario, timing, d / "run", overrides, timeout=900)
        return {
            "how": "zentrack launch",
            "rc": lr.rc,
            "command": " ".join(lr.argv),
            "by_kind": _kinds(lr.children, lr.launcher_hwm_kb),
            "children": lr.children,
        }
    top = Topology(scenario, d, timing, overrides).start()
    rc = max(top.wait(900).values())
    ch = [
        {"label": p.name, "kind": p.kind, "hwm_kb": p.hwm_kb, "cpu_s": p.cpu_s}
        for p in top.all_procs()
    ]
    return {
        "how": "manual launcher topology",
        "rc": rc,
        "by_kind": _kinds(ch, None),
        "children": ch,
    }


def run(opts: argparse.Namespace) -> dict[str, Any]:
    t_start = time.monotonic()
    logdir = Path(tempfile.mkdtemp(prefix="bench-memory-"))
    paper = REPO / "deploy" / "paper_circle.toml"
    one_rt = logdir / "one_rt.toml"
    one_rt.write_text(scenario_toml("one_rt", 1, 10.0 if opts.quick else 30.0, timing="realtime"))
    runs = {
        "lockstep_paper_circle_25s": one("ls25", paper, "lockstep", [], logdir),
        "lockstep_paper_circle_250s": one("ls250", paper, "lockstep", ["duration=250"], logdir),
        "realtime_one_robot": one("rt", one_rt, "realtime", [], logdir),
    }
    with Router(logdir) as r:
        conf = json.dumps(_session_keys(r.endpoint))
        floors = {
            "bare zenoh-python subscriber": [PY, "-c", BARE, conf, "zentrack"],
            "zenoh + zentrack session layer": [
                PY, "-c", BARE, conf, "zentrack", "zentrack.components.common"
            ],
            "bench._helpers count (imports numpy)": helper_argv("count", *r.client_flags()),
        }  # fmt: skip
        floor: dict[str, float] = {}
        for label, argv in floors.items():  # one at a time: each alone on the router
            p = Proc(label.split(" ")[0] + "_floor", argv, logdir)
            p.wait_line("BENCH_READY", 30)
            time.sleep(1.0)  # idle: what the process holds once its session is up
            stop_all([p])
            floor[label] = round(p.hwm_kb / 1024, 1)
        r.proc.sample_now()
        floor["router (bench)"] = round(r.proc.hwm_kb / 1024, 1)
    run250 = runs["lockstep_paper_circle_250s"]["by_kind"]
    top = max(run250.items(), key=lambda kv: kv[1]["max_mb"])
    bare = floor["bare zenoh-python subscriber"]
    layer = floor["zenoh + zentrack session layer"]
    return {
        "target": TARGET,
        "runs": runs,
        "floor_mb": floor,
        "largest": {"kind": top[0], "max_mb": top[1]["max_mb"]},
        "ratio_largest_over_bare": round(top[1]["max_mb"] / bare, 3),
        "ratio_largest_over_session_layer": round(top[1]["max_mb"] / layer, 3),
        "logger_over_bare": {
            n: round(r["by_kind"]["logger"]["max_mb"] / bare, 3)
            for n, r in runs.items()
            if "logger" in r["by_kind"]
        },
        "target_met": top[1]["max_mb"] / bare <= 1.3,
        "wall_s": round(time.monotonic() - t_start, 1),
        "logs": str(logdir),
    }


def _session_keys(endpoint: str) -> dict[str, str]:
    """The Zenoh config keys the components set for a client of ``endpoint`` (their own
    ``zenoh_config``), as JSON5 values for :data:`BARE`."""
    from zentrack.components.common import SessionConfig, zenoh_config

    conf = zenoh_config(SessionConfig(connect=(endpoint,), mode="client"))
    keys = ("mode", "connect/endpoints", "scouting/multicast/enabled", "connect/retry")
    return {k: conf.get_json(k) for k in keys}


def table(res: dict[str, Any]) -> tuple[str, list[str], list[list[Any]]]:
    names = list(res["runs"])
    kinds = sorted({k for r in res["runs"].values() for k in r["by_kind"]})
    header = ["kind (peak RSS MB)", *names]
    rows = []
    for k in kinds:
        rows.append([k, *[res["runs"][n]["by_kind"].get(k, {}).get("max_mb") for n in names]])
    for k, v in res["floor_mb"].items():
        rows.append([k, v, "", ""])
    title = "memory: peak RSS (VmHWM) per component kind"
    if "ratio_largest_over_bare" in res:
        title += (
            f" (target {TARGET}); largest {res['largest']['kind']} "
            f"{res['ratio_largest_over_bare']}× bare zenoh-python, "
            f"{res['ratio_largest_over_session_layer']}× zenoh + session layer"
        )
    return title, header, rows
