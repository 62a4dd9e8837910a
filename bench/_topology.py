"""Running a scenario as processes, and reading its log.

Two ways, both measured the same way (from the MCAP log the ``zentrack logger`` writes):

- :func:`launch` — ``zentrack launch SCENARIO --lockstep|--realtime --out DIR`` (the launcher,
  when it is installed; ``launcher_available()`` says so).
- :class:`Topology` — the same processes started one by one by this module, in the topology
  the launcher uses — its processes are the launcher's plan (``plan()``,
  deploy/launch/planner.py: the same command lines): one ``zentrack router`` on a free
  loopback port, every component a client of it (explicit endpoint, scouting off), one
  ``zentrack logger``, the trajectory and controller processes and the robots' ``zentrack
  sim``, which waits (liveliness) for all of them and for the go token (held here) before
  tick 0.
"""

from __future__ import annotations

import contextlib
import importlib.util
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from bench._common import READY_TAG, Proc, Router, stop_all, zentrack_argv


def launcher_available() -> bool:
    return importlib.util.find_spec("zentrack.deploy.launch.launcher") is not None


def analyze_available() -> bool:
    return importlib.util.find_spec("zentrack.analysis.cli") is not None


def scenario_toml(
    name: str,
    n_robots: int,
    duration: float,
    T: float = 0.1,
    timing: str = "lockstep",
    laws: tuple[str, ...] = ("fixed",),
    shape: str = "circle",
    robots_per_process: int = 1,
) -> str:
    """A scenario with ``n_robots`` robots (``r0`` …), each with one controller per law."""
    lines = [
        f'name = "{name}"',
        f"duration = {duration!r}",
        f"T = {T!r}",
        f'timing = "{timing}"',
        "seed = 0",
        f"robots_per_process = {robots_per_process}",
        "",
        "[defaults.trajectory]",
        f'shape = "{shape}"',
        "",
    ]
    for i in range(n_robots):
        lines += ["[[robots]]", f'name = "r{i}"']
        for law in laws:
            lines += ["[[robots.controllers]]", f'name = "{law}"', f'law = "{law}"']
        lines.append("")
    return "\n".join(lines)


@dataclass
class Topology:
    """The launcher's topology, started process by process (see the module docstring)."""

    scenario: Path
    logdir: Path
    timing: str
    overrides: list[str] = field(default_factory=list)
    #: False: no logger; a probe (``bench._helpers count --key <prefix>/*/pose``) instead
    logger_on: bool = True
    procs: list[Proc] = field(default_factory=list)
    sims: list[Proc] = field(default_factory=list)
    t_start: float = 0.0

    def start(self) -> Topology:
        """Every process of the launcher's plan (deploy/launch/planner.py ``plan()``) started
        at once on the bench's router; the robots wait (``--wait-for``) for the others'
        tokens and for the go token, which this process declares (it is the operator)."""
        import json

        from zentrack.config.scenario import load_scenario, scenario_to_dict
        from zentrack.deploy.launch.planner import RunContext, plan

        sc = self.sc = load_scenario(self.scenario, [*self.overrides, f"timing={self.timing}"])
        self.t_start = time.monotonic()
        self.logdir.mkdir(parents=True, exist_ok=True)
        resolved = scenario_to_dict(sc)
        (self.logdir / "scenario.json").write_text(json.dumps(resolved, indent=2) + "\n")
        meta = {"scenario": resolved, "scenario_file": str(self.scenario), "run_dir": str(self.logdir)}
        (self.logdir / "metadata.json").write_text(json.dumps(meta, indent=2) + "\n")
        self.router = Router(self.logdir)
        self.out = self.logdir / "run.mcap"
        specs = plan(sc, "", RunContext(self.logdir, self.router.endpoint, "WARNING"))
        for spec in specs:
            if spec.kind == "router":
                continue  # the bench's own (Router): ready before anything connects to it
            name = spec.label.replace("/", ".")
            if spec.kind == "logger" and not self.logger_on:
                self.logger = self._probe(spec.tokens)
                continue
            proc = Proc(name, zentrack_argv(*spec.argv), self.logdir, kind=spec.kind)
            if spec.kind == "logger":
                self.logger = proc
            else:
                (self.sims if spec.kind in ("sim", "bridge") else self.procs).append(proc)
        self._go = self._session().liveliness().declare_token(self._go_key())
        return self

    def _session(self) -> Any:
        """The bench's own Zenoh session, a client of its router (scouting off)."""
        import json

        import zenoh

        if getattr(self, "_zenoh", None) is None:
            conf = zenoh.Config()
            conf.insert_json5("mode", json.dumps("client"))
            conf.insert_json5("connect/endpoints", json.dumps([self.router.endpoint]))
            conf.insert_json5("scouting/multicast/enabled", "false")
            self._zenoh = zenoh.open(conf)
        return self._zenoh

    def _go_key(self) -> str:
        from zentrack.deploy.launch.operator import LAUNCHER_NAME
        from zentrack.messages.wire import run_alive

        return run_alive(self.sc.prefix, "launcher", LAUNCHER_NAME)

    def _probe(self, logger_tokens: tuple[str, ...]) -> Proc:
        """No logger: a probe counting the poses (``bench._helpers count``), and the logger's
        token, which the robots wait for, held by this process once the probe is subscribed."""
        from bench._common import helper_argv

        cf = self.router.client_flags()
        probe = Proc("probe", helper_argv("count", *cf, "--key", f"{self.sc.prefix}/*/pose"),
                     self.logdir, kind="probe")  # fmt: skip
        probe.wait_line(READY_TAG, 60)
        self._tokens = [self._session().liveliness().declare_token(t) for t in logger_tokens]
        return probe

    def close_session(self) -> None:
        z = getattr(self, "_zenoh", None)
        if z is not None:
            z.close()
            self._zenoh = None

    def all_procs(self) -> list[Proc]:
        return [self.router.proc, self.logger, *self.procs, *self.sims]

    def wait(self, timeout: float) -> dict[str, int]:
        """Wait for every sim to finish its run (bounded), then stop the rest in order."""
        deadline = time.monotonic() + timeout
        rcs = {}
        for s in self.sims:
            rcs[s.name] = s.wait(max(1.0, deadline - time.monotonic()))
        rcs.update(stop_all(self.procs, 15))
        self.close_session()  # the go token (and the probe run's logger token) gone
        rcs.update(stop_all([self.logger], 30))
        self.router.proc.sample_now()
        rcs["router"] = self.router.proc.stop()
        return rcs

    def summaries(self) -> dict[str, list[dict[str, Any]]]:
        return {p.name: p.summaries() for p in self.all_procs()}

    def memory(self) -> dict[str, int]:
        return {p.name: p.hwm_kb for p in self.all_procs()}

    def commands(self) -> dict[str, str]:
        return {p.name: " ".join(p.argv) for p in self.all_procs()}


def _label(cmdline: list[str]) -> tuple[str, str]:
    """(label, kind) of a launcher child from its command line (``-m zentrack <kind> …``)."""
    try:
        kind = cmdline[cmdline.index("zentrack") + 1]
    except (ValueError, IndexError):
        return " ".join(cmdline[:3]), "?"

    def opt(name: str) -> str | None:
        return cmdline[cmdline.index(name) + 1] if name in cmdline[:-1] else None

    robot = opt("--robot")
    name = opt("--controller-name") or opt("--name") or kind
    config = opt("--config-json")  # a launched child's one config argument
    if config is not None:
        import json

        with contextlib.suppress(ValueError, TypeError, AttributeError):
            cfg = json.loads(config)
            robots = [r["robot"] for r in cfg.get("robots", [])]
            robot = "+".join(robots) if robots else None
            name = cfg.get("name") or kind
    label = (
        f"{robot}/{kind}"
        if robot and kind in ("sim", "trajectory")
        else f"{robot}/{name}"
        if robot
        else kind
    )
    return label, kind


class Descendants:
    """Polls, every ``interval`` s, the children of a process: peak RSS (VmHWM) and CPU s."""

    def __init__(self, pid: int, interval: float = 0.25) -> None:
        import threading

        self.pid = pid
        self.interval = interval
        self.info: dict[int, dict[str, Any]] = {}
        #: (wall-clock s, CPU s of all children so far) after each scan
        self.history: list[tuple[float, float]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _scan(self) -> None:
        import os

        from bench._common import proc_cpu_s, vm_hwm_kb

        for d in os.listdir("/proc"):
            if not d.isdigit():
                continue
            pid = int(d)
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
                ppid = int(stat.rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            if ppid != self.pid and pid != self.pid:  # its children, and itself
                continue
            rec = self.info.get(pid)
            if rec is None or rec["kind"] == "launch":  # a fork not yet exec'ed: look again
                try:
                    cmd = Path(f"/proc/{d}/cmdline").read_bytes().split(b"\0")
                except OSError:
                    continue
                label, kind = _label([c.decode(errors="replace") for c in cmd if c])
                if pid == self.pid:  # the launcher, even scanned before its exec (the bench's
                    label, kind = "launch", "launch"  # own command line then: never re-read)
                if rec is None or kind != rec["kind"]:
                    rec = self.info[pid] = {"label": label, "kind": kind, "hwm_kb": 0, "cpu_s": 0.0}
            h, c = vm_hwm_kb(pid), proc_cpu_s(pid)
            if h is not None:
                rec["hwm_kb"] = max(rec["hwm_kb"], h)
            if c is not None:
                rec["cpu_s"] = max(rec["cpu_s"], c)
                rec.setdefault("cpu_hist", []).append((time.time(), rec["cpu_s"]))

    def _run(self) -> None:
        while not self._stop.wait(self.interval):
            self._scan()
            self.history.append((time.time(), sum(r["cpu_s"] for r in self.info.values())))

    def stop(self) -> list[dict[str, Any]]:
        self._stop.set()
        self._t.join()
        return sorted(
            (r for r in self.info.values() if r["kind"] != "launch"), key=lambda r: r["label"]
        )

    def cpu_between(self, t0: float, t1: float) -> dict[str, float]:
        """CPU s each kind of child used between wall-clock times t0 and t1 (from the scans
        nearest to them; start-up and shutdown left out)."""
        out: dict[str, float] = {}
        for r in self.info.values():
            h = r.get("cpu_hist", [])
            if not h:
                continue
            # the scans nearest each end, either side (a window shorter than a few scans — a
            # 1.4 s run — may hold fewer than two of a process's samples)
            a = min(h, key=lambda x: abs(x[0] - t0))
            b = min(h, key=lambda x: abs(x[0] - t1))
            if b[0] > a[0]:  # the launcher too: it counts the poses
                kind = "launcher" if r["kind"] == "launch" else r["kind"]
                out[kind] = round(out.get(kind, 0.0) + b[1] - a[1], 3)
        return out


@dataclass
class LaunchRun:
    rc: int
    argv: list[str]
    run_dir: Path
    children: list[dict[str, Any]]
    wall_s: float
    launcher_hwm_kb: int = 0
    cpu_history: list[tuple[float, float]] = field(default_factory=list)
    watch: Descendants | None = None

    def cores_used(self, t0: float, t1: float) -> float | None:
        """Average cores all children used between wall-clock times t0 and t1 (s)."""
        h = [x for x in self.cpu_history if t0 <= x[0] <= t1]
        if len(h) < 2 or h[-1][0] <= h[0][0]:
            return None
        return round((h[-1][1] - h[0][1]) / (h[-1][0] - h[0][0]), 3)

    @property
    def out(self) -> Path:
        return self.run_dir / "run.mcap"

    def summaries(self) -> list[dict[str, Any]]:
        import json

        try:
            return json.loads((self.run_dir / "summaries.json").read_text())
        except (OSError, ValueError):
            return []

    def memory(self) -> dict[str, int]:
        return {c["label"]: c["hwm_kb"] for c in self.children}


def launch(
    scenario: Path, timing: str, outdir: Path, overrides: list[str], timeout: float
) -> LaunchRun:
    """``zentrack launch SCENARIO --<timing> --out DIR --quiet`` to completion (bounded)."""
    sets = [a for o in overrides for a in ("--set", o)]
    argv = zentrack_argv(
        "launch", str(scenario), f"--{timing}", "--out", str(outdir), "--quiet", *sets
    )
    t0 = time.monotonic()
    p = Proc("launch", argv, outdir.parent / (outdir.name + "-logs"), kind="launcher")
    watch = Descendants(p.pid)
    rc = p.wait(timeout)
    children = watch.stop()
    return LaunchRun(
        rc, argv, outdir, children, round(time.monotonic() - t0, 2), p.hwm_kb, watch.history, watch
    )


# ---------------------------------------------------------------------------------------------
# reading a log
# ---------------------------------------------------------------------------------------------


@dataclass
class Log:
    """What the benchmarks need from a run's MCAP: per channel the receive times (log_time,
    ns) and a few fields, plus the logger's metadata."""

    channels: dict[str, dict[str, np.ndarray]]
    metadata: dict[str, dict[str, str]]

    def logger_stats(self) -> dict[str, Any]:
        import json

        m = self.metadata.get("zentrack.logger", {})
        out = {}
        for k, v in m.items():
            try:
                out[k] = json.loads(v)
            except ValueError:
                out[k] = v
        return out

    def robots(self) -> list[str]:
        return sorted({k.split("/")[1] for k in self.channels if k.endswith("/pose")})

    def topic(self, robot: str, leaf: str) -> dict[str, np.ndarray] | None:
        for k, v in self.channels.items():
            parts = k.split("/")
            if len(parts) >= 3 and parts[1] == robot and "/".join(parts[2:]) == leaf:
                return v
        return None

    def cmd_topics(self, robot: str) -> dict[str, dict[str, np.ndarray]]:
        return {
            k.rsplit("/", 1)[1]: v
            for k, v in self.channels.items()
            if k.split("/")[1:3] == [robot, "cmd"]
        }


def read_log(path: Path) -> Log:
    from mcap.reader import make_reader

    cols: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    meta: dict[str, dict[str, str]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            c = cols[channel.topic]
            c["log_time"].append(message.log_time)
            try:
                d = msgpack.unpackb(message.data, raw=False)
            except Exception:
                continue
            c["seq"].append(d.get("seq", -1))
            c["stamp"].append(d.get("stamp", np.nan))
            c["pose_seq"].append(d.get("pose_seq", -1) if d.get("pose_seq") is not None else -1)
        for m in reader.iter_metadata():
            meta[m.name] = dict(m.metadata)
    channels = {k: {f: np.asarray(v) for f, v in c.items()} for k, c in cols.items()}
    for c in channels.values():
        order = np.argsort(c["log_time"], kind="stable")
        for f in c:
            c[f] = c[f][order]
    return Log(channels, meta)


def loop_metrics(log: Log, T: float, selected: dict[str, str] | None = None) -> dict[str, Any]:
    """Per-run timing from the log (all times are the logger's receive clock):

    - pose period jitter |Δt − T| and lateness against a drift-free schedule fitted to the
      first pose;
    - pose→cmd latency (the selected controller's Twist answering pose k, minus pose k);
    - late commands: the answer to pose k logged after pose k+1 (or missing);
    - skipped ticks: gaps in the pose seqs (the sim's Ticker skips a tick it is a period late
      for);
    - ``miss_events``: (robot, kind, seq, t0 s, t1 s) of each, wall clock, for attribution.
    """
    from bench._common import dist_stats

    jitter, late_sched, lat = [], [], []
    late_cmds = missing_cmds = poses = skipped = 0
    events: list[tuple[str, str, int, float, float]] = []
    span = []
    for robot in log.robots():
        pose = log.topic(robot, "pose")
        if pose is None or len(pose["log_time"]) < 2:
            continue
        t = pose["log_time"].astype(np.int64)
        seq = pose["seq"].astype(np.int64)
        poses += len(t)
        span.append((t[0], t[-1], seq[0], seq[-1]))
        d = np.diff(t) / 1e9
        dk = np.diff(seq)
        jitter.extend(np.abs(d - dk * T).tolist())
        sched = (t - t[0]) / 1e9 - (seq - seq[0]) * T
        late_sched.extend((sched - sched.min()).tolist())
        for i in np.nonzero(dk > 1)[0].tolist():
            skipped += int(dk[i] - 1)
            events.append((robot, "skipped", int(seq[i]), t[i] / 1e9, t[i + 1] / 1e9))
        cmds = log.cmd_topics(robot)
        name = (selected or {}).get(robot) or (sorted(cmds)[0] if cmds else None)
        if name is None:
            missing_cmds += len(t)
            continue
        c = cmds[name]
        ans = dict(zip(c["pose_seq"].tolist(), c["log_time"].tolist(), strict=True))
        nxt = dict(zip(seq[:-1].tolist(), t[1:].tolist(), strict=True))
        for s, tp in zip(seq.tolist(), t.tolist(), strict=True):
            ta = ans.get(s)
            t_next = nxt.get(s, tp + int(T * 1e9))
            if ta is None:
                missing_cmds += 1
                events.append((robot, "missing", s, tp / 1e9, t_next / 1e9))
                continue
            lat.append(ta - tp)
            if s in nxt and ta > nxt[s]:
                late_cmds += 1
                events.append((robot, "late", s, tp / 1e9, ta / 1e9))
    return {
        "poses": poses,
        "pose_period_jitter_us": dist_stats(jitter, 1e6, 1),
        "pose_lateness_vs_schedule_us": dist_stats(late_sched, 1e6, 1),
        "pose_to_cmd_us": dist_stats(lat, 1e-3, 1),
        "late_cmds": late_cmds,
        "missing_cmds": missing_cmds,
        "skipped_ticks": skipped,
        "miss_events": events,
        "spans": span,
    }


def attribute(
    events: list[tuple[str, str, int, float, float]],
    stalls: list[tuple[float, float]],
    T: float,
    span: tuple[float, float] | None = None,
) -> dict[str, Any]:
    """How many miss events coincide with a machine-wide stall seen by the stall monitor
    (within one period before the event's window)."""
    from bench._common import StallMonitor

    hit = [e for e in events if StallMonitor.overlaps(stalls, e[3] - T, e[4])]
    ticks = {(e[2]) for e in events}
    chance = None
    if span is not None and span[1] > span[0]:
        # the fraction of the run during which an event of window ≤ T would hit a stall
        iv = sorted((t - 2 * T, t + d + 0.005) for t, d in stalls)
        covered, cur = 0.0, None
        for a, b in iv:
            a, b = max(a, span[0]), min(b, span[1])
            if b <= a:
                continue
            if cur is None or a > cur[1]:
                if cur is not None:
                    covered += cur[1] - cur[0]
                cur = [a, b]
            else:
                cur[1] = max(cur[1], b)
        if cur is not None:
            covered += cur[1] - cur[0]
        chance = round(covered / (span[1] - span[0]), 3)
    return {
        "events": len(events),
        "coincide_with_stall": len(hit),
        "chance_coincidence": chance,
        "unexplained": len(events) - len(hit),
        "distinct_ticks": len(ticks),
        "stalls_seen": len(stalls),
        "worst_stall_ms": round(max((d for _, d in stalls), default=0.0) * 1e3, 1),
    }
