"""mrta.run.tables: plain ASCII off a terminal (pipes, logs, tests), styled on one; the cells as given."""

import io

import pytest

from mrta.run.tables import render

HEAD = ("mode", "energy", "CPU load")
ROWS = [("robust", "1.00e-04", "55% of 2 cores"), ("baseline", "0.59", "n/a")]


def test_off_a_terminal_the_table_is_plain_ascii_with_names_left_and_figures_right():
    text = render(HEAD, ROWS, left=1, stream=io.StringIO())
    assert text.splitlines() == [
        "mode     |   energy |       CPU load",
        "---------+----------+---------------",
        "robust   | 1.00e-04 | 55% of 2 cores",
        "baseline |     0.59 |            n/a",
    ]
    assert "\x1b" not in text


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_on_a_terminal_the_header_is_styled_and_no_figure_changes():
    text = render(HEAD, ROWS, left=1, stream=_Tty())
    assert "\x1b[1m" in text and "|" not in text  # a bold header, box-drawn rules
    for row in ROWS:
        for cell in row:
            assert cell in text


def test_wide_rows_are_never_wrapped_and_a_short_row_is_an_error():
    wide = [("x" * 300, "y" * 300, "z")]
    assert len(render(HEAD, wide, stream=io.StringIO()).splitlines()) == 3
    with pytest.raises(ValueError):
        render(HEAD, [("a", "b")], stream=io.StringIO())
