"""LearnerNode: robot states in, each robot's Psi out, answered on zenoh's callback thread."""

from __future__ import annotations

import logging
import threading
import time
from collections import deque

from mrta.learner.node.trainer import Trainer
from mrta.learner.node.view import LearnerView
from mrta.wire.timing import Timing

NAME = "learner"  # process name: heartbeat key and liveliness token
LATENCY_WINDOW = 100_000


class _Latency:
    """Receive-to-publish times, split by whether a fit was running (thread-safe enough: deque.append)."""

    def __init__(self):
        self.idle: deque = deque(maxlen=LATENCY_WINDOW)
        self.fitting: deque = deque(maxlen=LATENCY_WINDOW)

    def summary(self) -> dict:
        import numpy as np

        out = {}
        for name, d in (("idle", self.idle), ("during_fit", self.fitting)):
            a = np.array(d) * 1e3
            out[name] = (
                {
                    "n": int(a.size),
                    "median_ms": round(float(np.median(a)), 4),
                    "p99_ms": round(float(np.percentile(a, 99)), 4),
                    "max_ms": round(float(a.max()), 4),
                }
                if a.size
                else {"n": 0}
            )
        return out


class StaticModels:
    """The a-priori models behind the same psi() as OnlineLearner's; version 0, never refit."""

    def __init__(self, models: dict):
        from mrta.learner.online import PsiEstimate

        self.models, self._estimate = models, PsiEstimate

    def psi(self, robot, x):
        m = self.models[robot]
        return self._estimate(m.psi(x), 0, m.n_samples)

    def model(self, robot):
        return self.models[robot], 0


class LearnerNode:
    """Callbacks and the trainer loop; transport objects are handed in (testable without zenoh).

    online_learner: learn online (else `source` serves fixed models); realtime: the team runs in
    real time (refits on the trainer's timer) rather than lock-step (the step schedule);
    refit_every (s): the real-time timer and, rounded to steps, the step schedule's period;
    refit_delay: the step schedule's d (None: the scenario's [learner] refit_delay).
    """

    def __init__(
        self,
        scenario,
        source,
        keys,
        drops,
        *,
        online_learner=None,
        refit_every: float = 2.0,
        refit_delay: int | None = None,
        log=None,
        stop: threading.Event | None = None,
        realtime: bool = False,
    ):
        from mrta.wire.bounds import AHEAD_BASE, AHEAD_RATE_LOCKSTEP, Bounds, Budget, ReplayFilter, StateTracks

        self.scenario, self.source, self.keys, self.drops = scenario, source, keys, drops
        self.kinds = {r.id: r.kind for r in scenario.robots}
        self.realtime = realtime
        self.timing = Timing.of(scenario.dt)
        self.tracks = StateTracks(Bounds.from_scenario(scenario), realtime)
        self.replays = ReplayFilter()
        # each robot's state key held to its rate (docs/protocol.md sec. 4.3): the excess not hashed, not decoded
        self.budget = Budget(2.0 / scenario.dt if realtime else AHEAD_RATE_LOCKSTEP, AHEAD_BASE)
        self.clock = time.monotonic  # the receiver's clock (injectable)
        self._answered: dict = {}  # rid -> (step, x, monotonic time) of the last state answered
        self.skipped = 0  # plausible states not answered: one Psi per robot per period
        self.learner = online_learner
        self.refit_every = float(refit_every)
        self.log = log if log is not None else logging.getLogger(NAME)
        self.latency = _Latency()
        self.publishers: dict = {}  # robot -> zenoh publisher (or any .put(bytes)), QoS of the team's mode
        self.published = 0
        self.errors = 0
        self.fit_log: deque = deque(maxlen=10_000)
        self._count_lock = threading.Lock()
        self._learn_lock = threading.Lock()  # every OnlineLearner call (lock-step callbacks, trainer)
        self.trainer: Trainer | None = None  # real time, online: the learning thread's side
        self.stop = stop if stop is not None else threading.Event()
        self.view: LearnerView | None = None  # the live view, when the launcher records or a viewer runs
        self.stepped = self.refitter = None
        if online_learner is not None:
            from mrta.learner.refit import AsyncRefitter
            from mrta.run.embedded import stepped_learner

            # the fits run on its thread; the step schedule takes their results when due, the
            # real-time trainer as they finish
            self.refitter = AsyncRefitter(online_learner, on_fit=self._fitted, on_error=self._fit_failed)
            if realtime:
                self.trainer = Trainer(
                    online_learner, self.refitter, self._learn_lock, self.stop, scenario.dt, refit_every
                )
            else:
                self.stepped = stepped_learner(
                    scenario, online_learner, delay=refit_delay, refit_every=refit_every, refitter=self.refitter
                )

    @property
    def _fitting(self) -> bool:
        return self.refitter is not None and self.refitter.fitting

    def _fitted(self, job, model, seconds: float) -> None:
        self.fit_log.append((job.key, job.n_samples, job.optimize, seconds))
        self.log.debug(
            "refit %s on %d samples (%s) in %.1f ms",
            job.key,
            job.n_samples,
            "optimised" if job.optimize else "theta kept",
            seconds * 1e3,
        )

    def _fit_failed(self, job, exc) -> None:  # the old model keeps serving; the next data tries again
        self.errors += 1
        self.log.error("refit of %s failed: %s: %s", job.key, type(exc).__name__, exc)

    def close(self) -> None:
        """Stop the refit threads (a fit in progress is abandoned: daemon threads)."""
        if self.refitter is not None:
            self.refitter.close()

    # -- zenoh callback thread ---------------------------------------------------------
    def on_state(self, sample) -> None:
        t0 = time.perf_counter()
        try:
            self._answer(sample, t0)
        except Exception as exc:  # never let one message kill the callback; count it
            if self.stop.is_set():  # shutting down: a state arriving while the session closes cannot be answered
                self.log.debug("state not answered at shutdown: %s: %s", type(exc).__name__, exc)
                return
            self.errors += 1
            self.log.log(
                logging.ERROR if self.errors <= 5 else logging.DEBUG,
                "error handling a state: %s: %s",
                type(exc).__name__,
                exc,
            )

    def _answer(self, sample, t0: float) -> None:
        from mrta.wire import OLD, OVER_BUDGET, RobotState

        key = str(sample.key_expr)
        payload = sample.payload.to_bytes() if hasattr(sample.payload, "to_bytes") else sample.payload
        if isinstance(payload, bytes) and payload and self.replays.seen(key, payload):
            self.drops.drop("state", OLD, "a copy of a recent payload")  # a replay or a flood: not decoded
            return
        now = self.clock()
        if not self.budget.allow(key, now):  # beyond its rate (copies aside: they spend none of it), not decoded
            self.drops.drop("state", OVER_BUDGET, key[-80:])
            return
        st = self.drops.decode_sample(sample, RobotState, topic="state", known_robots=self.kinds, kinds=self.kinds)
        if st is None:
            return
        with self._count_lock:
            reason = self.tracks.check(st, now)
            if reason is None and isinstance(payload, bytes):
                self.replays.accepted(key, payload)
            due = reason is None and self._due(st, now)
            if due:
                self._answered[st.robot] = (st.step, st.x, now)
            elif reason is None:
                self.skipped += 1
        if reason is not None:
            self.drops.drop("state", reason, st.robot)
            return
        if self.stepped is not None:  # lock-step online: this step's sample, for the step schedule
            import numpy as np

            with self._learn_lock:
                self.stepped.offer(
                    st.robot,
                    st.step,
                    np.array(st.x, dtype=float),
                    np.array(st.u, dtype=float),
                    np.array(st.xdot, dtype=float),
                )
        if due:
            self._publish(st, t0)
        if self.trainer is not None and st.step != 0:  # step 0 is the initial state: no interval behind it
            self.trainer.offer(st)

    def _due(self, st, now: float) -> bool:
        """At most one Psi per robot per period (0.75 dt apart: a quarter spared for the robots' jitter);
        in lock-step also at once for a new step or state (lock-step runs as fast as the team can)."""
        last = self._answered.get(st.robot)
        if last is None or now - last[2] >= self.timing.psi_period:
            return True
        return not self.realtime and (st.step, st.x) != last[:2]

    def _publish(self, st, t0: float) -> None:
        import numpy as np

        from mrta.wire import Psi, WireError, encode

        x = np.array(st.x, dtype=float)
        if self.stepped is not None:  # lock-step online: the models the step schedule has for this step
            with self._learn_lock:
                est = self.stepped.psi(st.robot, st.step, x)
        else:
            est = self.source.psi(st.robot, x)
        try:
            msg = Psi(st.robot, st.step, st.seq, st.x, est.vertices, est.model_version, est.n_samples)
        except WireError as exc:  # e.g. non-finite vertices from an extreme state: never published
            self.drops.drop("psi", exc.reason, exc.detail)
            return
        self.publishers[st.robot].put(encode(msg))
        if self.view is not None:
            self.view.on_psi(st, est.vertices)
        with self._count_lock:
            self.published += 1
        (self.latency.fitting if self._fitting else self.latency.idle).append(time.perf_counter() - t0)

    def train_loop(self) -> None:
        """Real-time online learning until `stop` (the trainer thread's target); lock-step: returns at once."""
        if self.trainer is not None:
            self.trainer.run()

    def stats(self) -> dict:
        import numpy as np

        out = {
            "published": self.published,
            "skipped": self.skipped,
            "errors": self.errors + (self.trainer.errors if self.trainer is not None else 0),
            "backlog_drops": self.trainer.backlog_drops if self.trainer is not None else 0,
            "drops": {f"{t}:{r}": n for (t, r), n in sorted(self.drops.snapshot().items())},
            "latency": self.latency.summary(),
        }
        if self.fit_log:
            for opt in (False, True):
                s = [d for (_, _, o, d) in self.fit_log if o == opt]
                if s:
                    out[f"fit_{'optimised' if opt else 'theta_kept'}"] = {
                        "n": len(s),
                        "median_ms": round(float(np.median(s)) * 1e3, 2),
                        "max_ms": round(float(np.max(s)) * 1e3, 2),
                        "max_samples": max(n for (_, n, o, _) in self.fit_log if o == opt),
                    }
        if self.stepped is not None:
            out["schedule"] = {
                "refit_delay": self.stepped.delay,
                "refit_period": self.stepped.period,
                "closed_step": self.stepped.closed,
                "late": self.stepped.late,
            }
        if self.learner is not None:
            out["robots"] = {
                rid: {k: v[k] for k in ("buffer", "offered", "rejected", "model_version", "refits")}
                for rid, v in self.learner.stats().items()
            }
        return out
