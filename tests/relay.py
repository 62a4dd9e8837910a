"""A userspace TCP relay the across-hosts tests put between two routers: added delay and
jitter each way, and stalls (everything held, then released), controlled by the test.

This kernel has no netem qdisc, so link faults other than a cut come from here.

``python tests/relay.py LISTEN_PORT TARGET_HOST:PORT CONTROL_SOCKET [--lifetime S] [--seed N]``

- listens on 127.0.0.1:LISTEN_PORT (inside the namespace it is started in), and for each
  connection dials TARGET; bytes read in either direction at time t are written at
  ``max(previous release, t + delay + U(-jitter, +jitter))`` (so the stream stays in order);
- a stall holds every byte until it is released, then writes them in order;
- control: a UNIX stream socket at CONTROL_SOCKET (the file system is shared across network
  namespaces); one command per line, answered with one JSON line: ``delay MS JITTER_MS``,
  ``stall``, ``release``, ``stats``, ``quit``;
- prints ``READY`` once listening; every loop is bounded (``--lifetime``, default 300 s).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import socket
import sys
import threading
import time
from collections import deque


class Link:
    """Shared shaping state of every direction."""

    def __init__(self, seed: int) -> None:
        self.cond = threading.Condition()
        self.delay = 0.0
        self.jitter = 0.0
        self.stalled = False
        self.rng = random.Random(seed)
        self.forwarded = 0
        self.chunks = 0
        self.stop = threading.Event()

    def release_time(self, t: float, last: float) -> float:
        with self.cond:
            d = self.delay + (self.rng.uniform(-self.jitter, self.jitter) if self.jitter else 0.0)
        return max(last, t + max(0.0, d))


def pump(link: Link, src: socket.socket, dst: socket.socket, deadline: float) -> None:
    """src → dst through a delay queue (a reader thread and this writer)."""
    q: deque[tuple[float, bytes]] = deque()
    cond = threading.Condition()
    done = threading.Event()

    def read() -> None:
        last = 0.0
        try:
            while not link.stop.is_set() and time.monotonic() < deadline:
                data = src.recv(65536)
                if not data:
                    break
                last = link.release_time(time.monotonic(), last)
                with cond:
                    q.append((last, data))
                    cond.notify()
        except OSError:
            pass
        done.set()
        with cond:
            cond.notify()

    threading.Thread(target=read, daemon=True).start()
    try:
        while time.monotonic() < deadline and not link.stop.is_set():
            with cond:
                while not q and not done.is_set():
                    cond.wait(0.2)
                if not q and done.is_set():
                    break
                due, data = q[0]
            with link.cond:
                stalled = link.stalled
            now = time.monotonic()
            if stalled or due > now:
                time.sleep(min(0.05, max(0.0, due - now)) if not stalled else 0.01)
                continue
            with cond:
                q.popleft()
            dst.sendall(data)
            with link.cond:
                link.forwarded += len(data)
                link.chunks += 1
    except OSError:
        pass
    finally:
        for s in (src, dst):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)


def control_socket(path: str) -> socket.socket:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    srv.bind(path)
    srv.listen(4)
    srv.settimeout(0.2)
    return srv


def control(link: Link, srv: socket.socket, deadline: float) -> None:
    while time.monotonic() < deadline and not link.stop.is_set():
        try:
            conn, _ = srv.accept()
        except TimeoutError:
            continue
        with conn, conn.makefile("rw") as f:
            for line in f:
                words = line.split()
                with link.cond:
                    if words[:1] == ["delay"]:
                        link.delay, link.jitter = float(words[1]) / 1e3, float(words[2]) / 1e3
                    elif words[:1] == ["stall"]:
                        link.stalled = True
                    elif words[:1] == ["release"]:
                        link.stalled = False
                    elif words[:1] == ["quit"]:
                        link.stop.set()
                    state = {
                        "delay_ms": link.delay * 1e3,
                        "jitter_ms": link.jitter * 1e3,
                        "stalled": link.stalled,
                        "forwarded": link.forwarded,
                        "chunks": link.chunks,
                    }
                f.write(json.dumps(state) + "\n")
                f.flush()
    srv.close()


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("port", type=int)
    ap.add_argument("target")
    ap.add_argument("control")
    ap.add_argument("--lifetime", type=float, default=300.0)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    host, port = a.target.rsplit(":", 1)
    deadline = time.monotonic() + a.lifetime
    link = Link(a.seed)
    ctl = control_socket(a.control)  # bound before READY: the test may talk to it at once
    threading.Thread(target=control, args=(link, ctl, deadline), daemon=True).start()
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", a.port))
    srv.listen(8)
    srv.settimeout(0.2)
    print("READY", flush=True)
    while time.monotonic() < deadline and not link.stop.is_set():
        try:
            inner, _ = srv.accept()
        except TimeoutError:
            continue
        try:
            outer = socket.create_connection((host, int(port)), timeout=5)
        except OSError:
            inner.close()
            continue
        for s in (inner, outer):
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            s.settimeout(None)
        for src, dst in ((inner, outer), (outer, inner)):
            threading.Thread(target=pump, args=(link, src, dst, deadline), daemon=True).start()
    srv.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
