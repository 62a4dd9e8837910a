"""``zentrack certify [--paths circle,lemniscate,lissajous] [--duration S] [--out REPORT.json] [--port P]
-- CMD…``: the conformance kit.  Starts a controller command (any executable speaking the wire
contract), waits for its liveliness token, then plays robot and trajectory generator in
lockstep — the plant, trajectory and safety layer of the pure core, in this process — and
prints a pass/fail table per path × check (docs/certify.md).

The harness opens its own Zenoh router session on a free loopback port (``--port``), scouting
off; the controller connects to it.  Placeholders in CMD (in any argument, also inside
``sh -c '…'``):

- ``{endpoint}`` — ``tcp/127.0.0.1:P``;
- ``{robots}`` — every run's robot name, comma-separated: ONE process serves them all, each
  robot with its own state (zentrack's ``--robot r1,r2,…``);
- ``{robot}`` — one robot: the command is started once PER RUN (7 per path), each process
  serving one robot;
- ``{prefix}`` — the key prefix (``zentrack``).

Without any placeholder the zentrack component flags are appended:
``--connect {endpoint} --robot {robots} --prefix {prefix} --timing lockstep``.  The same
values are in the environment: ``ZENTRACK_ENDPOINT``, ``ZENTRACK_PREFIX``, ``ZENTRACK_ROBOTS``
(and ``ZENTRACK_ROBOT`` with ``{robot}``).

Exit status: 0 every check passed, 1 one failed or was not judged (its runs not driven: the
controller had exited), 2 usage or harness error (the command could
not be started, never became alive, the port was taken).

Why one file of ~670 lines: the command line, the controller's processes, the harness's Zenoh
session and the lockstep driver are one imperative shell around one loop; everything that can
be pure (the scenarios, the malformed inputs, every check and the report) is in
``analysis/certify.py``.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import shlex
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

from zentrack.analysis import certify as ck
from zentrack.components.common import free_port, zenoh_config
from zentrack.control import supervisor as sup
from zentrack.control.kinematics import T_DEFAULT, BasePose
from zentrack.control.laws import RefIn
from zentrack.control.limits import LimitParams
from zentrack.control.plant import plant_init
from zentrack.control.robot import RobotState, end_tick, start_tick
from zentrack.control.spec import RobotSpec, initial_pose, n_ticks
from zentrack.control.trajectories import default_trajectory, sample, shapes
from zentrack.deploy.launch.supervise import escalate, kill_groups, signal_group, spawn, steps_of
from zentrack.messages.build import pose_message, reference_message
from zentrack.messages.wire import (
    DEFAULT_PREFIX,
    TOPIC_CMD,
    Keys,
    Twist,
    WireError,
    alive_all,
    decode,
    encode,
    every_robot,
    parse_alive,
    robot_of,
)
from zentrack.options import Parser, add_json_out_alias, add_out, out_or_alias

PLACEHOLDERS = ("{endpoint}", "{robots}", "{robot}", "{prefix}")
#: a run stops waiting after this many ticks in a row without an answer (the rest unanswered)
ABORT_AFTER = 3
#: SIGINT → SIGTERM → SIGKILL, seconds between
STOP_GRACE = 5.0


class HarnessError(Exception):
    """The harness could not certify (exit 2): not a verdict on the controller."""


# ---------------------------------------------------------------------------------------------
# the command line
# ---------------------------------------------------------------------------------------------


def parse(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    ap = Parser(
        prog="zentrack certify",
        description="Conformance kit: drive a controller command through lockstep runs and "
        "check\ndeterminism, latency, robustness, limits and invariance.  Placeholders in CMD:"
        "\n{endpoint} {robots} {robot} {prefix}.  Details: docs/certify.md.",
        usage="zentrack certify [options] -- CMD [ARG …]",
        epilog="examples:\n  zentrack certify --out report.json -- zentrack controller --law "
        "fixed --robot {robots} -e {endpoint}\n  zentrack certify --paths circle --duration 4 "
        "-- python my_law.py {endpoint}",
    )
    ap.add_argument(
        "--paths", default="circle,lemniscate,lissajous", help="comma-separated trajectories"
    )
    ap.add_argument("--duration", type=float, default=10.0, help="robot time per run (s)")
    add_out(ap, "REPORT.json", "write the JSON report here")
    add_json_out_alias(ap)  # the old --json OUT
    ap.add_argument("--port", type=int, default=None, help="the harness router's port on 127.0.0.1 (default: a free one)")
    ap.add_argument(
        "--latency-bound",
        type=float,
        default=T_DEFAULT,
        metavar="S",
        help="latency passes when p99 ≤ S (default: the period T = %(default)g s)",
    )
    ap.add_argument(
        "--tick-timeout",
        type=float,
        default=2.0,
        metavar="S",
        help="wait at most S for a tick's answer (the sim's lockstep_timeout; default %(default)g)",
    )
    ap.add_argument(
        "--start-timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="wait at most S for the controller's liveliness tokens (default %(default)g)",
    )
    ap.add_argument("--rtol", type=float, default=ck.RTOL, help="invariance: relative tolerance")
    ap.add_argument("--atol", type=float, default=ck.ATOL, help="invariance: absolute tolerance")
    ap.add_argument(
        "--strict-rotation",
        action="store_true",
        help="the 33° rotation fails like the other invariances (default: informative)",
    )
    ap.add_argument("--log", default=None, metavar="FILE", help="the controller's output")
    if "--" not in argv:
        if {"-h", "--help"} & set(argv):
            ap.parse_args(["--help"])  # the help, exit 0
        ap.error("the controller command goes after --")
    i = argv.index("--")
    args = ap.parse_args(argv[:i])
    args.out = out_or_alias(args, ap.prog)
    cmd = argv[i + 1 :]
    if not cmd:
        ap.error("no controller command after --")
    args.paths = [p.strip() for p in args.paths.split(",") if p.strip()]
    known = shapes()
    bad = [p for p in args.paths if p not in known]
    if bad or not args.paths:
        ap.error(f"--paths: unknown {bad or 'none given'}; one of {sorted(known)}")
    if len(set(args.paths)) != len(args.paths):
        ap.error("--paths: a path named twice")
    for name in ("duration", "latency_bound", "tick_timeout", "start_timeout"):
        if not getattr(args, name) > 0:
            ap.error(f"--{name.replace('_', '-')}: must be > 0")
    if not (args.rtol >= 0 and args.atol >= 0):
        ap.error("--rtol/--atol: must be >= 0")
    text = " ".join(cmd)
    if "{robot}" in text and "{robots}" in text:
        ap.error("CMD: use {robot} (a process per run) or {robots} (one process), not both")
    return args, cmd


def expand(cmd: list[str], values: dict[str, str]) -> list[str]:
    """CMD with its placeholders replaced (plain substitution, no other brace is touched)."""
    out = []
    for a in cmd:
        for name, v in values.items():
            a = a.replace("{" + name + "}", v)
        out.append(a)
    return out


def plan_commands(
    cmd: list[str], endpoint: str, prefix: str, robots: list[str]
) -> list[tuple[list[str], list[str]]]:
    """(argv, robots it serves) of every process to start."""
    values = {"endpoint": endpoint, "prefix": prefix, "robots": ",".join(robots)}
    text = " ".join(cmd)
    if "{robot}" in text:
        return [(expand(cmd, {**values, "robot": r}), [r]) for r in robots]
    if not any(p in text for p in PLACEHOLDERS):
        cmd = [*cmd, "--connect", "{endpoint}", "--robot", "{robots}", "--prefix", "{prefix}"]
        cmd += ["--timing", "lockstep"]
    return [(expand(cmd, values), list(robots))]


# ---------------------------------------------------------------------------------------------
# the controller's processes
# ---------------------------------------------------------------------------------------------


@dataclass
class Child:
    argv: list[str]
    robots: list[str]
    proc: subprocess.Popen[bytes]
    exited: threading.Event = field(default_factory=threading.Event)
    #: the last bytes of its stderr (kept always, whether or not there is a ``--log``)
    tail: bytes = b""
    #: set once its stderr reached end of file (every writer closed it)
    drained: threading.Event = field(default_factory=threading.Event)
    #: which run it exited in, when it exited while a run was driven
    crashed_in: str | None = None

    @property
    def rc(self) -> int | None:
        return self.proc.poll()


def start_child(
    argv: list[str], robots: list[str], env: dict[str, str], out: IO[bytes], notify: Any
) -> Child:
    try:  # its own group (stopped with everything it started), SIGTERM if certify dies
        proc = spawn(argv, stdout=out, stderr=subprocess.PIPE, env=env)
    except OSError as e:
        raise HarnessError(f"cannot start {shlex.join(argv)}: {e}") from None
    child = Child(argv, robots, proc)

    def reap() -> None:
        proc.wait()
        child.exited.set()
        notify()

    def pump() -> None:
        """stderr → the output file (all of it), and the child's bounded tail."""
        assert proc.stderr is not None
        fd, out_fd = proc.stderr.fileno(), out.fileno()
        try:
            while chunk := os.read(fd, 65536):
                view = memoryview(chunk)
                while view:  # unbuffered, at the file's shared offset (as the stdout)
                    view = view[os.write(out_fd, view) :]
                child.tail = (child.tail + chunk)[-ck.TAIL_BYTES :]
        except OSError:
            pass  # the output file went away: the tail is kept up to here
        finally:
            proc.stderr.close()
            child.drained.set()

    threading.Thread(target=reap, name=f"certify-reap-{proc.pid}", daemon=True).start()
    threading.Thread(target=pump, name=f"certify-stderr-{proc.pid}", daemon=True).start()
    return child


def stop_children(children: list[Child]) -> None:
    """SIGINT each process group, then SIGTERM, then SIGKILL, waiting on exits
    (deploy/launch/supervise.py's escalation)."""

    def wait(live: list[Child], grace: float) -> None:
        deadline = time.monotonic() + grace
        for c in live:
            c.exited.wait(max(0.0, deadline - time.monotonic()))

    escalate(
        lambda: [c for c in children if c.rc is None],
        lambda c, sig: signal_group(c.proc.pid, sig),
        wait,
        steps_of(STOP_GRACE),
    )
    # a group outlives its leader when the command backgrounds its controller (``sh -c
    # 'ctrl &'``) or the leader died first: nothing of any group may stay behind
    kill_groups([c.proc.pid for c in children])
    # their stderr read to the end (a process that left the group may still hold it: bounded)
    deadline = time.monotonic() + STOP_GRACE
    for c in children:
        c.drained.wait(max(0.0, deadline - time.monotonic()))


# ---------------------------------------------------------------------------------------------
# the harness: one Zenoh router session, the answers, the runs
# ---------------------------------------------------------------------------------------------


@dataclass
class Live:
    """One run's robot while it is driven: its record and which tick is open."""

    rec: ck.RunRecord
    put_at: dict[int, float] = field(default_factory=dict)
    open_tick: int | None = None
    #: ticks whose answer the robot's strict decoder would refuse (not applied: a timeout)
    refused: set[int] = field(default_factory=set)


class Harness:
    def __init__(self, session: Any, prefix: str) -> None:
        self.session = session
        self.prefix = prefix
        self.cond = threading.Condition()
        self.live: dict[str, Live] = {}
        self.intruders: dict[str, str] = {}  # intruder robot -> the robust run's robot
        self.names: dict[str, set[str]] = {}  # robot -> controller names alive
        self.unknown = 0
        self._subs = [
            session.declare_subscriber(every_robot(prefix, TOPIC_CMD, "*"), self._on_cmd),
            session.liveliness().declare_subscriber(
                alive_all(prefix), self._on_token, history=True
            ),
        ]

    def notify(self) -> None:
        with self.cond:
            self.cond.notify_all()

    # ---- callbacks (Zenoh's threads) ----------------------------------------------------

    def _on_token(self, sample: Any) -> None:
        try:
            ak = parse_alive(str(sample.key_expr), self.prefix)
        except WireError:
            return
        if ak.robot is None or ak.component != "controller":
            return
        import zenoh

        with self.cond:
            names = self.names.setdefault(ak.robot, set())
            if sample.kind == zenoh.SampleKind.PUT:
                names.add(ak.name)
            else:
                names.discard(ak.name)
            self.cond.notify_all()

    def _on_cmd(self, sample: Any) -> None:
        now = time.monotonic()
        robot = robot_of(str(sample.key_expr), self.prefix)
        payload = sample.payload.to_bytes()
        with self.cond:
            if robot in self.intruders:
                self.live[self.intruders[robot]].rec.stray += 1
                self.cond.notify_all()
                return
            lv = self.live.get(robot)
            if lv is None:
                self.unknown += 1
                return
            got = classify(payload)
            rec = lv.rec
            if got is None:
                rec.invalid += 1
            else:
                k, v, w, valid = got
                if not (math.isfinite(v) and math.isfinite(w)):
                    rec.nonfinite += 1
                elif not valid:
                    rec.invalid += 1
                if k not in lv.put_at:
                    rec.stray += 1
                elif rec.cmds[k] is not None:
                    rec.duplicates += 1
                elif lv.open_tick != k:
                    rec.late += 1
                else:
                    rec.cmds[k] = (v, w)
                    rec.latency.append(now - lv.put_at[k])
                    if not valid:
                        lv.refused.add(k)
            self.cond.notify_all()

    # ---- readiness ------------------------------------------------------------------------

    def wait_alive(
        self, robots: list[str], children: list[Child], timeout: float
    ) -> dict[str, str]:
        """robot -> the controller name of its token, once every robot has one."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                missing = [r for r in robots if not self.names.get(r)]
                if not missing:
                    return {r: sorted(self.names[r])[0] for r in robots}
                dead = [c for c in children if c.exited.is_set()]
                if dead:
                    c = dead[0]
                    raise HarnessError(
                        f"{shlex.join(c.argv)} exited with {c.rc} before its liveliness token "
                        f"(<prefix>/<robot>/alive/controller/<name>) for {missing[:3]}"
                    )
                left = deadline - time.monotonic()
                if left <= 0:
                    raise HarnessError(
                        f"no controller token within {timeout:g} s for {len(missing)} robots "
                        f"(e.g. {self.prefix}/{missing[0]}/alive/controller/<name>)"
                    )
                self.cond.wait(left)

    # ---- one run --------------------------------------------------------------------------

    def drive(
        self,
        kind: ck.RunKind,
        rec: ck.RunRecord,
        spec: RobotSpec,
        name: str,
        child: Child,
        T: float,
        timeout: float,
    ) -> None:
        """Robot + trajectory in lockstep for one run: tick k's reference, then its pose;
        wait for the answer (or ``timeout``); the supervisor decides; the plant moves."""
        keys, tf = Keys(rec.robot, self.prefix), kind.transform
        intruder = Keys(ck.intruder_robot(rec.path), self.prefix)
        lv = Live(rec)
        rec.cmds = [None] * rec.ticks
        if child.exited.is_set():  # nothing to drive: its rows are not judged
            where = f"in {child.crashed_in}" if child.crashed_in else "between runs"
            rec.after_crash = f"the controller exited (rc {child.rc}) {where}"
            return
        with self.cond:
            self.live[rec.robot] = lv
            if kind.robust:
                self.intruders[intruder.robot] = rec.robot
        import zenoh

        block = zenoh.CongestionControl.BLOCK  # as the components' publishers: never dropped
        pose_pub = self.session.declare_publisher(keys.pose, congestion_control=block)
        ref_pub = self.session.declare_publisher(keys.reference, congestion_control=block)
        p0 = initial_pose(spec)
        x0, y0, th0 = tf.pose(p0.x, p0.y, p0.theta)
        rs = RobotState(plant_init(spec.plant, BasePose(x0, y0, th0), 0), sup.init(name))
        misses = 0
        sent: list[ck.Sent] = []  # since the last answer: a crash's candidates
        last_answered: int | None = None
        try:
            for k in range(rec.ticks):
                rs, p, _ = start_tick(spec, rs)
                assert p is not None  # the ideal plant has no drop-outs
                rec.poses.append(p)
                stamp = k * T + tf.dt
                r = tf.ref(RefIn.from_sample(sample(spec.trajectory, k * T)))
                pose = pose_message(p, stamp, k)
                ref = reference_message(r, stamp, k, spec.trajectory.shape, k)
                if kind.robust:
                    for bad, key, payload in ck.bad_inputs(keys, intruder, k, pose, ref):
                        sent.append(ck.Sent(bad, k, key))
                        self.session.put(key, payload)
                        rec.bad_sent += 1
                sent.append(ck.Sent("reference", k, keys.reference))
                ref_pub.put(encode(ref))
                with self.cond:
                    lv.open_tick = k
                    lv.put_at[k] = time.monotonic()
                sent.append(ck.Sent("pose", k, keys.pose))
                pose_pub.put(encode(pose))
                cmd = self.answer(rec, lv, child, k, timeout)
                if cmd is not None:
                    sent, last_answered = [], k
                sv = rs.sv
                if cmd is not None and k not in lv.refused:
                    sv = sup.on_cmd(sv, name, cmd[0], cmd[1], k, stamp)
                    misses = 0
                else:
                    misses += 1
                rs, _dec = end_tick(spec, replace(rs, sv=sv), k, T)
                if cmd is None and (child.exited.is_set() or misses >= ABORT_AFTER):
                    if child.exited.is_set():
                        rec.aborted = f"the controller exited ({child.rc}) at tick {k}"
                        rec.crash = ck.Crash(child.rc, k, last_answered, sent[-ck.SENT_KEPT :])
                        child.crashed_in = f"{rec.path}/{rec.run} at tick {k}"
                    else:
                        first = k - misses + 1
                        rec.aborted = f"no answer to {misses} ticks in a row (from tick {first})"
                    break
        finally:
            pose_pub.undeclare()
            ref_pub.undeclare()

    def answer(
        self, rec: ck.RunRecord, lv: Live, child: Child, k: int, timeout: float
    ) -> ck.Cmd | None:
        """The controller's answer to tick k, waited for up to ``timeout`` (None: none came,
        or the controller exited); the tick is closed."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while rec.cmds[k] is None and not child.exited.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self.cond.wait(left)
            lv.open_tick = None
            return rec.cmds[k]

    def close(self) -> None:
        for s in self._subs:
            with contextlib.suppress(Exception):
                s.undeclare()


def classify(payload: bytes) -> tuple[int, float, float, bool] | None:
    """(pose_seq, v, ω, valid) of a command: valid when the strict Twist decoder takes it;
    otherwise read leniently (so a NaN command is seen as one), None when even that fails."""
    try:
        t = decode(Twist, payload)
        return t.pose_seq, t.v, t.w, True
    except WireError:
        pass
    import msgpack

    try:
        d = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:  # any malformed payload: not a command
        return None
    if not isinstance(d, dict):
        return None
    k, v, w = d.get("pose_seq"), d.get("v"), d.get("w")
    if not isinstance(k, int) or isinstance(k, bool):
        return None
    if not isinstance(v, int | float) or not isinstance(w, int | float):
        return None
    if isinstance(v, bool) or isinstance(w, bool):
        return None
    return k, float(v), float(w), False


# ---------------------------------------------------------------------------------------------
# main
# ---------------------------------------------------------------------------------------------


def open_router(port: int) -> Any:
    import zenoh


    ns = argparse.Namespace(
        zenoh_config=None,
        mode="router",
        connect=[],
        listen=[f"tcp/127.0.0.1:{port}"],
        scouting=False,
    )
    try:
        return zenoh.open(zenoh_config(ns))
    except Exception as e:  # the port is taken, …
        raise HarnessError(f"cannot open the harness's router on port {port}: {e}") from None


@dataclass
class Certification:
    """One certification's harness side: the runs, their robots, the processes to start and,
    once driven, the records, the controller names and the phases' times."""

    args: argparse.Namespace
    cmd: list[str]
    endpoint: str
    T: float = T_DEFAULT
    prefix: str = DEFAULT_PREFIX
    runs: list[tuple[str, ck.RunKind]] = field(default_factory=list)
    robots: list[str] = field(default_factory=list)
    children: list[Child] = field(default_factory=list)
    records: dict[tuple[str, str], ck.RunRecord] = field(default_factory=dict)
    names: dict[str, str] = field(default_factory=dict)
    #: start, ready, runs done, stop asked, stopped (time.monotonic())
    times: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.runs = [(path, kind) for path in self.args.paths for kind in ck.RUNS]
        self.robots = [ck.run_robot(path, kind.name) for path, kind in self.runs]

    @property
    def ticks(self) -> int:
        return n_ticks(self.args.duration, self.T)

    def serving(self) -> dict[str, Child]:
        """robot -> the process serving it."""
        return {r: c for c in self.children for r in c.robots}

    def start(self, out: IO[bytes], harness: Harness) -> None:
        """The controller's processes, one per entry of :func:`plan_commands`."""
        plan = plan_commands(self.cmd, self.endpoint, self.prefix, self.robots)
        env = {**os.environ, "ZENTRACK_ENDPOINT": self.endpoint, "ZENTRACK_PREFIX": self.prefix,
               "ZENTRACK_ROBOTS": ",".join(self.robots)}  # fmt: skip
        for argv, served in plan:
            one = {"ZENTRACK_ROBOT": served[0]} if len(plan) > 1 else {}
            self.children.append(start_child(argv, served, {**env, **one}, out, harness.notify))

    def drive(self, harness: Harness) -> None:
        """Wait for every robot's controller token, then drive each run in turn."""
        self.names = harness.wait_alive(self.robots, self.children, self.args.start_timeout)
        self.times["ready"] = time.monotonic()
        of = self.serving()
        for (path, kind), robot in zip(self.runs, self.robots, strict=True):
            spec = RobotSpec(name=robot, trajectory=default_trajectory(path))
            rec = self.records[path, kind.name] = ck.RunRecord(path, kind.name, robot, self.ticks)
            harness.drive(kind, rec, spec, self.names[robot], of[robot], self.T,
                          self.args.tick_timeout)  # fmt: skip
        self.times["runs"] = time.monotonic()

    def checks(self) -> list[ck.Check]:
        a, limits = self.args, LimitParams()
        out: list[ck.Check] = []
        for path in a.paths:
            by_run = {run: rec for (p, run), rec in self.records.items() if p == path}
            out += ck.path_checks(path, by_run, a.latency_bound, limits, a.rtol, a.atol,
                                  a.strict_rotation)  # fmt: skip
        of = self.serving()
        for rec in self.records.values():
            if rec.crash is not None:
                rec.crash.stderr = ck.tail_lines(of[rec.robot].tail)
        return out

    def print_report(self, checks: list[ck.Check]) -> None:
        t, n = self.times, len(self.children)
        controllers = sorted(set(self.names.values()))
        print(
            f"certify: {shlex.join(self.cmd)} — controller {', '.join(controllers)}; "
            f"{len(self.args.paths)} paths × {len(ck.RUNS)} runs × {self.ticks} ticks; "
            f"{n} process{'es' if n != 1 else ''} "
            f"(ready {t['ready'] - t['start']:.2f} s, runs {t['runs'] - t['ready']:.2f} s, "
            f"stopped {t['end'] - t['stop']:.2f} s)"
        )
        print(ck.render(checks))
        crashes = ck.crash_report(self.records.values())
        if crashes:
            print(crashes)
        print(ck.verdict_line(checks))

    def report(self, checks: list[ck.Check], unknown: int, rc: int) -> dict[str, Any]:
        """The JSON report (``--out``)."""
        a = self.args
        processes = [{"argv": c.argv, "robots": len(c.robots), "rc": c.rc,
                      "stderr_tail": ck.tail_lines(c.tail)} for c in self.children]  # fmt: skip
        return ck.report(
            checks, self.records.values(), version=1, command=self.cmd, processes=processes,
            controllers=sorted(set(self.names.values())), paths=a.paths, duration=a.duration,
            T=self.T, ticks=self.ticks, tolerance={"rtol": a.rtol, "atol": a.atol},
            latency_bound=a.latency_bound, tick_timeout=a.tick_timeout,
            strict_rotation=a.strict_rotation, runs_what={k.name: k.what for k in ck.RUNS},
            unknown_answers=unknown, exit=rc,
        )  # fmt: skip


def certify(args: argparse.Namespace, cmd: list[str], out: IO[bytes]) -> int:
    port = args.port or free_port()
    cs = Certification(args, cmd, f"tcp/127.0.0.1:{port}")
    session = open_router(port)
    try:
        harness = Harness(session, cs.prefix)
    except Exception:
        session.close()  # a declare failed: the router session must not stay open
        raise
    cs.times["start"] = time.monotonic()
    try:
        cs.start(out, harness)
        cs.drive(harness)
    finally:
        cs.times["stop"] = time.monotonic()
        stop_children(cs.children)
        harness.close()
        with contextlib.suppress(Exception):
            session.close()
        cs.times["end"] = time.monotonic()
    checks = cs.checks()
    rc = ck.exit_status(checks)
    cs.print_report(checks)
    if args.out:
        Path(args.out).write_text(ck.dumps(cs.report(checks, harness.unknown, rc)))
    return rc


def _terminate(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)  # unwinds through certify's finally: children stopped


def main(argv: list[str] | None = None) -> int:
    args, cmd = parse(list(sys.argv[1:] if argv is None else argv))
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
    log_path = Path(args.log) if args.log else None
    with contextlib.ExitStack() as stack:
        out: IO[bytes]
        if log_path is not None:
            out = stack.enter_context(log_path.open("wb"))
        else:
            out = stack.enter_context(tempfile.TemporaryFile())
        try:
            return certify(args, cmd, out)
        except KeyboardInterrupt:  # the children were stopped on the way out
            print("zentrack certify: interrupted", file=sys.stderr)
            return 130
        except HarnessError as e:
            print(f"zentrack certify: {e}", file=sys.stderr)
            out.flush()
            out.seek(0)
            tail = out.read()[-3000:].decode(errors="replace")
            if tail.strip():
                print("--- the controller's output (last lines) ---\n" + tail, file=sys.stderr)
            return 2


if __name__ == "__main__":
    sys.exit(main())
