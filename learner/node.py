"""The learner process, `mrta learner`: robot states in, each robot's Psi hull vertices out.

    mrta learner --scenario exp1 --connect tcp/127.0.0.1:7447            # a-priori GPs
    mrta learner --scenario exp1 --online -e tcp/...                     # learned while the team works
    mrta learner --scenario exp1 --online --realtime -e tcp/...          # ... by a real-time team

Subscribes to every robot's state (`mrta/<team>/robot/*/state`) and answers valid, plausible
RobotStates of scenario robots with a Psi on `mrta/<team>/psi/<robot>`: the vertices of
the robot's disturbance box at that state, with the state's step and seq, computed on the
zenoh callback thread from the current model, so the answer never waits for training.
At most one Psi per robot per period (0.75 dt apart); in lock-step (default) also at once
for each new step. Real time (`--realtime`, which the launcher passes for a real-time team)
publishes with congestion control drop.
Malformed, spoofed, unknown-robot or wrong-kind states, and states the robot cannot have
reached (mrta.wire.bounds: outside the arena, old or far-ahead seq, a jump) are counted
(DropCounter) and dropped; the process keeps serving.

A-priori mode (default): the models are `mrta.run.embedded.disturbance_models(scenario, seed)`,
the embedded run's own, and the payload's x is the float64 state the agent sent, so Psi is
bit-identical to the embedded run's at the same state (the lock-step equivalence of the
distributed system relies on it). model_version stays 0.

Online mode: starts from no data (zero disturbance); mrta.learner.online.OnlineLearner holds the
samples and models, mrta.learner.refit runs the fits on background threads.
- Lock-step (default): the states follow the deterministic step schedule of the embedded run
  (mrta.learner.refit.SteppedLearner, the scenario's [learner] refit_delay, or --refit-delay): the
  state of step k >= 1 carries the sample of the interval k-1 -> k; a refit started at step k
  (from the samples up to step k) answers the states of steps >= k + d, and the answer to a
  state of step k waits for the refits due by then (the allocator waits for a lock-step Psi up
  to its --psi-timeout). So `mrta launch --online` equals `mrta run --online`, step for step.
  These states are answered on the zenoh callback thread.
- Real time (`--realtime`, which the launcher passes for a real-time team): the callback
  answers from the current model slot (an atomic read), then hands the state to the trainer
  thread through a bounded queue (full: counted, dropped). The trainer adds the samples and submits a robot's refit when `--refit-samples` new samples
  are stored or, if it has any new sample, every `--refit-every` seconds; the fits run on an
  AsyncRefitter's thread and are swapped in as they finish, model_version + 1. Fits are
  bounded by the buffer capacity (~15 ms at 200 samples with the hyperparameters kept,
  ~0.05-0.4 s when re-optimised, which OnlineLearner does only every few refits). numpy/LAPACK
  release the GIL during the heavy parts; the switch interval is lowered to 1 ms so the
  callback waits at most that long for the GIL while a fit runs in Python code;
- main thread: heartbeat every second until SIGINT/SIGTERM or the launcher's death
  (mrta.wire.process.stop_event), then stops the trainer, closes the session (try/finally)
  and logs one `stats {json}` line on stderr: Psi published, drops by reason,
  receive-to-publish latency with and without a fit running, fit times.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time
from collections import deque

HEARTBEAT_PERIOD = 1.0  # s
NAME = "learner"  # process name: heartbeat key and liveliness token
QUEUE_SIZE = 10_000  # states waiting for the trainer (~80 s of a 4-robot team at 30 Hz)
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


class _StaticModels:
    """The a-priori models behind the same psi() as OnlineLearner's; version 0, never refit."""

    def __init__(self, models: dict):
        from mrta.learner.online import PsiEstimate

        self.models, self._estimate = models, PsiEstimate

    def psi(self, robot, x):
        m = self.models[robot]
        return self._estimate(m.psi(x), 0, m.n_samples)

    def model(self, robot):
        return self.models[robot], 0


class _LearnerView:
    """The learner in the team's live view: each robot's Psi box (PSI_EVERY-th answer) and, every
    FIELD_PERIOD seconds, its GP's mean disturbance over an arena grid at the robot's newest heading."""

    PSI_EVERY = 3
    FIELD_PERIOD = 5.0  # s
    GRID = (13, 9)  # points along x, y

    def __init__(self, plog, scenario, source):
        import numpy as np

        from mrta.run import viz_processes as vp

        self.plog, self.source, self.vp = plog, source, vp
        self.kinds = {r.id: r.kind for r in scenario.robots}
        from mrta.sim.world import Arena

        a = Arena()
        gx, gy = np.meshgrid(
            np.linspace(a.x_min + 0.1, a.x_max - 0.1, self.GRID[0]),
            np.linspace(a.y_min + 0.1, a.y_max - 0.1, self.GRID[1]),
        )
        self.points = np.column_stack([gx.ravel(), gy.ravel()])
        self.count: dict = {}
        self.newest: dict = {}  # robot -> (x, t)
        self.next_field = 0.0

    def on_psi(self, st, vertices) -> None:
        self.newest[st.robot] = (st.x, st.t)
        n = self.count[st.robot] = self.count.get(st.robot, 0) + 1
        if n % self.PSI_EVERY == 1:
            self.plog.submit(self.vp.log_psi, st.robot, st.step, st.t, st.x, vertices)

    def tick(self, now: float) -> None:
        """From the main loop: the mean fields, when due (a GP prediction per robot, off the callbacks)."""
        import numpy as np

        if now < self.next_field or not self.newest:
            return
        self.next_field = now + self.FIELD_PERIOD
        for rid, (x, t) in list(self.newest.items()):
            try:
                gp = self.source.model(rid)[0]
            except (KeyError, AttributeError):
                continue
            states = np.tile(np.asarray(x, dtype=float), (len(self.points), 1))
            states[:, :2] = self.points  # the grid's positions, the robot's own heading (and the rest)
            mean, _ = gp.box(states)
            self.plog.submit(self.vp.log_field, rid, t, self.points, mean)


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
        from mrta.wire.bounds import Bounds, ReplayFilter, StateTracks

        self.scenario, self.source, self.keys, self.drops = scenario, source, keys, drops
        self.kinds = {r.id: r.kind for r in scenario.robots}
        self.realtime = realtime
        self.tracks = StateTracks(Bounds.from_scenario(scenario), realtime)
        self.replays = ReplayFilter()
        self._answered: dict = {}  # rid -> (step, x, monotonic time) of the last state answered
        self.skipped = 0  # plausible states not answered: one Psi per robot per period
        self.learner = online_learner
        self.refit_every = float(refit_every)
        self.log = log if log is not None else logging.getLogger(NAME)
        self.latency = _Latency()
        self.publishers: dict = {}  # robot -> zenoh publisher (or any .put(bytes)), QoS of the team's mode
        self.published = 0
        self.errors = 0
        self.backlog_drops = 0
        self.fit_log: deque = deque(maxlen=10_000)
        self._count_lock = threading.Lock()
        self._learn_lock = threading.Lock()  # every OnlineLearner call (lock-step callbacks, trainer)
        self._queue = None
        self.stop = stop if stop is not None else threading.Event()
        self.view: _LearnerView | None = None  # the live view, when the launcher records or a viewer runs
        self.stepped = self.refitter = None
        if online_learner is not None:
            import queue

            from mrta.learner.refit import AsyncRefitter
            from mrta.run.embedded import stepped_learner

            # the fits run on its thread; the step schedule takes their results when due, the
            # real-time trainer as they finish
            self.refitter = AsyncRefitter(online_learner, on_fit=self._fitted, on_error=self._fit_failed)
            if realtime:
                self._queue = queue.Queue(maxsize=QUEUE_SIZE)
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
        from mrta.wire import OLD, RobotState

        key = str(sample.key_expr)
        payload = sample.payload.to_bytes() if hasattr(sample.payload, "to_bytes") else sample.payload
        if isinstance(payload, bytes) and payload and self.replays.seen(key, payload):
            self.drops.drop("state", OLD, "a copy of a recent payload")  # a replay or a flood: not decoded
            return
        st = self.drops.decode_sample(sample, RobotState, topic="state", known_robots=self.kinds, kinds=self.kinds)
        if st is None:
            return
        now = time.monotonic()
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
        if self._queue is not None and st.step != 0:  # step 0 is the initial state: no interval behind it
            try:
                self._queue.put_nowait(st)
            except Exception:  # queue.Full: the trainer is far behind; newest samples are dropped
                self.backlog_drops += 1

    def _due(self, st, now: float) -> bool:
        """At most one Psi per robot per period (0.75 dt apart: a quarter spared for the robots' jitter);
        in lock-step also at once for a new step or state (lock-step runs as fast as the team can)."""
        last = self._answered.get(st.robot)
        if last is None or now - last[2] >= 0.75 * self.scenario.dt:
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

    # -- trainer thread (real time) ---------------------------------------------------
    def _drain(self, timeout: float = 0.0) -> int:
        """Move queued states into the learner; wait up to `timeout` for the first one."""
        import queue

        import numpy as np

        got = []
        while True:
            try:
                got.append(self._queue.get(timeout=timeout) if (timeout > 0 and not got) else self._queue.get_nowait())
            except queue.Empty:
                break
        with self._learn_lock:
            for st in got:
                try:  # the sample belongs to the state where u acted, one interval before st.x
                    self.learner.add_measured(
                        st.robot, np.array(st.x), np.array(st.u), np.array(st.xdot), self.scenario.dt
                    )
                except ValueError:  # cannot happen for a validated state of the right kind
                    self.errors += 1
        return len(got)

    def train_loop(self) -> None:
        """Real-time online learning until `stop`: samples in, refits submitted and swapped in as they finish."""
        if self._queue is None:  # lock-step: the step schedule does the learning
            return
        last = time.monotonic()
        while not self.stop.is_set():
            self._drain(timeout=0.05)
            now = time.monotonic()
            with self._learn_lock:
                self.refitter.poll()
                due = self.learner.needs_refit()
                if now - last >= self.refit_every:
                    due = self.learner.needs_refit(1)
                    last = now
                if self.refitter.busy or not due:  # one round of refits at a time, as the data allows
                    continue
                for job in self.learner.plan(due):
                    self.refitter.submit([job])  # one batch per model: each is swapped in as soon as it is done

    def stats(self) -> dict:
        import numpy as np

        out = {
            "published": self.published,
            "skipped": self.skipped,
            "errors": self.errors,
            "backlog_drops": self.backlog_drops,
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


def main(
    conf,
    scenario,
    *,
    team: str = "default",
    seed: int = 0,
    online: bool = False,
    refit_every: float | None = None,
    refit_samples: int | None = None,
    optimize_every: int | None = None,
    refit_delay: int | None = None,
    verbose: bool = False,
    models: dict | None = None,
    stop: threading.Event | None = None,
    name: str = NAME,
    realtime: bool = False,
) -> int:
    """Run the learner until SIGINT/SIGTERM, the launcher's death, or `stop` is set. Returns 0.

    The online refit parameters default to the scenario's [learner] table."""
    import zenoh

    from mrta.errors import UserError
    from mrta.learner.gp import DisturbanceGP, GPConfig
    from mrta.wire import DropCounter, Keys, new_instance
    from mrta.wire.process import Heartbeater, say_ready, setup_logging, stop_event
    from mrta.wire.session import put_options

    log = setup_logging(NAME, verbose)
    keys = Keys(team)
    kinds = {r.id: r.kind for r in scenario.robots}
    lc = scenario.learner
    learner = None
    refit_every = lc.refit_every if refit_every is None else refit_every
    if online:
        from mrta.run.embedded import online_learner

        learner = online_learner(scenario, seed, refit_samples=refit_samples, optimize_every=optimize_every)
        source = learner
    else:
        if models is None:
            from mrta.run.embedded import disturbance_models

            t0 = time.perf_counter()
            try:
                models = disturbance_models(scenario, seed)
            except (ValueError, OSError) as exc:  # a bad or missing model file named by the scenario
                raise UserError(str(exc)) from exc
            log.info("a-priori models for %s in %.1f s", ", ".join(models), time.perf_counter() - t0)
        models = dict(models)
        for rid, kind in kinds.items():
            if rid not in models:  # the embedded run gives such a robot no Psi: zero is the same rows
                models[rid] = DisturbanceGP(GPConfig(kind=kind, k_c=lc.k_c, d_max=lc.d_max))
            elif models[rid].config.kind != kind:
                raise UserError(
                    f"model for robot {rid!r} is for a {models[rid].config.kind}, the scenario's {rid} is a {kind}"
                )
        source = _StaticModels(models)

    stop = stop if stop is not None else stop_event()
    node = LearnerNode(
        scenario,
        source,
        keys,
        DropCounter(),
        online_learner=learner,
        refit_every=refit_every,
        refit_delay=refit_delay,
        log=log,
        stop=stop,
        realtime=realtime,
    )
    from mrta.run.live import ProcessLog

    plog = ProcessLog.from_env()
    if plog is not None:
        node.view = _LearnerView(plog, scenario, source)
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(0.001)  # the callback waits at most ~1 ms for the GIL while a fit runs
    trainer = None
    try:
        try:
            session = zenoh.open(conf)
        except Exception as exc:  # e.g. a client with no reachable router
            raise UserError(f"cannot open the zenoh session: {exc}") from exc
        try:
            for rid in kinds:  # real time: congestion control drop, never block (docs/protocol.md sec. 6)
                node.publishers[rid] = session.declare_publisher(
                    keys.psi(rid), **put_options("psi", lockstep=not realtime)
                )
            # held until the session closes: a dropped token is undeclared
            token = session.liveliness().declare_token(keys.alive("learner", name, new_instance()))  # noqa: F841
            heart = Heartbeater(session, keys, name, "learner", period=HEARTBEAT_PERIOD, lockstep=not realtime)
            if learner is not None and realtime:
                trainer = threading.Thread(target=node.train_loop, name="learner-trainer", daemon=True)
                trainer.start()
            subscriber = session.declare_subscriber(keys.all_states, node.on_state)  # noqa: F841
            say_ready("learner ready")
            while not stop.is_set():
                heart.beat()
                if node.view is not None:
                    node.view.tick(time.monotonic())
                stop.wait(min(HEARTBEAT_PERIOD, 0.2))
        finally:
            stop.set()
            if trainer is not None:
                trainer.join(timeout=0.5)
            node.close()  # a fit in progress is abandoned (daemon threads)
            session.close()
            if plog is not None:
                plog.close()
    finally:
        sys.setswitchinterval(old_switch)
    log.info("stats %s", json.dumps(node.stats()))
    return 0


def _cmd_learner(args) -> int:
    from mrta.config import load_scenario
    from mrta.errors import UserError
    from mrta.wire.process import default_router
    from mrta.wire.session import config_from_args

    if args.refit_every is not None and not args.refit_every > 0:
        raise UserError(f"--refit-every must be > 0, got {args.refit_every}")
    if any(v is not None and v < 1 for v in (args.refit_samples, args.optimize_every, args.refit_delay)):
        raise UserError("--refit-samples, --optimize-every and --refit-delay must be >= 1")
    scenario = load_scenario(args.scenario)
    try:
        from mrta.wire import Keys, WireError

        Keys(args.team)
    except WireError as exc:
        raise UserError(f"--team: {exc}") from exc
    try:
        conf = config_from_args(default_router(args))
    except ValueError as exc:  # a bad --config file or endpoint, a missing --secure identity
        raise UserError(f"zenoh configuration: {exc}") from exc
    return main(
        conf,
        scenario,
        team=args.team,
        seed=args.seed,
        online=args.online,
        realtime=args.realtime,
        refit_every=args.refit_every,
        refit_samples=args.refit_samples,
        optimize_every=args.optimize_every,
        refit_delay=args.refit_delay,
        verbose=args.verbose,
        name=args.name,
    )


def add_command(sub) -> None:
    from mrta.wire.process import add_node_args

    p = sub.add_parser(
        "learner",
        help="the learner process: robot states in, Psi hull vertices out",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", required=True, help="scenario TOML file, or a name in deploy/scenarios (exp1, exp2)")
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the a-priori collection drive (as `mrta run --seed`); online: the optimiser's",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="the team runs in real time: Psi at most once per robot per period, never blocking, "
        "online refits on a timer (default: lock-step, once per robot per step, online refits "
        "on the deterministic step schedule of `mrta run --online`)",
    )
    p.add_argument(
        "--online",
        action="store_true",
        help="learn the GPs from the robots' streams, starting from no data (default: a-priori models)",
    )
    p.add_argument(
        "--refit-every",
        type=float,
        default=None,
        metavar="S",
        help="online: refit a model with new samples at least every S seconds (lock-step: every "
        "round(S / dt) steps; default: the scenario's [learner] refit_every, 2)",
    )
    p.add_argument(
        "--refit-samples",
        type=int,
        default=None,
        metavar="N",
        help="online: refit a model as soon as N new samples are stored (default: [learner], 25)",
    )
    p.add_argument(
        "--optimize-every",
        type=int,
        default=None,
        metavar="K",
        help="online: re-optimise the hyperparameters every K refits (default: [learner], 5; "
        "also when the data doubled); the others keep them",
    )
    p.add_argument(
        "--refit-delay",
        type=int,
        default=None,
        metavar="D",
        help="online, lock-step: a refit started at step k answers the states of steps >= k + D "
        "(default: the scenario's [learner] refit_delay; as `mrta run --online`)",
    )
    add_node_args(p, name_default=NAME)
    p.set_defaults(func=_cmd_learner)
