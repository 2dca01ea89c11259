"""Tables for people: the one renderer (rich) of the run summary and the benchmarks' figures.

On a terminal a table has a bold header and a rule drawn in box characters; anywhere
else (a pipe, a file, a log, a test's captured output) it is plain ASCII with no
colour: `a | b` columns and a `-+-` rule under the header, so it greps and diffs.
Cells are strings, formatted by the caller (the figures are theirs); columns are
right-justified except the first `left` ones, and never wrapped.
"""

from __future__ import annotations

import io
import sys
from collections.abc import Sequence
from typing import TextIO

from rich import box
from rich.console import Console
from rich.table import Table

WIDTH = 10_000  # never wrap: a figure cut in two is worse than a wide line


def render(head: Sequence[str], rows: Sequence[Sequence[str]], *, left: int = 0, stream: TextIO | None = None) -> str:
    """The table as text for `stream` (default sys.stdout): styled if it is a terminal, else plain ASCII.

    head: the column titles; rows: the cells (strings), one sequence per row, as long as head;
    left: how many leading columns are left-justified (names), the others right-justified (figures).
    """
    stream = sys.stdout if stream is None else stream
    terminal = bool(getattr(stream, "isatty", lambda: False)())
    table = Table(
        box=box.SIMPLE_HEAD if terminal else box.ASCII,
        show_edge=False,
        pad_edge=False,
        header_style="bold" if terminal else None,
    )
    for k, title in enumerate(head):
        table.add_column(title, justify="left" if k < left else "right", no_wrap=True)
    for row in rows:
        if len(row) != len(head):
            raise ValueError(f"a row of {len(row)} cells for {len(head)} columns")
        table.add_row(*row)
    out = io.StringIO()
    Console(
        file=out,
        width=WIDTH,
        force_terminal=terminal,
        color_system="standard" if terminal else None,
        legacy_windows=False,
    ).print(table)
    return out.getvalue().rstrip("\n")
