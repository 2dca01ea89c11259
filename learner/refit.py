"""Keeping an OnlineLearner current while the team works: refits off the caller's thread, or on a step schedule.

Both transport-free (no zenoh, no timers):

- `AsyncRefitter(learner)`: fits run on one background thread, so the caller never waits for one:
  `submit(learner.plan())` returns at once, `poll()` installs every finished fit in submission order.
  The real-time learner process uses it, and so can a library user's own loop (the class's docstring).
- `SteppedLearner(learner, delay=d)`: deterministic. A refit that starts at step k, from the samples of
  steps <= k, is used from step k + d (d >= 1) whatever the machine's speed, so runs repeat exactly;
  the embedded run and the lock-step learner process use it, which is why their traces are equal.

Only the worker runs fits (`FitJob.run`, pure); every OnlineLearner call stays on the caller's thread.
numpy/LAPACK release the GIL in the heavy parts (set OPENBLAS_NUM_THREADS=1: one core per fit).
"""

from __future__ import annotations

import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field
from typing import cast

from numpy.typing import ArrayLike

from mrta.learner.gp import DisturbanceGP
from mrta.learner.online import FitJob, OnlineLearner, PsiEstimate

OnFit = Callable[[FitJob, DisturbanceGP, float], None]  # (job, new model, fit seconds)
OnError = Callable[[FitJob, BaseException], None]
_Staged = dict[int, dict[str, tuple[ArrayLike, ArrayLike, ArrayLike]]]  # SteppedLearner's samples, per step


@dataclass
class Refit:
    """One submitted batch of fit jobs; `AsyncRefitter.result` or `poll` takes its models."""

    jobs: list[FitJob]
    futures: list[Future[tuple[DisturbanceGP, float]]]  # one (model, seconds) per job
    taken: bool = False

    def done(self) -> bool:
        return all(f.done() for f in self.futures)


class AsyncRefitter:
    """Runs an OnlineLearner's fit jobs on one background (daemon) thread, in submission order.

    learner: the OnlineLearner whose jobs (learner.plan()) are fitted and whose models poll() swaps in;
    name: the worker thread's name. on_fit(job, model, seconds) and on_error(job, exc) are called on the caller's thread
    (from poll or result) for every finished job; a failed fit keeps the old model.
    The thread is a daemon: close() does not wait for a fit in progress. A library user's loop:

        learner = OnlineLearner({"r1": "unicycle"})
        with AsyncRefitter(learner) as refitter:
            for ...:                                    # the control loop
                learner.add_measured("r1", x, u, xdot, dt)
                refitter.poll()                         # install what has finished
                if not refitter.busy and learner.needs_refit():
                    refitter.submit(learner.plan())
                psi = learner.psi("r1", x).vertices
    """

    def __init__(
        self,
        learner: OnlineLearner,
        *,
        on_fit: OnFit | None = None,
        on_error: OnError | None = None,
        name: str = "gp-refit",
    ):
        self.learner, self.on_fit, self.on_error = learner, on_fit, on_error
        self.errors = 0
        self._todo: queue.Queue[tuple[FitJob, Future[tuple[DisturbanceGP, float]]] | None] = queue.Queue()
        self._open: deque[Refit] = deque()  # submitted, not yet taken
        self._running = threading.Event()
        self._closed = False
        self._thread = threading.Thread(target=self._work, name=name, daemon=True)
        self._thread.start()

    # -- worker thread -------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            item = self._todo.get()
            if item is None:
                return
            job, fut = item
            if not fut.set_running_or_notify_cancel():
                continue
            self._running.set()
            t0 = time.perf_counter()
            try:
                model = job.run()
            except BaseException as exc:
                fut.set_exception(exc)
            else:
                fut.set_result((model, time.perf_counter() - t0))
            finally:
                self._running.clear()

    # -- caller's thread -----------------------------------------------------------------
    def submit(self, jobs: Sequence[FitJob]) -> Refit:
        """Queue fit jobs (from learner.plan); returns at once."""
        if self._closed:
            raise RuntimeError("AsyncRefitter is closed")
        refit = Refit(list(jobs), [Future() for _ in jobs])
        self._open.append(refit)
        for job, fut in zip(refit.jobs, refit.futures):
            self._todo.put((job, fut))
        return refit

    @property
    def busy(self) -> bool:
        """A submitted fit has not been taken yet (running, queued, or finished and waiting for poll)."""
        return bool(self._open)

    @property
    def fitting(self) -> bool:
        """A fit is running on the worker thread right now."""
        return self._running.is_set()

    def result(self, refit: Refit, timeout: float | None = None) -> dict[str, DisturbanceGP]:
        """Wait for the batch `refit` (from submit) and return {key: model} WITHOUT installing them (the caller swaps).

        Raises TimeoutError if they are not done within `timeout` seconds (the batch stays open).
        Failed jobs are left out (on_error is told).
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        try:
            for fut in refit.futures:
                fut.exception(None if deadline is None else max(0.0, deadline - time.monotonic()))
        except FutureTimeout:
            raise TimeoutError(f"refit of {[j.key for j in refit.jobs]} not done within {timeout} s") from None
        return self._take(refit)

    def poll(self) -> list[str]:
        """Install every finished fit, oldest batch first, without waiting; returns the keys installed."""
        done = []
        while self._open and (self._open[0].taken or self._open[0].done()):
            refit = self._open[0]
            if not refit.taken:
                models = self._take(refit)
                self.learner.swap(models)
                done += list(models)
            else:
                self._open.popleft()
        return done

    def _take(self, refit: Refit) -> dict[str, DisturbanceGP]:
        out = {}
        for job, fut in zip(refit.jobs, refit.futures):
            exc = fut.exception()
            if exc is not None:
                self.errors += 1
                if self.on_error is not None:
                    self.on_error(job, exc)
                continue
            model, seconds = fut.result()
            self.learner.record_fit(job, seconds)
            if self.on_fit is not None:
                self.on_fit(job, model, seconds)
            out[job.key] = model
        refit.taken = True
        while self._open and self._open[0].taken:
            self._open.popleft()
        return out

    def close(self) -> None:
        """Stop the worker after its current fit; queued fits are cancelled. Idempotent."""
        if self._closed:
            return
        self._closed = True
        for refit in self._open:
            for fut in refit.futures:
                fut.cancel()
        self._todo.put(None)

    def __enter__(self) -> AsyncRefitter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class _Scheduled:
    ready: int  # the step from which the models are used
    keys: tuple[str, ...]
    models: dict[str, DisturbanceGP] | None = None  # inline: fitted at once
    refit: Refit | None = None  # asynchronous: taken when due


@dataclass
class SteppedLearner:
    """Online learning scheduled by control step: deterministic, the same on any machine.

    The samples of one step are added in the learner's robot order (which matters when
    robots share a model). delay (d >= 1): a refit planned at step k is used
    from step k + d. period: every `period` steps every model with a new sample is refit;
    in between, a model is refit as soon as `learner.refit_samples` new samples are stored
    (the real-time learner's rules, in steps). A model with a refit in flight gets no new one.
    dt: the control period (s), to place each sample at the start of its interval.
    refitter: fits run on its thread (they overlap the steps until they are due); None:
    inline, at plan time. wait: seconds `psi` waits for a due fit before using the models it
    has (counted in `late`; that step is then not reproducible).

    Per step k: `offer` the samples its states carry (a state of step k >= 1 carries the
    interval k-1 -> k), then `psi(robot, k, x)`. Step k is closed (its samples added, its
    refits planned) once every robot has offered one, or when a later step is asked for.
    """

    learner: OnlineLearner
    delay: int = 3
    period: int = 61
    dt: float = 0.033
    refitter: AsyncRefitter | None = None
    wait: float = 60.0
    late: int = field(default=0, init=False)  # due fits not done within `wait`
    closed: int = field(default=-1, init=False)  # the last closed step
    fit_errors: int = field(default=0, init=False)
    _staged: _Staged = field(default_factory=dict)  # step -> {robot: (x, u, xdot)}
    _scheduled: deque[_Scheduled] = field(default_factory=deque)  # by ready step

    def __post_init__(self) -> None:
        if self.delay < 1 or self.period < 1:
            raise ValueError(f"delay and period must be >= 1 step, got {self.delay}, {self.period}")
        self._order = {rid: i for i, rid in enumerate(self.learner.robots)}

    def offer(self, robot: str, step: int, x: ArrayLike, u: ArrayLike, xdot: ArrayLike) -> None:
        """The sample carried by robot's state of `step`: x at the end of the interval, u applied and xdot
        measured over it. The first one
        offered for (robot, step) counts (a republished state is the same measurement); step 0 and
        steps already closed carry nothing."""
        if step <= max(0, self.closed) or robot in self._staged.get(step, {}):
            return
        self.learner.key_of(robot)  # KeyError for an unknown robot, before it is staged
        self._staged.setdefault(step, {})[robot] = (x, u, xdot)
        if len(self._staged[step]) == len(self._order):
            self.close(step)

    def psi(self, robot: str, step: int, x: ArrayLike) -> PsiEstimate:
        """Psi(x) for robot's state of `step`, from the models scheduled for that step."""
        if step - 1 > self.closed:
            self.close(step - 1)
        self._install(step)
        return self.learner.psi(robot, x)

    def close(self, step: int) -> None:
        """Close every step up to `step`: add its samples (robot order), plan its refits."""
        for k in range(self.closed + 1, step + 1):
            self._install(k)
            for robot, (x, u, xdot) in sorted(self._staged.pop(k, {}).items(), key=lambda item: self._order[item[0]]):
                self.learner.add_measured(robot, x, u, xdot, self.dt)
            self._plan(k)
            self.closed = k
        for k in [k for k in self._staged if k <= step]:
            del self._staged[k]

    def _plan(self, k: int) -> None:
        flying = {key for s in self._scheduled for key in s.keys}
        due = set(self.learner.needs_refit())
        if k % self.period == 0:
            due |= set(self.learner.needs_refit(1))
        keys = [key for key in self.learner.keys if key in due and key not in flying]
        if not keys:
            return
        jobs = self.learner.plan(keys)
        if not jobs:
            return
        entry = _Scheduled(k + self.delay, tuple(j.key for j in jobs))
        if self.refitter is None:
            entry.models = {}
            for job in jobs:
                t0 = time.perf_counter()
                try:
                    entry.models[job.key] = job.run()
                except Exception:
                    self.fit_errors += 1
                    continue
                self.learner.record_fit(job, time.perf_counter() - t0)
        else:
            entry.refit = self.refitter.submit(jobs)
        self._scheduled.append(entry)

    def _install(self, step: int) -> None:
        while self._scheduled and self._scheduled[0].ready <= step:
            entry = self._scheduled[0]
            if entry.models is None:
                try:
                    refitter = cast(AsyncRefitter, self.refitter)  # entry.models is None: an asynchronous refit
                    entry.models = refitter.result(cast(Refit, entry.refit), self.wait)
                except TimeoutError:
                    self.late += 1
                    return  # answer with the models installed so far; retried at the next call
                self.fit_errors = refitter.errors
            self.learner.swap(entry.models)
            self._scheduled.popleft()

    def pending(self) -> Mapping[int, tuple[str, ...]]:
        """{ready step: model keys} of the refits planned and not yet installed."""
        return {s.ready: s.keys for s in self._scheduled}
