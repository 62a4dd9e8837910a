"""deploy/bytecode.py: every zentrack module byte-compiled where an install would put it."""

from __future__ import annotations

import importlib.util
import tomllib
from pathlib import Path

from zentrack.deploy.bytecode import ROOTS, compile_own, folders

REPO = Path(__file__).resolve().parent.parent


def test_roots_are_the_packages_with_a_folder_of_their_own() -> None:
    table = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert set(ROOTS) == set(table["tool"]["setuptools"]["package-dir"])
    assert len(folders()) == len(ROOTS)


def test_every_module_has_a_current_pyc_after_compile_own() -> None:
    assert compile_own.__wrapped__()
    sources = [p for d in folders() for p in Path(d).rglob("*.py")]
    assert len(sources) > 100  # every package's folder, subpackages included
    stale = []
    for src in sources:
        pyc = Path(importlib.util.cache_from_source(str(src)))
        # a .pyc's header: magic, flags, the source's mtime and size (PEP 552, unchecked hash off)
        head = pyc.read_bytes()[:16] if pyc.exists() else b""
        mtime = int.from_bytes(head[8:12], "little") if len(head) == 16 else -1
        if head[:4] != importlib.util.MAGIC_NUMBER or mtime != int(src.stat().st_mtime) & 0xFFFFFFFF:
            stale.append(str(src.relative_to(REPO)))
    assert not stale
