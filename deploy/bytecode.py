"""zentrack's own modules byte-compiled once, before a command starts processes that import them.

A regular ``pip install`` byte-compiles a package at install time; an editable one
(``pip install -e .``, the README's) does not, and leaves it to each interpreter's first
import.  Where ``PYTHONDONTWRITEBYTECODE`` is set (this machine, most Docker images) no
interpreter ever writes them, so every child process of a run recompiled zentrack's ~130
modules: ~0.08 s of CPU per process start here, ~a fifth of a lockstep test subset's CPU
(docs/performance.md, "Start-up").  :func:`compile_own` writes them where
an install would (``__pycache__`` beside each source), with the standard library's
``compileall``: when they are current it only compares times (~5 ms), and a folder this user
cannot write is left alone (each process then compiles in memory, as before).
"""

from __future__ import annotations

import compileall
import functools
import importlib.util
import os

#: zentrack's packages that have a folder of their own (pyproject.toml's package-dir; every
#: other package is a subfolder of one of these)
ROOTS = (
    "zentrack",
    "zentrack.messages",
    "zentrack.control",
    "zentrack.physics",
    "zentrack.components",
    "zentrack.analysis",
    "zentrack.deploy",
)


def folders() -> list[str]:
    """The folders of :data:`ROOTS`, as this install has them."""
    out = []
    for name in ROOTS:
        spec = importlib.util.find_spec(name)
        out += list(spec.submodule_search_locations or ()) if spec else []
    return out


@functools.cache
def compile_own() -> bool:
    """Byte-compile every zentrack module whose ``.pyc`` is missing or older than its source,
    once per process.  True when every writable folder compiled cleanly."""
    ok = True
    for d in folders():
        if os.access(d, os.W_OK):
            ok = bool(compileall.compile_dir(d, quiet=2)) and ok
    return ok


__all__ = ["ROOTS", "compile_own", "folders"]
