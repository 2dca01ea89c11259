"""The process supervisor: start children, await their ready line, stop them in stages.

One home for it: the launcher, the benchmarks and the tests (tests/conftest.py)
all start mrta processes this way. A child prints one line containing "ready"
on stdout once it is serving (mrta.wire.process.say_ready). Each child runs in
its own process group, so a stop can reach its own children too.
Its stdout is kept line by line (and forwarded, `echo=True`); its stderr is
inherited, kept in memory (`stderr="keep"`), kept and relayed through this process's console (`"relay"`:
above the progress bar, mrta.run.console) or written to a log file (a Path).
A `stats {json}` line on stdout (a node's exit figures, mrta.wire.process.say_stats)
is kept, not forwarded: `Child.stats`. Scripted faults (mrta/launch/faults.py)
signal children (`Child.send`: SIGKILL, SIGSTOP, SIGCONT) and start them
again (`Child.respawn`).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

from mrta.run import console

GRACE = 2.0  # s a child has to exit after its stop signal
KEEP = "keep"  # Child(stderr=KEEP): stderr lines kept in Child.err
RELAY = "relay"  # Child(stderr=RELAY): stderr lines kept and printed through this process's console
STATS = "stats {"  # the start of a node's exit-stats line (mrta.wire.process.say_stats)


class NotReady(RuntimeError):
    """A child that exited, or took too long, before its ready line; the message ends with its stderr."""


class Child:
    """One child process: stdout kept (and forwarded unless echo=False) and watched for "ready"."""

    def __init__(
        self,
        name: str,
        argv: list,
        env: dict,
        *,
        echo: bool = True,
        stderr: str | Path | None = None,
        grace: float = GRACE,
    ):
        self.name = name
        # for respawn()
        self._spawn: tuple[list, dict, dict[str, Any]] = (list(argv), env, dict(echo=echo, stderr=stderr, grace=grace))
        self.grace = grace  # s it has to exit after a signal, in stop()
        self.out: list[str] = []  # stdout lines
        # stderr lines (stderr=KEEP; RELAY: the last 500, printed as they come)
        self.err: list[str] | deque[str] = deque(maxlen=500) if stderr == RELAY else []
        self.log_path = Path(stderr) if stderr not in (None, KEEP, RELAY) else None
        self._log = open(self.log_path, "w", encoding="utf-8") if self.log_path else None
        err = subprocess.PIPE if stderr in (KEEP, RELAY) else self._log
        self.proc = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=err,
            env=env,
            text=True,
            bufsize=1,
            # its own process group in our session: if this process dies (even by SIGKILL) while a fault holds the
            # child stopped, the kernel continues the orphaned group and sends it SIGHUP (its stop_event): no
            # child outlives us stopped; a session of its own would leave it stopped for ever
            process_group=0,
        )
        self.ready = threading.Event()
        self.ready_at: float | None = None  # monotonic time its ready line was read
        self.killed = False  # by stop()/shutdown(), after its grace
        self.stop_seconds: float | None = None  # from the stop signal until it was seen to exit (shutdown)
        self._readers = [
            threading.Thread(
                target=self._read, args=(self.proc.stdout, self.out, echo, True), name=f"stdout-{name}", daemon=True
            )
        ]
        if stderr in (KEEP, RELAY):
            self._readers.append(
                threading.Thread(
                    target=self._read,
                    args=(self.proc.stderr, self.err, stderr == RELAY, False),
                    name=f"stderr-{name}",
                    daemon=True,
                )
            )
        for t in self._readers:
            t.start()

    def _read(self, stream, lines: list, echo: bool, watch: bool) -> None:
        for line in stream:
            lines.append(line)
            if watch and not self.ready.is_set() and "ready" in line:
                self.ready_at = time.monotonic()
                self.ready.set()
            if echo and not line.startswith(STATS):
                console.say(line, sys.stdout if stream is self.proc.stdout else sys.stderr)

    @property
    def stats(self) -> dict | None:
        """The child's last `stats {json}` line on stdout (its exit figures), or None."""
        for line in reversed(self.out):
            if line.startswith(STATS):
                try:
                    return json.loads(line[len(STATS) - 1 :])
                except ValueError:
                    return None
        return None

    def send(self, sig: int) -> None:
        """Send `sig` (SIGKILL, SIGSTOP, SIGCONT, ...) to the child's process group, if it still runs."""
        if self.running:
            _signal(self, sig, group=True)

    def respawn(self) -> Child:
        """The same command started again (a restart); this one is killed first if it still runs."""
        if self.running:
            self.send(signal.SIGKILL)
        self.proc.wait()
        self.close()
        argv, env, kw = self._spawn
        return Child(self.name, argv, env, **kw)

    @property
    def running(self) -> bool:
        return self.proc.poll() is None

    @property
    def stderr(self) -> str:
        """What the child wrote to stderr so far ("" when inherited)."""
        if self.log_path is not None:
            if self._log is not None and not self._log.closed:
                self._log.flush()
            try:
                return self.log_path.read_text(encoding="utf-8", errors="replace")
            except OSError:
                return ""
        return "".join(self.err)

    def wait_ready(self, timeout: float, stop: threading.Event | None = None) -> Child:
        """Wait for the ready line; NotReady (with the stderr's tail) if the child exits or is late."""
        require_ready([self], timeout, stop)
        return self

    def stop(self, sig: int = signal.SIGTERM, grace: float | None = None) -> int:
        """`sig`, up to `grace` s (default self.grace) to exit, then SIGKILL (`killed` set). Returns the exit status."""
        shutdown([self], self.grace if grace is None else grace, sig=sig)
        return self.proc.returncode

    def kill(self) -> None:
        """SIGKILL (kill -9) now, and reap it."""
        self.proc.kill()
        self.proc.wait()

    def close(self) -> None:
        """After the child has exited: join the readers, close the log file."""
        for t in self._readers:
            t.join(timeout=1.0)
        if self._log is not None:
            self._log.close()


def wait_ready(children, timeout: float, stop: threading.Event | None = None) -> str | None:
    """None when every child printed its ready line; else why not (exited, "interrupted" by `stop`, late)."""
    stop = stop if stop is not None else threading.Event()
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


def require_ready(children, timeout: float, stop: threading.Event | None = None) -> None:
    """`wait_ready`, raising NotReady (the reason, then the first unready child's stderr tail) if not."""
    why = wait_ready(children, timeout, stop)
    if why is not None:
        late = next((c for c in children if not c.ready.is_set()), None)
        raise NotReady(f"{why}:\n{late.stderr[-2000:] if late is not None else ''}")


def _signal(c: Child, sig: int, group: bool = False) -> None:
    try:
        if group:
            os.killpg(c.proc.pid, sig)
        else:
            c.proc.send_signal(sig)
    except (ProcessLookupError, PermissionError):
        pass


def shutdown(
    children,
    grace: float = GRACE,
    *,
    sig: int = signal.SIGTERM,
    dump_stacks: bool = False,
    kill_group: bool = False,
    force: threading.Event | None = None,
) -> list:
    """`sig` (SIGTERM: a node's clean stop, exit 0) to every running child (in the order given), wait up to
    `grace` s (or until `force` is set: a second Ctrl-C), SIGKILL the rest.

    dump_stacks: a child still running after `grace` first gets SIGUSR1 (a child that registered
    faulthandler for it writes its threads' stacks to its stderr) and half a second.
    kill_group: SIGKILL goes to each child's process group, and to every child's group even after
    it exited, so a child's own children never outlive it.
    Sets each child's `stop_seconds` (for those that exited within `grace`; in the order given, so
    exact for a single child). Returns [(name, returncode or "killed")] for the children that did not
    exit 0 by themselves.
    """
    t_sig = time.monotonic()
    for c in children:
        if c.running:
            _signal(c, signal.SIGCONT, group=True)  # a child a fault stopped would not act on `sig`
            _signal(c, sig)
    deadline = t_sig + grace
    for c in children:
        if _exits_by(c, deadline, force):
            c.stop_seconds = time.monotonic() - t_sig
    bad = []
    for c in children:
        if c.running:
            if dump_stacks:
                _signal(c, signal.SIGUSR1)
                try:
                    c.proc.wait(timeout=0.5)
                except subprocess.TimeoutExpired:
                    pass
            c.killed = True
            bad.append((c.name, "killed"))
        elif c.proc.returncode != 0:
            bad.append((c.name, c.proc.returncode))
        if c.running or kill_group:
            _signal(c, signal.SIGKILL, group=kill_group)
        c.proc.wait()
        c.close()
    return bad


def _exits_by(c: Child, deadline: float, force: threading.Event | None) -> bool:
    """Wait for `c` to exit until `deadline` (monotonic) or until `force` is set; True if it exited."""
    while True:
        left = deadline - time.monotonic()
        if left <= 0 or (force is not None and force.is_set()):
            return not c.running
        try:
            c.proc.wait(timeout=left if force is None else min(left, 0.05))  # 0.05: how soon `force` is seen
            return True
        except subprocess.TimeoutExpired:
            pass
