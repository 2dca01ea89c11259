"""Real-time online learning on its own thread: queued states in as samples, refits submitted as the data allows."""

from __future__ import annotations

import queue
import threading
import time

QUEUE_SIZE = 10_000  # states waiting for the trainer (~80 s of a 4-robot team at 30 Hz)


class Trainer:
    """The trainer thread's side of LearnerNode (real time, online): `offer` from the callback, `run` on its thread.

    `lock` guards every call into the OnlineLearner (shared with the node's callbacks); `refitter` runs the fits
    (mrta.learner.refit.AsyncRefitter) and swaps each model in as it finishes."""

    def __init__(self, learner, refitter, lock: threading.Lock, stop: threading.Event, dt: float, refit_every: float):
        self.learner, self.refitter, self.lock, self.stop = learner, refitter, lock, stop
        self.dt, self.refit_every = dt, float(refit_every)
        self.queue: queue.Queue = queue.Queue(maxsize=QUEUE_SIZE)
        self.backlog_drops = 0  # states not queued: the trainer far behind (the newest are dropped)
        self.errors = 0

    def offer(self, st) -> None:
        """From the callback thread: a validated state, to be learned from (never blocks)."""
        try:
            self.queue.put_nowait(st)
        except queue.Full:
            self.backlog_drops += 1

    def drain(self, timeout: float = 0.0) -> int:
        """Move queued states into the learner; wait up to `timeout` for the first one."""
        import numpy as np

        got = []
        while True:
            try:
                got.append(self.queue.get(timeout=timeout) if (timeout > 0 and not got) else self.queue.get_nowait())
            except queue.Empty:
                break
        with self.lock:
            for st in got:
                try:  # the sample belongs to the state where u acted, one interval before st.x
                    self.learner.add_measured(st.robot, np.array(st.x), np.array(st.u), np.array(st.xdot), self.dt)
                except ValueError:  # cannot happen for a validated state of the right kind
                    self.errors += 1
        return len(got)

    def run(self) -> None:
        """Until `stop`: samples in, refits submitted and swapped in as they finish."""
        last = time.monotonic()
        while not self.stop.is_set():
            self.drain(timeout=0.05)
            now = time.monotonic()
            with self.lock:
                self.refitter.poll()
                due = self.learner.needs_refit()
                if now - last >= self.refit_every:
                    due = self.learner.needs_refit(1)
                    last = now
                if self.refitter.busy or not due:  # one round of refits at a time, as the data allows
                    continue
                for job in self.learner.plan(due):
                    self.refitter.submit([job])  # one batch per model: each is swapped in as soon as it is done
