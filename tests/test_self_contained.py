"""The repository is self-contained: no file points at notes outside it (the method is docs/method.md)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SKIP = {".git", ".venv", "out", "build", "node_modules", "__pycache__"}
SUFFIXES = {".py", ".md", ".toml", ".txt", ".cfg", ".yaml", ".yml", ".json5", ""}
# Spelled in pieces so that this file does not match itself.
OUTSIDE = re.compile("DESIGN" + r"\.md|\.\./" + "shared")


def _files():
    """The repository's own files (git's list: a build's PKG-INFO copies an older README and is no part of it)."""
    listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    for line in listed.splitlines():
        rel, path = Path(line), ROOT / line
        if path.is_file() and not SKIP & set(rel.parts) and path.suffix in SUFFIXES:
            yield rel, path


def test_no_file_points_outside_the_repository():
    hits = [
        f"{rel}:{n}"
        for rel, path in _files()
        for n, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1)
        if OUTSIDE.search(line)
    ]
    assert not hits, f"references to files outside the repository: {hits}"


def test_the_method_page_has_the_sections_the_code_cites():
    method = (ROOT / "docs" / "method.md").read_text(encoding="utf-8")
    sections = {int(n) for n in re.findall(r"^## (\d+)\. ", method, re.M)}
    cited = set()
    for _, path in _files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for m in re.finditer(r"docs/method\.md(?:`)? sec\. (\d+)(?: and (\d+))?", text):
            cited |= {int(g) for g in m.groups() if g}
    assert cited, "nothing cites docs/method.md"
    assert cited <= sections, f"docs/method.md has no section {sorted(cited - sections)}"
