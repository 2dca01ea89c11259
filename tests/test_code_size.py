"""Modules fit on a few screens: no source file over 400 lines, no function over 80, in the project's packages.

Lines are physical lines (the docstring and comments count: they are read too); a function's lines run from
its `def` to its last line, nested functions counted in their own right as well as in their parent's. A data
table may be longer: it is named in TABLES with the reason. Code not split yet is named in NOT_YET_SPLIT.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("agents", "allocator", "learner", "sim", "mrta")
MAX_FILE_LINES = 400
MAX_FUNCTION_LINES = 80
TABLES: dict[str, str] = {}  # "path" or "path:function" -> why it is a table, not code
# Not split yet (issue 19; their sizes when listed): code other work was changing while the rest was split (the
# solver, the safety filters, the wire, the viewer, the benchmarks). Not tables: each leaves the list once it fits.
NOT_YET_SPLIT: dict[str, int] = {}


def sizes(root: Path = ROOT, folders=FOLDERS) -> tuple[list, list]:
    """([(path, lines)] of files over the limit, [(path:function, lines)] of functions over it)."""
    files, functions = [], []
    for folder in folders:
        for path in sorted((root / folder).rglob("*.py")):
            rel = path.relative_to(root).as_posix()
            text = path.read_text(encoding="utf-8")
            n = len(text.splitlines())
            if n > MAX_FILE_LINES:
                files.append((rel, n))
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    length = node.end_lineno - node.lineno + 1
                    if length > MAX_FUNCTION_LINES:
                        functions.append((f"{rel}:{node.name}", length))
    return files, functions


def _over(found: list, limit: int) -> list:
    """The entries over `limit` that are neither tables nor listed as not split yet."""
    return [f"{p}: {n} lines" for p, n in found if n > limit and p not in TABLES and p not in NOT_YET_SPLIT]


def test_no_file_over_the_limit():
    over = _over(sizes()[0], MAX_FILE_LINES)
    assert not over, f"files over {MAX_FILE_LINES} lines (split them by job):\n" + "\n".join(over)


def test_no_function_over_the_limit():
    over = _over(sizes()[1], MAX_FUNCTION_LINES)
    assert not over, f"functions over {MAX_FUNCTION_LINES} lines:\n" + "\n".join(over)


def test_every_exception_is_still_over_the_limit():
    """An entry of TABLES or NOT_YET_SPLIT that fits now is stale: remove it, so the lists stay what they claim."""
    files, functions = sizes()
    over = {p for p, _ in files} | {p for p, _ in functions}
    assert not [t for t in [*TABLES, *NOT_YET_SPLIT] if t not in over]


def test_the_count_sees_long_files_and_functions(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    nested = "\n".join("    " + line for line in body.splitlines())
    (pkg / "long.py").write_text(f"def f():\n{body}\n\n\ndef g():\n    def inner():\n{nested}\n" + "\n" * 300)
    (pkg / "short.py").write_text("def h():\n    return 1\n")
    files, functions = sizes(tmp_path, ("pkg",))
    assert [p for p, _ in files] == ["pkg/long.py"]
    assert sorted(p for p, _ in functions) == ["pkg/long.py:f", "pkg/long.py:g", "pkg/long.py:inner"]


if __name__ == "__main__":  # the list: python tests/test_code_size.py
    over_files, over_functions = sizes()
    for where, n in over_files + over_functions:
        print(f"{n:5d}  {where}{'  (not split yet)' if where in NOT_YET_SPLIT else ''}")
