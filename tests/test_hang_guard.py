"""pytest's hang guard as pyproject configures it: it fails a test that hangs, and never fires while pytest reports
a failure (on a loaded host formatting one can take a minute): there it was an INTERNALERROR that ended the whole
run, the rest of the tests unrun and no summary printed."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from kit import CHILD_GUARD

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"

SLOW_REPORT = """
import time
import pytest


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    if call.when == "call" and call.excinfo is not None:
        time.sleep(3)  # past the guard below: pytest formatting a failure on a starved host
    yield
"""

TESTS = """
import time
import pytest


@pytest.mark.timeout(1)
def test_fails():
    assert False


@pytest.mark.timeout(1)
def test_hangs():
    time.sleep(60)


def test_after():
    pass
"""


def test_a_failure_slow_to_report_is_one_failed_test_and_the_run_goes_on(tmp_path):
    (tmp_path / "conftest.py").write_text(SLOW_REPORT)
    (tmp_path / "test_guarded.py").write_text(TESTS)
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-c", str(PYPROJECT), str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=CHILD_GUARD,
        cwd=tmp_path,
    )
    text = out.stdout + out.stderr
    assert "INTERNALERROR" not in text, text[-3000:]
    assert out.returncode == 1 and "2 failed, 1 passed" in text, text[-3000:]
    assert "Timeout (>1.0s) from pytest-timeout" in text  # the hang was failed by the guard
