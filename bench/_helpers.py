"""Small processes the benchmarks start: ``python -m bench._helpers <role> …``.

Roles (each prints one ``BENCH_RESULT {json}`` line when it is done; bounded loops):

- ``pong``: bare Zenoh echo — every sample on ``--in`` is put back unchanged on ``--out``.
- ``ping``: bare Zenoh round trips with a payload of ``--size`` bytes (the size of an
  encoded Pose) against ``pong`` — back-to-back, or one per ``--period`` (with the wake-up
  experiments: ``--spin`` before each deadline, ``--poll`` receive, ``--cpu`` pinning).
- ``robot``: plays the robot against a zentrack controller process — publishes Pose
  (+ Reference with ``pose_seq``, unless ``--pose-only`` and a trajectory process answers) and
  waits for the Twist answering it; the hop latency is pose put → Twist received.
- ``ticker``: the components' drift-free :class:`Ticker` alone, at ``--period``.
- ``blast``: publishes valid Pose payloads on ``zentrack/b<i>/pose`` at ``--rate`` msg/s.
- ``count``: a bare subscriber on ``zentrack/**`` that only counts.

All sessions are built by :func:`zentrack.components.common.zenoh_config` from the same flags
the components take (client of the router, explicit endpoints, multicast scouting off).

Long functions (bench/ is outside tests/test_function_length.py's packages, but the reason is
owed): ``genlog`` writes one synthetic log in the order its records go into the file, and
``main`` is the one argument parser of every role; split, each piece would pass a dozen
locals along.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import sys
import threading
import time
from typing import Any

import msgpack
import zenoh

from zentrack.components.common import (
    Rejections,
    SeqPublisher,
    StopSignal,
    Ticker,
    add_common_args,
    decode_or_reject,
    open_session,
    zenoh_config,
)
from zentrack.config.scenario import add_set_flag
from zentrack.messages.wire import Keys, Pose, Reference, Twist, encode

RESULT_TAG = "BENCH_RESULT"
READY_TAG = "BENCH_READY"
#: ping --poll: after the busy-poll window, the channel is polled in naps of this (s)
POLL_NAP = 0.0002


def emit(result: dict[str, Any]) -> None:
    print(f"{RESULT_TAG} " + json.dumps(result), flush=True)


def stats_us(ns: list[int]) -> dict[str, Any]:
    from bench._common import dist_stats

    return dist_stats(ns, scale=1e-3, digits=1)


def sample_pose(k: int) -> Pose:
    """A Pose with realistic (non-round) numbers, so that its encoded size is the real one."""
    t = 0.1 * k
    return Pose(
        stamp=t,
        seq=k,
        x=math.cos(t) - 2.05,
        y=math.sin(t) - 1.0001,
        theta=0.1 + 1e-3 * k,
        v=0.4 + 1e-4 * k,
        w=0.25 - 1e-5 * k,
    )


def _pose_bytes(k: int) -> bytes:
    t = 0.1 * k
    return msgpack.packb(
        {
            "stamp": t,
            "seq": k,
            "x": math.cos(t) - 2.05,
            "y": math.sin(t) - 1.0001,
            "theta": 0.1 + 1e-3 * k,
            "v": 0.4 + 1e-4 * k,
            "w": 0.25 - 1e-5 * k,
        },
        use_bin_type=True,
    )


def pose_size() -> int:
    return len(encode(sample_pose(12345)))


def _common(ap: argparse.ArgumentParser) -> None:
    add_common_args(ap, robot=False)
    ap.add_argument("--n", type=int, default=5000, help="measured round trips")
    ap.add_argument("--warmup", type=int, default=500, help="round trips before measuring")
    ap.add_argument("--timeout", type=float, default=1.0, help="bound on one round trip (s)")
    ap.add_argument("--raw", action="store_true", help="also emit every latency (ns)")
    ap.add_argument(
        "--period",
        type=float,
        default=0.0,
        help="one round trip per PERIOD s on a drift-free schedule (0: back-to-back)",
    )
    ap.add_argument(
        "--spin",
        type=float,
        default=0.0,
        help="with --period: sleep until SPIN s before each deadline, then busy-wait to it",
    )
    ap.add_argument(
        "--cpu",
        default=None,
        help="pin the process (every thread) to these CPUs, e.g. 0 or 0,1 (os.sched_setaffinity)",
    )


def _pin(cpus: str | None) -> None:
    """Pin this process before its session opens (Zenoh's threads inherit the mask)."""
    if cpus:
        os.sched_setaffinity(0, {int(c) for c in cpus.split(",")})


class Pace:
    """One round trip per ``period`` s on the monotonic clock, due at start + i·period (a late
    round goes at once; the schedule does not drift).  It sleeps on an Event as the
    components' :class:`Ticker` does, and with ``spin`` > 0 wakes ``spin`` s early and
    busy-waits the rest on the clock (holding the GIL: the answer's thread needs it only after
    the put; CPython hands it over after ``sys.getswitchinterval()``, 5 ms, anyway)."""

    def __init__(self, period: float, spin: float) -> None:
        self.period = period
        self.spin = spin
        self.start: float | None = None
        self._ev = threading.Event()  # never set: the sleep Ticker does

    def __call__(self, i: int) -> None:
        if self.period <= 0:
            return
        if self.start is None:
            self.start = time.monotonic()
        due = self.start + i * self.period
        left = due - self.spin - time.monotonic()
        if left > 0:
            self._ev.wait(left)
        while time.monotonic() < due:  # no sleep(0): that naps (timer slack) and the CPU idles
            pass


# ---------------------------------------------------------------------------------------------
# bare ping-pong
# ---------------------------------------------------------------------------------------------


def pong(args: argparse.Namespace) -> int:
    _pin(args.cpu)
    stop = StopSignal()
    n = [0]
    with open_session(zenoh_config(args)) as s:
        pub = s.declare_publisher(args.out, congestion_control=zenoh.CongestionControl.BLOCK)

        held: dict[bytes, bytes] = {}

        def cb(sample: zenoh.Sample) -> None:
            b = sample.payload.to_bytes()
            n[0] += 1
            if not args.pairs:
                pub.put(b)
                return
            # two samples per round (as Pose + Reference); answer both after the second
            first = held.pop(b[:8], None)
            if first is None:
                held[b[:8]] = b
                return
            pub.put(first)
            pub.put(b)

        sub = s.declare_subscriber(args.inp, cb)
        token = s.liveliness().declare_token(args.inp.rstrip("/") + "_pong_alive")
        print(READY_TAG, flush=True)
        stop.wait(args.max_seconds)
        token.undeclare()
        sub.undeclare()
    emit({"echoed": n[0]})
    return 0


def _await_first(send_probe, ev: threading.Event, budget: float = 30.0, wait=None) -> float:
    """Probe until the first answer arrives (routes are up); returns the seconds it took."""
    wait = wait or ev.wait
    t0 = time.monotonic()
    while time.monotonic() - t0 < budget:
        ev.clear()
        send_probe()
        if wait(0.2):
            return time.monotonic() - t0
    raise SystemExit("no answer within 30 s: is the peer process up?")


def ping(args: argparse.Namespace) -> int:
    _pin(args.cpu)
    size = args.size
    ev = threading.Event()
    got: list[int] = [-1, 0]
    with open_session(zenoh_config(args)) as s:
        pub = s.declare_publisher(args.out, congestion_control=zenoh.CongestionControl.BLOCK)

        seen: dict[int, int] = {}

        def cb(sample: zenoh.Sample) -> None:
            t = time.perf_counter_ns()
            b = sample.payload.to_bytes()
            i = int.from_bytes(b[:8], "little", signed=True)
            if args.pairs:
                seen[i] = seen.get(i, 0) + 1
                if seen[i] < 2:
                    return
                del seen[i]
            got[0] = i
            got[1] = t
            ev.set()

        if args.poll > 0:
            # the main thread takes the answer off Zenoh's channel itself (no callback thread
            # to wake): try_recv in a loop for args.poll s after the put, then in 0.2 ms naps
            fifo = s.declare_subscriber(args.inp, zenoh.handlers.FifoChannel(64))

            def drain() -> bool:
                smp = fifo.try_recv()
                while smp is not None:
                    cb(smp)
                    smp = fifo.try_recv()
                return ev.is_set()

            def wait(timeout: float) -> bool:
                t0 = time.monotonic()
                spin_until, end = t0 + args.poll, t0 + timeout
                while not drain():
                    now = time.monotonic()
                    if now >= end:
                        return False
                    if now >= spin_until:
                        time.sleep(POLL_NAP)
                return True

            sub = fifo
        else:
            sub = s.declare_subscriber(args.inp, cb)
            wait = ev.wait
        base = bytes(range(256)) * (size // 256 + 1)

        size2 = args.size2

        def send(i: int) -> None:
            head = i.to_bytes(8, "little", signed=True)
            pub.put(head + base[: size - 8])
            if args.pairs:
                pub.put(head + base[: size2 - 8])

        setup = _await_first(lambda: send(-2), ev, wait=wait)
        rt = _round_trips(
            args.warmup + args.n, send, ev, got, args.timeout, args.warmup, 0,
            pace=Pace(args.period, args.spin), wait=wait,
        )  # fmt: skip
        sub.undeclare()
    emit(
        {
            "role": "bare ping",
            "pairs": args.pairs,
            "payload_bytes": size,
            "setup_s": round(setup, 3),
            **_rt_fields(rt, args),
            "poll_s": args.poll,
        }
    )
    return 0


# ---------------------------------------------------------------------------------------------
# the robot's side of the zentrack hop
# ---------------------------------------------------------------------------------------------


def robot(args: argparse.Namespace) -> int:
    _pin(args.cpu)
    keys = Keys(args.robot, args.prefix)
    ev = threading.Event()
    got: list[int] = [-1, 0]
    import logging

    rej = Rejections(logging.getLogger("bench.robot"))
    sizes: dict[str, int] = {}
    with open_session(zenoh_config(args)) as s:
        pose_pub = SeqPublisher(s, keys.pose)
        ref_pub = SeqPublisher(s, keys.reference)
        key = keys.cmd(args.controller)

        def cb(sample: zenoh.Sample) -> None:
            t = time.perf_counter_ns()
            tw = decode_or_reject(Twist, sample, rej)  # what the sim does with a command
            if tw is None:
                return
            got[0] = tw.pose_seq
            got[1] = t
            if tw.pose_seq == want[0]:
                ev.set()

        want = [0]
        sub = s.declare_subscriber(key, cb)
        seq = [0]

        def send_seq(k: int) -> None:
            want[0] = k
            pose = sample_pose(k)
            pose_pub.put(pose)
            if not args.pose_only:
                ref_pub.put(
                    Reference(
                        stamp=pose.stamp,
                        seq=k,
                        t=pose.stamp,
                        x=1.0,
                        y=0.5,
                        vx=-0.2,
                        vy=0.25,
                        theta=0.9,
                        v=0.25,
                        w=0.251,
                        shape="circle",
                        pose_seq=k,
                    )
                )

        def send_probe() -> None:
            send_seq(seq[0])
            seq[0] += 1

        setup = _await_first(send_probe, ev)
        off = seq[0] + 1
        sizes["pose"] = len(encode(sample_pose(off)))

        def send(i: int) -> None:
            send_seq(off + i)

        rt = _round_trips(
            args.warmup + args.n, send, ev, got, args.timeout, args.warmup, off,
            pace=Pace(args.period, args.spin),
        )  # fmt: skip
        sub.undeclare()
        pose_pub.undeclare()
        ref_pub.undeclare()
    emit(
        {
            "role": "zentrack robot",
            "pose_only": args.pose_only,
            "payload_bytes": sizes["pose"],
            "setup_s": round(setup, 3),
            **_rt_fields(rt, args),
            "rejected": rej.total,
        }
    )
    return 0


def _round_trips(
    n_total: int,
    send,
    ev: threading.Event,
    got: list,
    timeout: float,
    warmup: int,
    off: int,
    pace=None,
    wait=None,
) -> tuple[list[int], int, float, float | None]:
    """``pace(i - warmup)`` (wait for the measured round's slot), ``send(i)``, then ``wait(timeout)``
    (default ``ev.wait``) for the answer to ``off + i``; a late answer is never counted for
    the next round.  Returns (latencies ns, timeouts, wall s and CPU s of this process — every
    thread, from /proc/self/stat — over the measured part)."""
    from bench._common import proc_cpu_s

    wait = wait or ev.wait
    lat: list[int] = []
    timeouts = 0
    t_begin = time.perf_counter()
    cpu0 = proc_cpu_s(os.getpid())
    for i in range(n_total):
        if i == warmup:
            t_begin = time.perf_counter()
            cpu0 = proc_cpu_s(os.getpid())
        if pace is not None and i >= warmup:  # the warm-up runs back-to-back
            pace(i - warmup)
        ev.clear()
        t0 = time.perf_counter_ns()
        send(i)
        if not wait(timeout) or got[0] != off + i:
            timeouts += 1
            continue
        if i >= warmup:
            lat.append(got[1] - t0)
    wall = time.perf_counter() - t_begin
    cpu1 = proc_cpu_s(os.getpid())
    cpu = None if cpu0 is None or cpu1 is None else cpu1 - cpu0
    return lat, timeouts, wall, cpu


def _rt_fields(rt: tuple[list[int], int, float, float | None], args: argparse.Namespace) -> dict:
    """The result fields every round-trip role reports."""
    lat, timeouts, wall, cpu = rt
    return {
        "timeouts": timeouts,
        "wall_s": round(wall, 3),
        "latency_us": stats_us(lat),
        "round_trips_per_s": round(len(lat) / wall, 1) if wall else None,
        "period_s": args.period,
        "spin_s": args.spin,
        "cpu": args.cpu,
        "cpu_s": None if cpu is None else round(cpu, 3),
        "cores": None if cpu is None or not wall else round(cpu / wall, 4),
        **({"raw_ns": lat} if args.raw else {}),
    }


# ---------------------------------------------------------------------------------------------
# ticker
# ---------------------------------------------------------------------------------------------


def ticker(args: argparse.Namespace) -> int:
    from bench._common import dist_stats

    stop = threading.Event()
    n = max(2, round(args.duration / args.period))
    tk = Ticker(args.period, stop)
    wake: list[float] = []
    miss_at: list[tuple[float, int]] = []
    while len(wake) < n:
        before = tk.missed
        k = tk.wait_next()
        if k is None:
            break
        wake.append(time.monotonic())
        if tk.missed > before:
            miss_at.append((time.time(), tk.missed - before))
    periods = [b - a for a, b in itertools.pairwise(wake)]
    jitter = [abs(p - args.period) for p in periods]
    emit(
        {
            "role": "ticker",
            "period_s": args.period,
            "ticks": len(wake),
            "missed": tk.missed,
            "miss_at": miss_at,
            "lateness_us": dist_stats(tk.lateness, 1e6, 1),
            "period_jitter_us": dist_stats(jitter, 1e6, 1),
            "period_us": dist_stats(periods, 1e6, 1),
        }
    )
    return 0


def stalls(args: argparse.Namespace) -> int:
    """Sleep ``--sleep`` s in a loop (on one CPU unless ``--cpu -1``); report every oversleep
    > ``--min-ms`` as (wall-clock start s, excess s).  Ends after ``--duration`` or SIGINT."""
    import os

    if args.cpu >= 0:
        os.sched_setaffinity(0, {args.cpu})
    stop = StopSignal()
    print(READY_TAG, flush=True)
    out = []
    n = 0
    t_end = time.time() + args.duration
    while time.time() < t_end and not stop.is_set():
        t = time.time()
        time.sleep(args.sleep)
        d = time.time() - t - args.sleep
        n += 1
        if d * 1e3 > args.min_ms:
            out.append((t, d))
    emit({"role": "stalls", "cpu": args.cpu, "sleeps": n, "stalls": out})
    return 0


def simulate(args: argparse.Namespace) -> int:
    """The in-process run (``zentrack simulate``'s core), timed without interpreter start-up."""
    from zentrack.config.scenario import load_scenario
    from zentrack.deploy.experiments.simulate_cmd import simulate_scenario

    sc = load_scenario(args.scenario, args.overrides)
    best = math.inf
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        simulate_scenario(sc)
        best = min(best, time.perf_counter() - t0)
    ticks = round(sc.duration / sc.T) + 1
    emit(
        {
            "role": "simulate",
            "robots": len(sc.robots),
            "ticks_per_robot": ticks,
            "duration_s": sc.duration,
            "best_wall_s": round(best, 4),
            "repeat": args.repeat,
            "speed_x_per_robot_serial": round(sc.duration * len(sc.robots) / best, 1),
            "speed_x_scenario": round(sc.duration / best, 1),
        }
    )
    return 0


def writer(args: argparse.Namespace) -> int:
    """The logger's writer alone: ``McapLog.write`` of ``--n`` Pose payloads on 10 keys."""
    import tempfile

    from zentrack.messages.logfile import McapLog

    payloads = [(f"zentrack/b{j % 10}/pose", _pose_bytes(j // 10)) for j in range(args.n)]
    with tempfile.TemporaryDirectory() as d:
        log = McapLog(f"{d}/w.mcap")
        t0 = time.perf_counter()
        now = time.time_ns()
        for i, (k, p) in enumerate(payloads):
            log.write(now + i, k, p)
            log.maybe_flush()
        log.close()
        wall = time.perf_counter() - t0
    emit(
        {
            "role": "writer",
            "n": args.n,
            "wall_s": round(wall, 3),
            "rate": round(args.n / wall, 1),
            "us_per_msg": round(1e6 * wall / args.n, 2),
        }
    )
    return 0


def genlog(args: argparse.Namespace) -> int:
    """A log equivalent to a lockstep run, written by the logger's writer (:class:`McapLog`)
    from the in-process simulation: per tick and robot Pose, Reference, ControllerState, Twist,
    Applied (with ``pose_seq``) in the order a lockstep run logs them, robots interleaved,
    payloads encoded by the wire codec, plus start/done Events and the run metadata."""
    from zentrack.config.scenario import load_scenario, scenario_to_dict
    from zentrack.deploy.experiments.simulate_cmd import simulate_one
    from zentrack.messages.logfile import McapLog, run_metadata
    from zentrack.messages.wire import Applied, ControllerState, Event, Keys

    t_begin = time.perf_counter()
    sc = load_scenario(args.scenario, args.overrides)
    results = [simulate_one(sc, r) for r in sc.robots]
    t_sim = time.perf_counter() - t_begin
    meta = {
        "scenario": scenario_to_dict(sc),
        "timing": "lockstep",
        "generated_by": "bench._helpers genlog (McapLog writer, in-process simulation)",
    }
    log = McapLog(
        args.out,
        prefix=sc.prefix,
        metadata=run_metadata(sc.prefix, "logger", json.dumps(meta, sort_keys=True)),
        flush_interval=None,
    )
    n = len(results[0].t)
    ns = time.time_ns()
    step_ns = 1_000_000  # 1 ms of "wall" per tick
    count = 0
    keys = [Keys(r.name, sc.prefix) for r in sc.robots]
    seqs = {}

    def put(t_ns: int, key: str, msg: Any) -> None:
        nonlocal count
        log.write(t_ns, key, encode(msg))
        count += 1

    def nxt(key: str) -> int:
        s = seqs.get(key, 0)
        seqs[key] = s + 1
        return s

    for k_r, r in enumerate(sc.robots):
        put(
            ns + k_r,
            keys[k_r].event,
            Event(
                stamp=0.0,
                seq=nxt(keys[k_r].event),
                kind="start",
                detail="lockstep",
                source=f"sim/{r.name}",
            ),
        )
    for k in range(n):
        base = ns + k * step_ns
        for i, (res, r) in enumerate(zip(results, sc.robots, strict=True)):
            ky = keys[i]
            tk = float(res.t[k])
            p = res.pose
            put(
                base + 10 * i,
                ky.pose,
                Pose(
                    stamp=tk,
                    seq=k,
                    x=float(p["x"][k]),
                    y=float(p["y"][k]),
                    theta=float(p["theta"][k]),
                    v=float(p["v"][k]),
                    w=float(p["w"][k]),
                ),
            )
            f = res.ref
            put(
                base + 10 * i + 1,
                ky.reference,
                Reference(
                    stamp=tk,
                    seq=k,
                    t=float(f["t"][k]),
                    x=float(f["x"][k]),
                    y=float(f["y"][k]),
                    vx=float(f["vx"][k]),
                    vy=float(f["vy"][k]),
                    theta=float(f["theta"][k]),
                    v=float(f["v"][k]),
                    w=float(f["w"][k]),
                    shape=res.trajectory,
                    pose_seq=k,
                ),
            )
            for c in r.controllers:
                cm = res.cmd[c.name]
                extra = {
                    ek: float(ev[k])
                    for ek, ev in res.extra[c.name].items()
                    if math.isfinite(float(ev[k]))
                }
                put(
                    base + 10 * i + 2,
                    ky.state(c.name),
                    ControllerState(
                        stamp=tk,
                        seq=k,
                        controller=c.name,
                        ex=float(cm["ex"][k]),
                        ey=float(cm["ey"][k]),
                        kx=float(cm["kx"][k]),
                        ky=float(cm["ky"][k]),
                        law=c.law,
                        pose_seq=k,
                        extra=extra,
                    ),
                )
                put(
                    base + 10 * i + 3,
                    ky.cmd(c.name),
                    Twist(
                        stamp=tk,
                        seq=k,
                        v=float(cm["v"][k]),
                        w=float(cm["w"][k]),
                        controller=c.name,
                        pose_seq=k,
                    ),
                )
            a = res.applied
            put(
                base + 10 * i + 4,
                ky.applied,
                Applied(
                    stamp=tk,
                    seq=k,
                    v=float(a["v"][k]),
                    w=float(a["w"][k]),
                    controller=res.source[k],
                    saturated=bool(a["sat_v"][k] or a["sat_w"][k]),
                    pose_seq=k,
                    selected=res.selected[k],
                    sat_v=bool(a["sat_v"][k]),
                    sat_w=bool(a["sat_w"][k]),
                ),
            )
    end = ns + n * step_ns
    for i, r in enumerate(sc.robots):
        put(
            end + i,
            keys[i].event,
            Event(
                stamp=float(results[i].t[-1]),
                seq=nxt(keys[i].event),
                kind="done",
                detail=f"{n} ticks",
                source=f"sim/{r.name}",
            ),
        )
    log.close({"received": count, "dropped": 0, "generated": True})
    emit(
        {
            "role": "genlog",
            "robots": len(sc.robots),
            "ticks": n,
            "messages": count,
            "simulate_s": round(t_sim, 2),
            "total_s": round(time.perf_counter() - t_begin, 2),
        }
    )
    return 0


def rawread(args: argparse.Namespace) -> int:
    """Iterate every message of an MCAP file with the mcap reader (optionally msgpack-decode)."""
    from mcap.reader import make_reader

    t0 = time.perf_counter()
    n = 0
    nbytes = 0
    with open(args.file, "rb") as f:
        reader = make_reader(f)
        for _s, _c, m in reader.iter_messages(log_time_order=False):
            n += 1
            nbytes += len(m.data)
            if args.unpack:
                msgpack.unpackb(m.data, raw=False)
    wall = time.perf_counter() - t0
    emit(
        {
            "role": "rawread",
            "unpack": args.unpack,
            "messages": n,
            "bytes": nbytes,
            "in_process_s": round(wall, 3),
        }
    )
    return 0


def readlog(args: argparse.Namespace) -> int:
    """zentrack.analysis.log.read_log (strict decode of every message) and to_result, timed."""
    from zentrack.analysis.align import to_result
    from zentrack.analysis.log import read_log

    t0 = time.perf_counter()
    log = read_log(args.file)
    t1 = time.perf_counter()
    for robot in log.robots:
        to_result(log, robot)
    t2 = time.perf_counter()
    emit(
        {
            "role": "readlog",
            "read_log_s": round(t1 - t0, 3),
            "to_result_s": round(t2 - t1, 3),
            "channels": len(log.channels),
        }
    )
    return 0


def _legacy_wire() -> Any | None:
    """tests/legacy_wire.py (the v1 dataclass codec, kept as the test oracle), or None."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "tests" / "legacy_wire.py"
    if not path.is_file():
        return None
    spec = importlib.util.spec_from_file_location("legacy_wire", path)
    if spec is None or spec.loader is None:
        return None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["legacy_wire"] = mod  # its dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def codec(args: argparse.Namespace) -> int:
    """µs per encode/decode of each message type (best of 5 × ``--n``): the wire codec
    (``zentrack.messages.wire``), next to the v1 dataclass codec of tests/legacy_wire.py
    (``*_v1_us``; left out when that file is missing) on the same bytes."""
    import timeit

    from zentrack.messages import wire

    v1 = _legacy_wire()
    msgs = {
        "Pose": sample_pose(7),
        "Reference": Reference(
            stamp=1.0,
            seq=5,
            t=1.0,
            x=1.0,
            y=0.5,
            vx=-0.2,
            vy=0.25,
            theta=0.9,
            v=0.25,
            w=0.251,
            shape="circle",
            pose_seq=5,
        ),
        "Twist": Twist(stamp=1.0, seq=3, v=0.1, w=0.2, controller="fixed", pose_seq=5),
        "ControllerState": wire.ControllerState(
            stamp=1.0,
            seq=3,
            controller="mit",
            ex=0.1,
            ey=0.2,
            kx=0.1,
            ky=0.1,
            law="mit",
            pose_seq=5,
            extra={"xm": 0.5, "ym": 0.4},
        ),
        "Applied": wire.Applied(
            stamp=1.0,
            seq=1,
            v=0.3,
            w=0.1,
            controller="fixed",
            saturated=False,
            pose_seq=5,
            selected="fixed",
            sat_v=False,
            sat_w=False,
        ),
    }

    def us(f: Any) -> float:
        return round(min(timeit.repeat(f, number=args.n, repeat=5)) / args.n * 1e6, 2)

    out = {}
    for name, m in msgs.items():
        b = wire.encode(m)
        cls = type(m)
        r: dict[str, Any] = {
            "bytes": len(b),
            "encode_us": us(lambda m=m: wire.encode(m)),
            "decode_us": us(lambda b=b, c=cls: wire.decode(c, b)),
        }
        if v1 is not None:
            c1 = v1.MESSAGE_TYPES[cls.KIND]
            m1 = v1.decode(c1, b)  # the same message as a v1 dataclass
            r["encode_v1_us"] = us(lambda m1=m1: v1.encode(m1))
            r["decode_v1_us"] = us(lambda b=b, c1=c1: v1.decode(c1, b))
        r["msgpack_unpackb_us"] = us(lambda b=b: msgpack.unpackb(b))
        out[name] = r
    emit(
        {
            "role": "codec",
            "v1_codec": "tests/legacy_wire.py" if v1 is not None else None,
            "per_message": out,
        }
    )
    return 0


# ---------------------------------------------------------------------------------------------
# publisher load and a bare counting subscriber
# ---------------------------------------------------------------------------------------------


def blast(args: argparse.Namespace) -> int:
    with open_session(zenoh_config(args)) as s:
        if args.wait_token:
            present = threading.Event()
            ls = s.liveliness().declare_subscriber(
                args.wait_token, lambda _s: present.set(), history=True
            )
            if not present.wait(30):
                raise SystemExit(f"no liveliness token {args.wait_token} within 30 s")
            ls.undeclare()
        pubs = [
            s.declare_publisher(
                f"{args.prefix}/b{i}/pose", congestion_control=zenoh.CongestionControl.BLOCK
            )
            for i in range(args.keys)
        ]
        total = int(args.rate * args.duration) if args.rate > 0 else args.count
        nk = args.keys
        # pre-encoded valid Poses, seq = the key's own counter (the logger checks seq gaps):
        # the load is the transport, not the codec
        payloads = [_pose_bytes(j // nk) for j in range(total)]
        sent = 0
        t0 = time.perf_counter()
        while sent < total:
            if args.rate > 0:
                due = min(total, int((time.perf_counter() - t0) * args.rate) + 1)
                if due <= sent:
                    time.sleep(max(0.0, min(0.001, sent / args.rate - (time.perf_counter() - t0))))
                    continue
            else:
                due = min(total, sent + 1000)
            while sent < due:
                pubs[sent % nk].put(payloads[sent])
                sent += 1
        wall = time.perf_counter() - t0
        # a put under BLOCK congestion control returns once the sample is queued; closing the
        # session at once can discard what a slow receiver has not taken yet
        time.sleep(args.linger)
        for p in pubs:
            p.undeclare()
    emit(
        {
            "role": "blast",
            "sent": sent,
            "wall_s": round(wall, 4),
            "offered_rate": args.rate,
            "achieved_rate": round(sent / wall, 1),
            "keys": args.keys,
        }
    )
    return 0


def count(args: argparse.Namespace) -> int:
    stop = StopSignal()
    c = [0, 0, 0]  # n, first ns, last ns

    def cb(sample: zenoh.Sample) -> None:
        t = time.perf_counter_ns()
        if c[0] == 0:
            c[1] = t
        c[0] += 1
        c[2] = t

    with open_session(zenoh_config(args)) as s:
        sub = s.declare_subscriber(args.key or f"{args.prefix}/**", cb)
        token = s.liveliness().declare_token(f"{args.prefix}/@run/alive/bench/counter")
        print(READY_TAG, flush=True)
        t_end = time.monotonic() + args.max_seconds
        while not stop.wait(0.5) and time.monotonic() < t_end:
            print(f"BENCH_PROGRESS {c[0]}", flush=True)  # lets the parent see it settle
        token.undeclare()
        sub.undeclare()
    span = (c[2] - c[1]) / 1e9
    emit(
        {
            "role": "count",
            "received": c[0],
            "span_s": round(span, 4),
            "rate": round(c[0] / span, 1) if span > 0 else None,
        }
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench._helpers")
    sub = ap.add_subparsers(dest="role", required=True)
    p = sub.add_parser("pong")
    add_common_args(p, robot=False)
    p.add_argument("--in", dest="inp", default="bench/ping")
    p.add_argument("--out", default="bench/pong")
    p.add_argument("--max-seconds", type=float, default=600.0)
    p.add_argument("--pairs", action="store_true", help="answer two samples with two")
    p.add_argument("--cpu", default=None, help="pin to these CPUs (as ping's --cpu)")
    p = sub.add_parser("ping")
    _common(p)
    p.add_argument("--in", dest="inp", default="bench/pong")
    p.add_argument("--out", default="bench/ping")
    p.add_argument("--size", type=int, default=pose_size())
    p.add_argument(
        "--pairs",
        action="store_true",
        help="two samples per round each way (the shape of the zentrack hop)",
    )
    p.add_argument("--size2", type=int, default=138, help="size of the second (--pairs)")
    p.add_argument(
        "--poll",
        type=float,
        default=0.0,
        help="receive by busy-polling a FIFO channel for POLL s after each put (0: callback)",
    )
    p = sub.add_parser("robot")
    _common(p)
    p.add_argument("--robot", default="bench")
    p.add_argument("--controller", default="fixed")
    p.add_argument(
        "--pose-only",
        action="store_true",
        help="publish only Pose (a trajectory process answers with the Reference)",
    )
    p = sub.add_parser("ticker")
    p.add_argument("--period", type=float, default=0.1)
    p.add_argument("--duration", type=float, default=60.0)
    p = sub.add_parser("stalls")
    p.add_argument("--cpu", type=int, default=0)
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--sleep", type=float, default=0.002)
    p.add_argument("--min-ms", type=float, default=5.0)
    p = sub.add_parser("simulate")
    p.add_argument("scenario")
    add_set_flag(p)
    p.add_argument("--repeat", type=int, default=3)
    p = sub.add_parser("writer")
    p.add_argument("--n", type=int, default=200_000)
    p = sub.add_parser("codec")
    p.add_argument("--n", type=int, default=20000)
    p = sub.add_parser("genlog")
    p.add_argument("scenario")
    add_set_flag(p)
    p.add_argument("--out", required=True)
    p = sub.add_parser("rawread")
    p.add_argument("file")
    p.add_argument("--unpack", action="store_true")
    p = sub.add_parser("readlog")
    p.add_argument("file")
    p = sub.add_parser("blast")
    add_common_args(p, robot=False)
    p.add_argument("--rate", type=float, default=1000.0, help="msg/s (0: as fast as possible)")
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--count", type=int, default=200_000, help="messages when --rate 0")
    p.add_argument("--keys", type=int, default=10)
    p.add_argument("--wait-token", default=None)
    p.add_argument(
        "--linger",
        type=float,
        default=5.0,
        help="seconds to keep the session open after the last put",
    )
    p = sub.add_parser("count")
    add_common_args(p, robot=False)
    p.add_argument("--key", default=None, help="key expression (default <prefix>/**)")
    p.add_argument("--max-seconds", type=float, default=600.0)
    args = ap.parse_args(argv)
    return {
        "pong": pong,
        "ping": ping,
        "robot": robot,
        "ticker": ticker,
        "stalls": stalls,
        "simulate": simulate,
        "writer": writer,
        "genlog": genlog,
        "codec": codec,
        "rawread": rawread,
        "readlog": readlog,
        "blast": blast,
        "count": count,
    }[args.role](args)


if __name__ == "__main__":
    sys.exit(main())
