"""Static types, checked by mypy: strict on the wire contract and the control core
(``messages/``, ``control/``), the default checks on the whole package.

The package's folders are mapped onto ``zentrack.*`` by setuptools' ``package-dir``, which mypy
cannot follow, so the test checks ``-p zentrack`` on the same mapping laid out as one tree in a
temporary folder (conftest's ``package_tree``) (with the repository's ``[tool.mypy]``).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tree(package_tree: Path) -> Path:
    """The package laid out as one tree (conftest's ``package_tree``)."""
    return package_tree


def mypy(tree: Path, *args: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml")]
    cmd += ["--cache-dir", str(tree / ".mypy_cache"), *args]
    return subprocess.run(cmd, cwd=tree, capture_output=True, text=True, timeout=600)


def test_core_and_wire_contract_are_strictly_typed(tree: Path) -> None:
    res = mypy(tree, "--strict", "-p", "zentrack.messages", "-p", "zentrack.control")
    assert res.returncode == 0, res.stdout + res.stderr


def test_the_package_type_checks(tree: Path) -> None:
    res = mypy(tree, "-p", "zentrack")
    assert res.returncode == 0, res.stdout + res.stderr
    n = int(re.search(r"in (\d+) source files", res.stdout).group(1))  # type: ignore[union-attr]
    assert n >= 50, f"mypy saw only {n} files: {res.stdout}"
