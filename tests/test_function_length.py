"""No function or method in the package runs over 80 lines without a reason at its top.

The package is the folders ``pyproject.toml`` maps onto ``zentrack.*`` in
``[tool.setuptools.package-dir]`` (not ``tests/`` or ``bench/``). A function's length is
``end_lineno - lineno + 1`` of its ``def`` (decorators excluded). A function may run longer when
the first paragraph of its docstring (before the first blank line) holds a line starting with
``Long because:`` followed by the reason, e.g.::

    def table() -> list[Row]:
        \"\"\"The registry of every metric, one row per metric.
        Long because: one flat table reads better than one split by an arbitrary row.
        \"\"\"

``PENDING`` lists the functions still over the limit in files other engineers are reshaping
(issue 25); each entry says why it is left, and an entry that is no longer needed fails the test
so the list only shrinks.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIMIT = 80
MARKER = "Long because:"

RESHAPING = "being reshaped in issue 25 (h25b/h25c)"
# "path::Qualified.name" -> why it is still over LIMIT
PENDING: dict[str, str] = {}


def package_folders() -> list[Path]:
    with open(ROOT / "pyproject.toml", "rb") as f:
        dirs = tomllib.load(f)["tool"]["setuptools"]["package-dir"]
    return [ROOT / d for d in dirs.values()]


def has_reason(fn: ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef) -> bool:
    doc = ast.get_docstring(fn)
    if not doc:
        return False
    first = doc.split("\n\n", 1)[0]
    return any(line.strip().startswith(MARKER) and line.strip() != MARKER for line in first.splitlines())


def long_functions(path: Path) -> list[tuple[str, int]]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: list[tuple[str, int]] = []

    def walk(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = prefix + child.name
                assert child.end_lineno is not None
                n = child.end_lineno - child.lineno + 1
                if n > LIMIT and not has_reason(child):
                    found.append((name, n))
                walk(child, name + ".")
            elif isinstance(child, ast.ClassDef):
                walk(child, prefix + child.name + ".")
            else:
                walk(child, prefix)

    walk(tree, "")
    return found


def offenders() -> dict[str, int]:
    out: dict[str, int] = {}
    for folder in package_folders():
        for path in sorted(folder.rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            for name, n in long_functions(path):
                out[f"{rel}::{name}"] = n
    return out


def test_marker_is_read_from_the_first_paragraph(tmp_path: Path) -> None:
    body = "\n".join(f"    x{i} = {i}" for i in range(LIMIT))
    src = (
        f'def marked():\n    """Doc.\n    {MARKER} one table.\n    """\n{body}\n'
        f'def late():\n    """Doc.\n\n    Later.\n\n    {MARKER} too late.\n    """\n{body}\n'
        f"class C:\n    def bare(self):\n{body.replace('    ', '        ')}\n"
        f"def short():\n    return 1\n"
    )
    f = tmp_path / "m.py"
    f.write_text(src)
    assert {name for name, _ in long_functions(f)} == {"late", "C.bare"}


def test_no_function_over_the_limit_without_a_reason() -> None:
    found = offenders()
    new = {k: n for k, n in found.items() if k not in PENDING}
    listing = "\n".join(f"  {k}: {n} lines" for k, n in sorted(new.items(), key=lambda kv: -kv[1]))
    assert not new, (
        f"functions over {LIMIT} lines without a '{MARKER}' line in their docstring's first "
        f"paragraph (split them, or state the reason):\n{listing}"
    )


def test_pending_list_only_shrinks() -> None:
    found = offenders()
    stale = sorted(k for k in PENDING if k not in found)
    assert not stale, f"no longer over {LIMIT} lines, remove from PENDING: {stale}"


#: a class may run to about this many lines (its methods each under LIMIT) before it needs a
#: reason at its top (the same ``Long because:`` line in its docstring's first paragraph)
CLASS_LIMIT = 300


def long_classes(path: Path) -> list[tuple[str, int]]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef):
            assert node.end_lineno is not None
            n = node.end_lineno - node.lineno + 1
            if n > CLASS_LIMIT and not has_reason(node):
                found.append((node.name, n))
    return found


def test_no_class_over_the_limit_without_a_reason(tmp_path: Path) -> None:
    body = "\n".join(f"    def m{i}(self):\n        return {i}\n" for i in range(CLASS_LIMIT // 3 + 1))
    f = tmp_path / "c.py"
    f.write_text(f'class Big:\n    """Doc."""\n{body}\nclass Said:\n    """Doc.\n    {MARKER} one.\n    """\n{body}')
    assert [name for name, _ in long_classes(f)] == ["Big"]  # the check itself can fail
    found = {
        f"{path.relative_to(ROOT).as_posix()}::{name}": n
        for folder in package_folders()
        for path in sorted(folder.rglob("*.py"))
        for name, n in long_classes(path)
    }
    assert not found, (
        f"classes over {CLASS_LIMIT} lines without a '{MARKER}' line in their docstring's first "
        f"paragraph (split them, or state the reason): {found}"
    )
