"""kernel_cache.keep_in_step: a cached kernel calling another module's kernel runs that module's new code
after an edit of that module alone (numba checks a cache against its own file only)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

CALLER = """
from numba import njit
import callee_mod

@njit(cache=True)
def f():
    return callee_mod.g()
"""
CALLEE = "from numba import njit\n\n@njit(cache=True)\ndef g():\n    return {value}\n"
RUN = """
import callee_mod, caller_mod
from mrta.allocator.kernel_cache import keep_in_step
dropped = keep_in_step("t", (callee_mod, caller_mod))
print(caller_mod.f(), dropped)
"""


def _run(folder) -> str:
    out = subprocess.run(
        [sys.executable, "-c", RUN], cwd=folder, capture_output=True, text=True, timeout=600, check=True
    )
    return out.stdout.split()


def test_an_edit_of_the_callee_alone_is_what_the_caller_runs(tmp_path):
    (tmp_path / "caller_mod.py").write_text(textwrap.dedent(CALLER))
    (tmp_path / "callee_mod.py").write_text(CALLEE.format(value=1))
    assert _run(tmp_path) == ["1", "True"]  # first run: no key yet
    assert _run(tmp_path) == ["1", "False"]  # loaded from the cache, nothing dropped
    (tmp_path / "callee_mod.py").write_text(CALLEE.format(value=2))
    assert _run(tmp_path) == ["2", "True"]
    assert _run(tmp_path) == ["2", "False"]
