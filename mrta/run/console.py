"""One console per process for what it says on stderr: its log lines and the lines it relays from its children
print above a live progress bar (mrta.run.progress), never glued to it; without a bar they go to stderr as is.

    emit("allocator: INFO robot r1 joined")   # a line on stderr, from any thread
    say("agent r1 ready", sys.stdout)          # a line on stdout (above the bar, on its console, if one shows)
    logging.getLogger().addHandler(ConsoleHandler())
"""

from __future__ import annotations

import logging
import sys
import threading

_lock = threading.Lock()
_bar = None  # the rich Console of the live progress bar, while one shows


def attach(console) -> None:
    """A progress bar shows on `console` (a rich Console): lines print through it from now on."""
    global _bar
    with _lock:
        _bar = console


def detach(console) -> None:
    global _bar
    with _lock:
        if _bar is console:
            _bar = None


def say(line: str, stream=None) -> None:
    """One line (its newline optional) on `stream` (default stderr), or above the progress bar when one shows."""
    text = line.rstrip("\n")
    with _lock:
        bar = _bar
    if bar is not None:
        bar.print(text, markup=False, highlight=False, emoji=False, soft_wrap=True)
        return
    stream = stream if stream is not None else sys.stderr
    stream.write(text + "\n")
    stream.flush()


def emit(line: str) -> None:
    """One line on stderr, above the progress bar when one shows."""
    say(line)


class ConsoleHandler(logging.Handler):
    """A logging handler that writes each formatted record with `emit`."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            emit(self.format(record))
        except Exception:
            self.handleError(record)
