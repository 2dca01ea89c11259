"""The README's "Use it as a library" example runs as shown (tests/test_readme.py: it shows examples/library_loop.py)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
ARRIVED = 0.02  # m: every robot's output point ends within this of its goal (120 s at gamma 0.08: ~0.015)


def _section() -> str:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    start = text.index("## Use it as a library")
    end = text.find("\n## ", start + 1)
    return text[start : end if end > 0 else len(text)]


def _table(output: str) -> dict:
    """{robot: (task, distance)} from the example's printed table."""
    rows = re.findall(r"^\s*(\S+)\s+(\S+)\s+(\d+\.\d+)\s*$", output, re.M)
    return {robot: (task, float(d)) for robot, task, d in rows}


def test_the_library_example_runs_as_the_readme_shows():
    section = _section()
    (command,) = re.findall(r"^\.venv/bin/python (examples/\S+\.py)$", section, re.M)
    proc = subprocess.run(
        [sys.executable, command],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
        env=dict(os.environ, OPENBLAS_NUM_THREADS="1"),
    )
    assert proc.returncode == 0, proc.stderr
    got = _table(proc.stdout)
    assert sorted(got) == ["0", "1", "2", "3"]
    assert sorted(task for task, _ in got.values()) == ["ne", "nw", "se", "sw"]  # pi_star 1/4 each: one robot per goal
    assert all(d <= ARRIVED for _, d in got.values()), got
    # the output the README states is the output one gets
    (shown,) = re.findall(r"prints\s*\n+```text\n(.*?)```", section, re.S)
    expected = _table(shown)
    assert {r: t for r, (t, _) in expected.items()} == {r: t for r, (t, _) in got.items()}
    assert all(abs(expected[r][1] - got[r][1]) <= 2e-3 for r in got), (expected, got)
