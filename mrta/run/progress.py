"""A run's progress on stderr: a rich progress bar on a terminal, plain periodic lines (no carriage returns)
otherwise, so logs and CI output stay readable; nothing with `quiet`. While the bar shows, the process's log
lines print above it (mrta.run.console).

    progress = RunProgress("exp1 robust", total_steps)
    progress(k, n)   # after each step (cheap: redraws are rate-limited)
    progress.close()
"""

from __future__ import annotations

import sys
import time

PLAIN_EVERY = 10.0  # s between plain lines (and one at the end)


class RunProgress:
    def __init__(
        self,
        label: str,
        total: int,
        stream=None,
        plain_every: float = PLAIN_EVERY,
        force_terminal: bool | None = None,
        quiet: bool = False,
    ):
        from rich.console import Console

        from mrta.run import console

        self.label, self.total, self.plain_every = label, max(int(total), 1), plain_every
        self.stream = stream if stream is not None else sys.stderr
        self.console = Console(file=self.stream, force_terminal=force_terminal)
        self.t0 = time.perf_counter()
        self.next_line = float("inf") if quiet else self.t0 + plain_every  # quiet: no bar, no lines
        self.k = 0
        self._bar = None
        if self.console.is_terminal and not quiet:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("steps  {task.fields[rate]}"),
                TimeRemainingColumn(),
                console=self.console,
                transient=False,
            )
            self._task = self._bar.add_task(label, total=self.total, rate="")
            self._bar.start()
            console.attach(self.console)  # log lines print above the bar (mrta.run.console)

    def _rate(self) -> str:
        return f"{self.k / max(time.perf_counter() - self.t0, 1e-9):,.0f} steps/s"

    def __call__(self, k: int, n: int | None = None) -> None:
        self.k = k
        if n is not None and n != self.total:
            self.total = max(int(n), 1)
        if self._bar is not None:
            self._bar.update(self._task, completed=k, total=self.total, rate=self._rate())
        if k >= self.total:
            self.close()  # the bar's last frame, or the last plain line
        elif self._bar is None and time.perf_counter() >= self.next_line:
            self.next_line = time.perf_counter() + self.plain_every
            self._line()

    def _line(self) -> None:
        pct = 100.0 * self.k / self.total
        self.stream.write(f"{self.label}: {self.k}/{self.total} steps ({pct:.0f} %), {self._rate()}\n")
        self.stream.flush()

    def close(self) -> None:
        """Stop the bar, or print the last plain line (once)."""
        if self._bar is not None:
            from mrta.run import console

            self._bar.stop()
            console.detach(self.console)
            self._bar = None
        elif self.next_line != float("inf"):
            self._line()
        self.next_line = float("inf")
