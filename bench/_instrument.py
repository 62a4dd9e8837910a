"""Instrumentation for ``bench hop_profile``: ``python -m bench._instrument controller --
<zentrack controller flags>`` runs the unchanged ``zentrack controller`` main with every
subscriber callback timed (µs per key, printed as ``BENCH_RESULT`` at exit) — the Python time
of a hop inside the component.  (This module was ``bench/_variants.py``, the home of the
experiments behind the hot-path fixes; those are in the real code now or were withdrawn, see
docs/performance.md.)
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


def main(argv: list[str]) -> int:
    if not argv or argv[0] != "controller":
        raise SystemExit(
            "usage: python -m bench._instrument controller -- <zentrack controller flags>"
        )
    rest = argv[1:]
    if rest and rest[0] == "--":
        rest = rest[1:]
    from zentrack.components import common, controller

    install_callback_timer(common)  # the session the controller's nodes are served on
    return controller.main(rest)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
