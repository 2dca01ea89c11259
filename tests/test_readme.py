"""The README a new user reads first: its two commands, a layout table that matches the tree, the library example."""

from __future__ import annotations

import re
from pathlib import Path

from kit import deploy_block

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
PACKAGES = ("sim", "allocator", "learner", "agents", "mrta")


def section(title: str) -> str:
    start = README.index(f"## {title}")
    end = README.find("\n## ", start + 1)
    return README[start : end if end > 0 else len(README)]


def test_the_readme_opens_with_a_title_two_sentences_and_the_two_commands():
    title, intro, block = README.split("\n\n", 3)[:3]
    assert re.fullmatch(r"# \S.*", title), f"the README's first line is not a title: {title!r}"
    assert len(re.findall(r"\.(?=\s|$)", intro)) == 2, f"the opening paragraph is not two sentences: {intro!r}"
    assert block == "```\nmake demo\nmake test\n```"


def test_the_layout_table_names_every_package_in_its_layer():
    table = section("Layout")
    rows = [line for line in table.splitlines() if line.startswith("| ") and "---" not in line][1:]
    named = set(re.findall(r"`([\w/.]+/)`", "\n".join(row.split("|")[2] for row in rows)))
    packages = {str(p.parent.relative_to(ROOT)) + "/" for pkg in PACKAGES for p in (ROOT / pkg).rglob("__init__.py")}
    missing = packages - named - {"mrta/"}  # mrta/ itself: its subpackages and bottom modules are named one by one
    assert not missing, f"the README's layout table does not name {sorted(missing)}"
    layers = [row.split("|")[1].strip() for row in rows if row.split("|")[1].strip()]
    assert layers == ["bottom", "algorithm cores", "shared runtime", "process nodes", "entry points"]


def test_the_library_section_shows_the_example_file_verbatim():
    blocks = re.findall(r"```python\n(.*?)```", section("Use it as a library"), re.S)
    assert blocks, "no python block in the README's library section"
    assert blocks[0] == (ROOT / "examples" / "library_loop.py").read_text(encoding="utf-8")


def _make_plan(target: str) -> str:
    """The commands `make TARGET` would run from scratch (-B: as on a fresh clone; -n: none is run)."""
    import shutil
    import subprocess

    if shutil.which("make") is None:
        import pytest

        pytest.skip("no make on this machine")
    out = subprocess.run(["make", "-n", "-B", "-C", str(ROOT), target], capture_output=True, text=True, check=True)
    return out.stdout


def test_make_demo_installs_only_what_the_demo_needs_and_make_test_the_ros2_extra():
    demo = _make_plan("demo")
    assert "pip install -q -e ." in demo
    assert not re.search(r"\.\[[^\]]*(ros2|test|dev)", demo), "make demo installs an extra it does not use"
    assert ".[ros2]" in _make_plan("test"), "CI runs `make test`: it must install the ros2 extra for the ROS 2 tests"


def test_the_readme_shows_the_same_secured_two_host_commands_as_the_guide():
    doc = deploy_block(ROOT / "docs" / "deploy.md", "secured-robots-on-two-hosts")
    assert deploy_block(ROOT / "README.md", "secured-robots-on-two-hosts") == doc
    assert {h for h, _, _ in doc} == {"alloc-host", "robot3", "robot4"}


def test_every_command_of_the_live_missions_section_is_one_the_cli_takes():
    """The README's "Live missions" blocks, line by line, through `mrta`'s own parser (its flags and values as
    written: a renamed flag or subcommand fails here, not for a reader)."""
    import shlex

    from mrta.cli import build_parser

    blocks = re.findall(r"```\n(.*?)```", section("Live missions"), re.S)
    lines = [ln.split("#")[0].strip() for b in blocks for ln in b.splitlines() if ln.startswith("mrta ")]
    assert len(lines) >= 8, lines
    parser = build_parser()
    for line in lines:
        words = [w for w in shlex.split(line) if not (w.startswith("[") or w.endswith("]"))]
        args = parser.parse_args(words[1:])
        assert callable(args.func), line
