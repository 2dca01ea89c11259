"""The learner process, `mrta learner`: robot states in, each robot's Psi hull vertices out.

    mrta learner --scenario exp1 --connect tcp/127.0.0.1:7447            # a-priori GPs
    mrta learner --scenario exp1 --online --refit-every 2 -e tcp/...     # learned while the team works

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

Online mode: starts from no data (zero disturbance). Threads:
- zenoh callback thread(s): decode, Psi from the current model slot (an atomic read), put,
  then hand the state to the trainer through a bounded queue (full: counted, dropped);
- trainer thread: drains the queue into learner.online.OnlineLearner (labels, bounded
  buffers), and refits a robot when `--refit-samples` new samples are stored or, if it has
  any new sample, every `--refit-every` seconds; the fit runs here, the new model is
  swapped in atomically, model_version + 1. Fits are bounded by the buffer capacity
  (~15 ms at 200 samples with the hyperparameters kept, ~0.05-0.4 s when re-optimised,
  which OnlineLearner does only every few refits). numpy/LAPACK release the GIL during
  the heavy parts; the switch interval is lowered to 1 ms so the callback waits at most
  that long for the GIL while a fit runs in Python code;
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
            out[name] = ({"n": int(a.size), "median_ms": round(float(np.median(a)), 4),
                          "p99_ms": round(float(np.percentile(a, 99)), 4), "max_ms": round(float(a.max()), 4)}
                         if a.size else {"n": 0})
        return out


class _StaticModels:
    """The a-priori models behind the same psi() as OnlineLearner's; version 0, never refit."""

    def __init__(self, models: dict):
        from learner.online import PsiEstimate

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
        from sim.world import Arena

        a = Arena()
        gx, gy = np.meshgrid(np.linspace(a.x_min + 0.1, a.x_max - 0.1, self.GRID[0]),
                             np.linspace(a.y_min + 0.1, a.y_max - 0.1, self.GRID[1]))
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
    """Callbacks and the trainer loop; transport objects are handed in (testable without zenoh)."""

    def __init__(self, scenario, source, keys, drops, *, online_learner=None, refit_every: float = 2.0,
                 log=None, stop: threading.Event | None = None, realtime: bool = False):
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
        self._fitting = False
        self._count_lock = threading.Lock()
        self._queue = None
        self.stop = stop if stop is not None else threading.Event()
        self.view: _LearnerView | None = None  # the live view, when the launcher records or a viewer runs
        if online_learner is not None:
            import queue

            self._queue = queue.Queue(maxsize=QUEUE_SIZE)

    # -- zenoh callback thread ---------------------------------------------------------
    def on_state(self, sample) -> None:
        t0 = time.perf_counter()
        try:
            self._answer(sample, t0)
        except Exception as exc:  # never let one message kill the callback; count it
            self.errors += 1
            self.log.log(logging.ERROR if self.errors <= 5 else logging.DEBUG,
                         "error handling a state: %s: %s", type(exc).__name__, exc)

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

    # -- trainer thread ----------------------------------------------------------------
    def _drain(self, timeout: float = 0.0) -> int:
        """Move queued states into the learner; wait up to `timeout` for the first one."""
        import queue

        from learner.online import interval_start

        n = 0
        while True:
            try:
                st = self._queue.get(timeout=timeout) if (timeout > 0 and n == 0) else self._queue.get_nowait()
            except queue.Empty:
                return n
            # The sample belongs to the state where u acted, one interval before st.x.
            x0 = interval_start(st.kind, st.x, st.xdot, self.scenario.dt)
            try:
                self.learner.add(st.robot, x0, st.u, st.xdot)
            except ValueError:  # cannot happen for a validated state of the right kind
                self.errors += 1
            n += 1

    def train_loop(self) -> None:
        last = time.monotonic()
        while not self.stop.is_set():
            self._drain(timeout=0.05)
            now = time.monotonic()
            due = self.learner.needs_refit()
            if now - last >= self.refit_every:
                due = self.learner.needs_refit(1)
                last = now
            if not due:
                continue
            for job in self.learner.plan(due):
                if self.stop.is_set():
                    return
                self._fitting = True
                t = time.perf_counter()
                try:
                    model = job.run()
                except Exception as exc:  # keep serving the old model; try again with the next data
                    self.errors += 1
                    self.log.error("refit of %s failed: %s: %s", job.robot, type(exc).__name__, exc)
                    continue
                finally:
                    self._fitting = False
                dt = time.perf_counter() - t
                self.learner.record_fit(job, dt)
                self.learner.swap({job.robot: model})
                self.fit_log.append((job.robot, job.n_samples, job.optimize, dt))
                self.log.debug("refit %s on %d samples (%s) in %.1f ms -> version %d", job.robot, job.n_samples,
                               "optimised" if job.optimize else "theta kept", dt * 1e3,
                               self.learner.model(job.robot)[1])
                self._drain()  # keep the buffers current between robots' fits

    def stats(self) -> dict:
        import numpy as np

        out = {"published": self.published, "skipped": self.skipped, "errors": self.errors,
               "backlog_drops": self.backlog_drops,
               "drops": {f"{t}:{r}": n for (t, r), n in sorted(self.drops.snapshot().items())},
               "latency": self.latency.summary()}
        if self.fit_log:
            for opt in (False, True):
                s = [d for (_, _, o, d) in self.fit_log if o == opt]
                if s:
                    out[f"fit_{'optimised' if opt else 'theta_kept'}"] = {
                        "n": len(s), "median_ms": round(float(np.median(s)) * 1e3, 2),
                        "max_ms": round(float(np.max(s)) * 1e3, 2),
                        "max_samples": max(n for (_, n, o, _) in self.fit_log if o == opt)}
        if self.learner is not None:
            out["robots"] = {rid: {k: v[k] for k in ("buffer", "offered", "rejected", "model_version", "refits")}
                             for rid, v in self.learner.stats().items()}
        return out


def main(conf, scenario, *, team: str = "default", seed: int = 0, online: bool = False, realtime: bool = False,
         refit_every: float = 2.0, refit_samples: int = 25, optimize_every: int = 5,
         verbose: bool = False, models: dict | None = None, stop: threading.Event | None = None,
         name: str = NAME) -> int:
    """Run the learner until SIGINT/SIGTERM, the launcher's death, or `stop` is set. Returns 0."""
    import zenoh

    from mrta.wire.process import Heartbeater, say_ready, setup_logging, stop_event
    from learner.gp import DisturbanceGP, GPConfig
    from mrta.errors import UserError
    from mrta.wire import DropCounter, Keys, new_instance
    from mrta.wire.session import put_options

    log = setup_logging(NAME, verbose)
    keys = Keys(team)
    kinds = {r.id: r.kind for r in scenario.robots}
    lc = scenario.learner
    learner = None
    if online:
        from learner.online import OnlineLearner

        learner = OnlineLearner(kinds, k_c=lc.k_c, d_max=lc.d_max, capacity=lc.capacity,
                                refit_samples=refit_samples, optimize_every=optimize_every, seed=seed)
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
                raise UserError(f"model for robot {rid!r} is for a {models[rid].config.kind}, "
                                f"the scenario's {rid} is a {kind}")
        source = _StaticModels(models)

    stop = stop if stop is not None else stop_event()
    node = LearnerNode(scenario, source, keys, DropCounter(), online_learner=learner,
                       refit_every=refit_every, log=log, stop=stop, realtime=realtime)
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
                node.publishers[rid] = session.declare_publisher(keys.psi(rid),
                                                                 **put_options("psi", lockstep=not realtime))
            # held until the session closes: a dropped token is undeclared
            token = session.liveliness().declare_token(keys.alive("learner", name, new_instance()))  # noqa: F841
            heart = Heartbeater(session, keys, name, "learner", period=HEARTBEAT_PERIOD, lockstep=not realtime)
            if learner is not None:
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
                trainer.join(timeout=0.5)  # a fit in progress finishes or is abandoned (daemon thread)
            session.close()
            if plog is not None:
                plog.close()
    finally:
        sys.setswitchinterval(old_switch)
    log.info("stats %s", json.dumps(node.stats()))
    return 0


def _cmd_learner(args) -> int:
    from mrta.errors import UserError
    from mrta.config import load_scenario
    from mrta.wire.process import default_router
    from mrta.wire.session import config_from_args

    if not args.refit_every > 0:
        raise UserError(f"--refit-every must be > 0, got {args.refit_every}")
    if args.refit_samples < 1 or args.optimize_every < 1:
        raise UserError("--refit-samples and --optimize-every must be >= 1")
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
    return main(conf, scenario, team=args.team, seed=args.seed, online=args.online, realtime=args.realtime,
                refit_every=args.refit_every, refit_samples=args.refit_samples,
                optimize_every=args.optimize_every, verbose=args.verbose, name=args.name)


def add_command(sub) -> None:
    from mrta.wire.process import add_node_args

    p = sub.add_parser("learner", help="the learner process: robot states in, Psi hull vertices out",
                       description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", required=True, help="scenario TOML file, or a name in deploy/scenarios (exp1, exp2)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the a-priori collection drive (as `mrta run --seed`); online: the optimiser's")
    p.add_argument("--realtime", action="store_true",
                   help="the team runs in real time: Psi at most once per robot per period, never blocking "
                        "(default: lock-step, once per robot per step)")
    p.add_argument("--online", action="store_true",
                   help="learn the GPs from the robots' streams, starting from no data (default: a-priori models)")
    p.add_argument("--refit-every", type=float, default=2.0, metavar="S",
                   help="online: refit a robot with new samples at least every S seconds (default 2)")
    p.add_argument("--refit-samples", type=int, default=25, metavar="N",
                   help="online: refit a robot as soon as N new samples are stored (default 25)")
    p.add_argument("--optimize-every", type=int, default=5, metavar="K",
                   help="online: re-optimise the hyperparameters every K refits (default 5; "
                        "also when the data doubled); the others keep them")
    add_node_args(p, name_default=NAME)
    p.set_defaults(func=_cmd_learner)
