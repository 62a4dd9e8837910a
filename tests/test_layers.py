"""The floors of the architecture, as import contracts (pyproject.toml ``[tool.importlinter]``)
checked by import-linter on the source as it is, laid out as one ``zentrack/`` tree (conftest's
``package_tree``: import-linter's graph, grimp, walks one folder per top-level package)."""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")


def lint(tree: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    return subprocess.run([str(LINT), "--no-cache", "pyproject.toml"], cwd=tree, env=env,
                          capture_output=True, text=True, timeout=120)  # fmt: skip


@pytest.fixture(scope="module")
def tree(package_tree: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """conftest's ``package_tree`` with the contracts beside it."""
    if not LINT.exists():
        pytest.skip(f"import-linter is not installed ({LINT}): pip install -e '.[test]'")
    dest = shutil.copytree(package_tree, tmp_path_factory.mktemp("graph") / "tree")
    shutil.copy(ROOT / "pyproject.toml", dest / "pyproject.toml")
    return dest


def test_the_import_contracts_hold(tree: Path) -> None:
    r = lint(tree)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "0 broken" in r.stdout and "Analyzed" in r.stdout, r.stdout[-2000:]


@pytest.mark.parametrize(
    ("where", "line", "broken"),
    [
        ("control/laws.py", "import zenoh", "the control core is pure"),
        ("messages/wire.py", "import zentrack.components.node", "floors"),
        ("config/scenario.py", "import zentrack.components.sim", "floors"),
        ("components/backend.py", "import zentrack.components.sim", "no import cycle"),
    ],
)
def test_a_forbidden_import_breaks_a_contract(
    tree: Path, tmp_path: Path, where: str, line: str, broken: str
) -> None:
    """The contracts can fail: one import added where a floor forbids it breaks the one named."""
    bad = shutil.copytree(tree, tmp_path / "bad")
    f = bad / "zentrack" / where
    f.write_text(f.read_text() + f"\n{line}  # added by the test\n")
    r = lint(bad)
    assert r.returncode != 0, r.stdout[-2000:]
    assert any(broken in ln and "BROKEN" in ln for ln in r.stdout.splitlines()), r.stdout[-2000:]


def test_bench_does_not_import_the_tests():
    """bench/ loads tests/netlab.py by path (a shared lab, not a dependency on pytest)."""
    for path in sorted((ROOT / "bench").rglob("*.py")):
        tree = ast.parse(path.read_text())
        mods = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        mods |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert not any(m.split(".")[0] in ("tests", "pytest", "conftest") for m in mods), path


def function_level_imports(path: Path) -> list[int]:
    """Lines of imports of zentrack modules inside a function with no comment saying why (on
    the statement or the line above): such an import hides a dependency from the module's top."""
    src = path.read_text(encoding="utf-8")
    lines = src.splitlines()
    bare = []
    for fn in ast.walk(ast.parse(src)):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for s in ast.walk(fn):
            if isinstance(s, ast.ImportFrom):
                mods = [s.module or ""]
            elif isinstance(s, ast.Import):
                mods = [a.name for a in s.names]
            else:
                continue
            if not any(m.split(".")[0] == "zentrack" for m in mods):
                continue
            said = "#" in " ".join(lines[s.lineno - 1 : s.end_lineno]) or (
                s.lineno > 1 and lines[s.lineno - 2].strip().startswith("#")
            )
            if not said:
                bare.append(s.lineno)
    return bare


def test_a_function_level_import_says_why(tmp_path: Path) -> None:
    """Imports of zentrack modules are at the top; one inside a function says why (an optional
    or heavy library only when it runs, start-up time, a cycle it would make)."""
    f = tmp_path / "m.py"
    f.write_text(
        "def a():\n    from zentrack.control import laws\n"
        "def b():\n    # mujoco only when it runs\n    from zentrack.physics import mujoco_plant\n"
        "def c():\n    import json\n"
    )
    assert function_level_imports(f) == [2]  # the check itself can fail
    with open(ROOT / "pyproject.toml", "rb") as fh:
        dirs = tomllib.load(fh)["tool"]["setuptools"]["package-dir"].values()
    bare = {
        f"{path.relative_to(ROOT).as_posix()}:{n}"
        for d in dirs
        for path in sorted((ROOT / d).rglob("*.py"))
        for n in function_level_imports(path)
    }
    assert not bare, f"function-level imports of zentrack modules without a reason: {sorted(bare)}"
