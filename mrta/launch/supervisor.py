"""The process supervisor: start children, await their ready line, stop them in stages.

One home for it: the launcher, the benchmarks and the tests (tests/conftest.py)
all start mrta processes this way. A child prints one line containing "ready"
on stdout once it is serving (mrta.wire.process.say_ready); its stdout is
forwarded line by line (or kept, `echo=False`), its stderr inherited.
"""
from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

GRACE = 2.0  # s a child has to exit after SIGINT


class Child:
    """One child process: stdout forwarded line by line (and watched for "ready"), stderr inherited."""

    def __init__(self, name: str, argv: list, env: dict):
        self.name = name
        self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=None,
                                     env=env, text=True, bufsize=1, start_new_session=True)
        self.ready = threading.Event()
        self.reader = threading.Thread(target=self._read, name=f"stdout-{name}", daemon=True)
        self.reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            if not self.ready.is_set() and "ready" in line:
                self.ready.set()
            sys.stdout.write(line)
            sys.stdout.flush()

    @property
    def running(self) -> bool:
        return self.proc.poll() is None


def wait_ready(children, timeout: float, stop) -> str | None:
    """None when every child printed its ready line; else why not."""
    deadline = time.monotonic() + timeout
    while not all(c.ready.is_set() for c in children):
        for c in children:
            if not c.ready.is_set() and not c.running:
                return f"{c.name} exited with status {c.proc.returncode} before it was ready"
        if stop.is_set():
            return "interrupted"
        if time.monotonic() >= deadline:
            late = ", ".join(c.name for c in children if not c.ready.is_set())
            return f"{late}: not ready within {timeout:g} s"
        stop.wait(0.05)
    return None


def shutdown(children, grace: float = GRACE) -> list:
    """SIGINT to every running child (in the order given), wait up to `grace` s, SIGKILL the rest.

    Returns [(name, returncode or "killed")] for the children that did not exit 0 by themselves.
    """
    for c in children:
        if c.running:
            try:
                c.proc.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + grace
    for c in children:
        try:
            c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except Exception:  # noqa: BLE001 - subprocess.TimeoutExpired
            pass
    bad = []
    for c in children:
        if c.running:
            c.proc.kill()
            c.proc.wait()
            bad.append((c.name, "killed"))
        elif c.proc.returncode != 0:
            bad.append((c.name, c.proc.returncode))
        c.reader.join(timeout=1.0)
    return bad
