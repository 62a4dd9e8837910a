"""Across hosts: tracking and late ticks against added network delay between the routers.

Two network namespaces joined by a veth pair stand for the robot's computer and a workstation
(tests/netlab.py; needs root); ``deploy/two_hosts.toml`` in realtime (20 s, the hot swap at
10 s), the workstation's router dialling the robot's through the userspace relay of the tests
(tests/relay.py) with a fixed added delay each way: 0, 25, 50, 100, 200 ms (no jitter; the
relay itself adds well under a millisecond at 0).  Per delay, from the workstation's log and
the robot's summary:

- IAE of the run (``analysis``), next to the in-process run's (``zentrack simulate``);
- late ticks: ticks (after the first second) whose applied command did not answer that tick's
  pose (``Applied.cmd_seq`` < ``pose_seq``, or a deadman zero), and deadman ticks alone;
- the age of the applied commands (``pose_seq − cmd_seq``, ticks) and the stale commands the
  robot refused;
- the round trip pose → the workstation controller's answer, on the robot's clock alone
  (``answer_rtt_ms`` of the robot's summary).

Writes bench/results/hosts.json and docs/hosts-delay.png (IAE and late-tick rate vs delay).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from bench._common import PY, REPO, free_port

NAME = "hosts"
SCENARIO = REPO / "deploy" / "two_hosts.toml"
DELAYS_MS = (0, 25, 50, 100, 200)
FIGURE = REPO / "docs" / "hosts-delay.png"


def _netlab() -> Any:
    spec = importlib.util.spec_from_file_location("zentrack_netlab", REPO / "tests" / "netlab.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["zentrack_netlab"] = mod
    spec.loader.exec_module(mod)
    return mod


def _start(argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    with open(log, "wb") as f:
        return subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=f,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)


def _wait_ready(log: Path, timeout: float) -> None:
    """The relay's READY line (the only wait here that is not on a process's exit)."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if log.exists() and "READY" in log.read_text():
            return
        time.sleep(0.05)
    raise RuntimeError(f"relay not ready: {log.read_text() if log.exists() else ''}")


def one_delay(net: Any, delay_ms: float, duration: float, work: Path) -> dict[str, Any]:
    import json

    from zentrack.analysis.align import to_result
    from zentrack.analysis.log import read_log
    from zentrack.analysis.metrics import result_row

    work.mkdir(parents=True, exist_ok=True)
    flags = ["--set", "timing=realtime", "--set", f"duration={duration:g}", "--quiet"]
    with net.two_hosts(f"b{int(delay_ms)}") as hosts:
        procs: list[subprocess.Popen[bytes]] = []
        try:
            port, ctl = free_port(), work / "relay.sock"
            procs.append(
                _start(hosts.argv("ws", net.relay_argv(PY, port, ctl)), work / "relay.out")
            )
            _wait_ready(work / "relay.out", 30)
            net.relay_command(ctl, f"delay {delay_ms:g} 0")
            runs = {}
            for host in ("robot", "ws"):
                argv = [PY, "-m", "zentrack", "launch", str(SCENARIO), "--host", host]
                argv += ["--out", str(work / host), *flags, *net.relay_flags(port)]
                runs[host] = _start(hosts.argv(host, argv), work / f"{host}.out")
                procs.append(runs[host])
            rcs = {h: p.wait(timeout=duration + 180) for h, p in runs.items()}
            relay = net.relay_command(ctl, "stats")
        finally:
            _stop(procs)
    if any(rcs.values()):
        raise RuntimeError(f"delay {delay_ms} ms: launchers exited {rcs} (see {work})")
    log = read_log(work / "ws" / "run.mcap")
    row = result_row(to_result(log, "r1"))
    sims = json.loads((work / "robot" / "summaries.json").read_text())
    sim = next(r for r in sims if r["label"] == "r1/sim")
    channel = log.robots["r1"].applied
    applied = list(channel.msgs) if channel is not None else []
    steady = [a for a in applied if a.pose_seq is not None and a.pose_seq >= 10]
    late = [a for a in steady if a.cmd_seq is None or a.cmd_seq < a.pose_seq]
    ages = [a.pose_seq - a.cmd_seq for a in steady if a.cmd_seq is not None]
    return {
        "delay_ms": delay_ms,
        "iae": row["iae"],
        "ticks": len(steady),
        "late_ticks": len(late),
        "late_rate": len(late) / max(1, len(steady)),
        "deadman_ticks": sum(a.controller == "deadman" for a in steady),
        "age_ticks": {str(k): ages.count(k) for k in sorted(set(ages))},
        "stale_cmds": sim["stale_cmds"],
        "answer_rtt_ms": sim.get("answer_rtt_ms", {}),
        "late_answers": sim["late_answers"],
        "relay_chunks": relay["chunks"],
    }


def figure(rows: list[dict[str, Any]], iae_sim: float) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = [r["delay_ms"] for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2), constrained_layout=True)
    ax[0].plot(d, [r["iae"] for r in rows], "o-", label="two hosts, realtime")
    ax[0].axhline(iae_sim, color="grey", ls="--", label="in process (simulate)")
    ax[0].set_xlabel("added delay each way [ms]")
    ax[0].set_ylabel("IAE [m·s]")
    ax[0].legend(fontsize=8)
    ax[1].plot(d, [100 * r["late_rate"] for r in rows], "o-", label="late ticks")
    ax[1].plot(
        d,
        [100 * r["deadman_ticks"] / max(1, r["ticks"]) for r in rows],
        "s--",
        label="deadman ticks",
    )
    ax[1].set_xlabel("added delay each way [ms]")
    ax[1].set_ylabel("% of ticks")
    ax[1].legend(fontsize=8)
    fig.suptitle("deploy/two_hosts.toml, realtime 10 Hz, cmd_timeout 0.3 s", fontsize=9)
    fig.savefig(FIGURE, dpi=110)
    plt.close(fig)
    return FIGURE


def run(opts: argparse.Namespace) -> dict[str, Any]:
    net = _netlab()
    why = net.why_not()
    if why is not None:
        raise RuntimeError(why)
    from zentrack.analysis.metrics import result_row
    from zentrack.config.scenario import load_scenario
    from zentrack.deploy.experiments.simulate_cmd import simulate_one

    duration = 8.0 if opts.quick else 20.0
    sc = load_scenario(SCENARIO, [f"duration={duration:g}"])
    iae_sim = result_row(simulate_one(sc, sc.robot("r1")))["iae"]
    delays = DELAYS_MS[:3] if opts.quick else DELAYS_MS
    with tempfile.TemporaryDirectory(prefix="zt-bench-hosts-") as tmp:
        rows = [one_delay(net, d, duration, Path(tmp) / f"d{d}") for d in delays]
    fig = figure(rows, iae_sim)
    return {
        "duration_s": duration,
        "iae_simulate": iae_sim,
        "rows": rows,
        "figure": str(fig.relative_to(REPO)),
    }


def table(res: dict[str, Any]) -> tuple[str, list[str], list[list[Any]]]:
    header = [
        "delay each way ms",
        "IAE",
        "vs simulate",
        "late ticks %",
        "deadman ticks %",
        "ages (ticks: n)",
        "stale refused",
        "round trip p50 ms (mit)",
    ]
    rows = []
    for r in res["rows"]:
        rows.append(
            [
                r["delay_ms"],
                round(r["iae"], 3),
                f"{(r['iae'] - res['iae_simulate']) / res['iae_simulate']:+.1%}",
                round(100 * r["late_rate"], 1),
                round(100 * r["deadman_ticks"] / max(1, r["ticks"]), 1),
                ", ".join(f"{k}: {v}" for k, v in r["age_ticks"].items()),
                r["stale_cmds"],
                r.get("answer_rtt_ms", {}).get("mit", {}).get("p50", "-"),
            ]
        )
    return "across hosts: added delay between the routers (realtime, 10 Hz)", header, rows
