"""pyproject's package list: every package folder of the repository is installed, under the one name `mrta`."""

from __future__ import annotations

import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
SETUPTOOLS = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]


def _installed_name(folder: Path) -> str:
    """The dotted name a package folder installs as, through pyproject's package-dir mapping."""
    rel = folder.relative_to(ROOT).as_posix()
    for name, base in sorted(SETUPTOOLS["package-dir"].items(), key=lambda kv: -len(kv[1])):
        if rel == base or rel.startswith(base + "/"):
            return ".".join([name, *Path(rel).relative_to(base).parts])
    raise AssertionError(f"{rel}/ is not under any folder of pyproject's package-dir")


def test_every_package_folder_is_listed_and_nothing_else():
    folders = {p.parent for top in SETUPTOOLS["package-dir"].values() for p in (ROOT / top).rglob("__init__.py")}
    data = {p.parent for p in (ROOT / "mrta" / "config").glob("*/*.toml")}  # scenarios, fault plans
    expected = sorted(_installed_name(f) for f in folders | data)
    assert sorted(SETUPTOOLS["packages"]) == expected


def test_everything_installs_under_mrta():
    assert all(name == "mrta" or name.startswith("mrta.") for name in SETUPTOOLS["packages"])
    assert all(name == "mrta" or name.startswith("mrta.") for name in SETUPTOOLS["package-dir"])


def test_no_module_imports_a_top_level_package_of_the_old_layout():
    """`import agents` would find an unrelated project's package once installed; everything says mrta.agents."""
    import re

    bad = re.compile(r"^\s*(from|import) (agents|allocator|learner|sim)\b", re.M)
    offenders = [
        str(p.relative_to(ROOT))
        for p in ROOT.rglob("*.py")
        if ".venv" not in p.parts and bad.search(p.read_text(encoding="utf-8"))
    ]
    assert not offenders, offenders
