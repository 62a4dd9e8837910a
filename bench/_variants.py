"""Measured experiments for the hot-path fixes proposed in docs/performance.md — run *without*
editing the components: ``python -m bench._variants controller [--cmd-first] [--time-callbacks]
-- <zentrack controller flags>`` starts the unchanged ``zentrack controller`` main with

- ``--cmd-first``: the controller's ControllerState put deferred until just after the Twist
  put of the same answer (the command leaves first; the state follows).
- ``--time-callbacks``: time spent inside each subscriber callback (reported at exit).
"""

from __future__ import annotations

import sys
from typing import Any


def install_callback_timer(module: Any) -> None:
    """Wrap every subscriber callback ``module`` declares through ``open_session``: µs spent per
    key (printed as ``BENCH_RESULT`` at exit) — the Python time of a hop inside the component."""
    import atexit
    import contextlib
    import json
    import time

    spent: dict[str, list[int]] = {}
    orig_open = module.open_session

    class Proxy:
        def __init__(self, session: Any) -> None:
            self._s = session

        def __getattr__(self, name: str) -> Any:
            return getattr(self._s, name)

        def declare_subscriber(self, key: Any, handler: Any = None, *a: Any, **kw: Any) -> Any:
            if callable(handler):
                inner = handler
                acc = spent.setdefault(str(key), [])

                def timed(sample: Any) -> None:
                    t0 = time.perf_counter_ns()
                    try:
                        inner(sample)
                    finally:
                        acc.append(time.perf_counter_ns() - t0)

                handler = timed
            return self._s.declare_subscriber(key, handler, *a, **kw)

    @contextlib.contextmanager
    def open_session(conf: Any) -> Any:
        with orig_open(conf) as s:
            yield Proxy(s)

    module.open_session = open_session

    def report() -> None:
        from bench._common import dist_stats

        out = {k: dist_stats(v, 1e-3, 1) for k, v in spent.items() if v}
        print(
            "BENCH_RESULT " + json.dumps({"role": "callback_timer", "per_key_us": out}), flush=True
        )

    atexit.register(report)


def install_cmd_first(controller_module: Any) -> None:
    base = controller_module.SeqPublisher
    pending: list[Any] = []

    class Deferred(base):  # type: ignore[misc, valid-type]
        def put(self, msg: Any) -> None:
            if "/state/" in self.key:
                pending.append((super().put, msg))
                self.seq = msg.seq + 1  # next_seq() must advance as before
                return
            super().put(msg)
            while pending:
                put, m = pending.pop(0)
                put(m)

    controller_module.SeqPublisher = Deferred


def main(argv: list[str]) -> int:
    if not argv or argv[0] != "controller":
        raise SystemExit(
            "usage: python -m bench._variants controller [--cmd-first] [--time-callbacks] "
            "-- <controller flags>"
        )
    argv = argv[1:]
    sep = argv.index("--") if "--" in argv else len(argv)
    opts, rest = argv[:sep], argv[sep + 1 :]
    unknown = [o for o in opts if o not in ("--cmd-first", "--time-callbacks")]
    if unknown:
        raise SystemExit(f"bench._variants controller: unknown option(s) {unknown}")
    from zentrack.components import controller

    if "--cmd-first" in opts:
        install_cmd_first(controller)
    if "--time-callbacks" in opts:
        install_callback_timer(controller)
    return controller.main(rest)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
