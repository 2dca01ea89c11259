"""Progress output: plain periodic lines (no carriage return) when stderr is not a terminal, a rich bar when it is."""

from __future__ import annotations

import io

from mrta.run.progress import RunProgress


def test_off_a_terminal_progress_is_plain_lines_without_carriage_returns():
    out = io.StringIO()
    p = RunProgress("exp1 robust", 100, stream=out, plain_every=0.0)
    for k in range(1, 101):
        p(k, 100)
    p.close()  # a second close adds nothing
    text = out.getvalue()
    assert "\r" not in text and "\x1b" not in text
    lines = text.splitlines()
    assert lines[0].startswith("exp1 robust: 1/100 steps")
    assert lines[-1].startswith("exp1 robust: 100/100 steps (100 %)")
    assert len(lines) == 100


def test_plain_lines_are_periodic():
    out = io.StringIO()
    p = RunProgress("x", 1000, stream=out, plain_every=3600.0)
    for k in range(1, 1000):
        p(k, 1000)
    assert out.getvalue() == ""  # nothing before the period (or the end)
    p(1000, 1000)
    assert out.getvalue().startswith("x: 1000/1000 steps (100 %)")


def test_on_a_terminal_progress_is_a_bar():
    out = io.StringIO()
    p = RunProgress("exp1 robust", 50, stream=out, force_terminal=True)
    for k in range(1, 51):
        p(k, 50)
    text = out.getvalue()
    assert "\x1b" in text and "50/50" in text and "exp1 robust" in text
