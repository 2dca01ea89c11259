"""`mrta learner`'s process: the models, the zenoh session and the heartbeat loop around LearnerNode."""

from __future__ import annotations

import json
import sys
import threading
import time

from mrta.learner.node.node import NAME, LearnerNode, StaticModels
from mrta.learner.node.view import LearnerView

HEARTBEAT_PERIOD = 1.0  # s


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
    level: str = "info",
    models: dict | None = None,
    stop: threading.Event | None = None,
    name: str = NAME,
    realtime: bool = False,
) -> int:
    """Run the learner until SIGINT/SIGTERM, the launcher's death, or `stop` is set. Returns 0.

    The online refit parameters default to the scenario's [learner] table."""
    from mrta.run.live import ProcessLog
    from mrta.wire import DropCounter, Keys
    from mrta.wire.process import setup_logging, stop_event

    log = setup_logging(NAME, level)
    keys = Keys(team)
    refit_every = scenario.learner.refit_every if refit_every is None else refit_every
    learner = None
    if online:
        from mrta.run.embedded import online_learner

        learner = online_learner(scenario, seed, refit_samples=refit_samples, optimize_every=optimize_every)
        source = learner
    else:
        source = StaticModels(_apriori_models(scenario, seed, models, log))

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
    plog = ProcessLog.from_env()
    if plog is not None:
        node.view = LearnerView(plog, scenario, source)
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(0.001)  # the callback waits at most ~1 ms for the GIL while a fit runs
    try:
        _serve(node, conf, keys, name, plog)
    finally:
        sys.setswitchinterval(old_switch)
    log.info("stats %s", json.dumps(node.stats()))
    return 0


def _apriori_models(scenario, seed: int, models: dict | None, log) -> dict:
    """The a-priori models, one per scenario robot (the embedded run's, unless given); a wrong kind is a UserError."""
    from mrta.errors import UserError
    from mrta.learner.gp import DisturbanceGP, GPConfig

    lc = scenario.learner
    if models is None:
        from mrta.run.embedded import disturbance_models

        t0 = time.perf_counter()
        try:
            models = disturbance_models(scenario, seed)
        except (ValueError, OSError) as exc:  # a bad or missing model file named by the scenario
            raise UserError(str(exc)) from exc
        log.info("a-priori models for %s in %.1f s", ", ".join(models), time.perf_counter() - t0)
    models = dict(models)
    for r in scenario.robots:
        if r.id not in models:  # the embedded run gives such a robot no Psi: zero is the same rows
            models[r.id] = DisturbanceGP(GPConfig(kind=r.kind, k_c=lc.k_c, d_max=lc.d_max))
        elif models[r.id].config.kind != r.kind:
            raise UserError(
                f"model for robot {r.id!r} is for a {models[r.id].config.kind}, the scenario's {r.id} is a {r.kind}"
            )
    return models


def _serve(node: LearnerNode, conf, keys, name: str, plog) -> None:
    """The session: Psi publishers, the token, the heartbeat loop until `node.stop`; everything closed after."""
    import zenoh

    from mrta.errors import UserError
    from mrta.wire import new_instance
    from mrta.wire.process import Heartbeater, say_ready
    from mrta.wire.session import put_options

    stop, realtime, trainer = node.stop, node.realtime, None
    try:
        session = zenoh.open(conf)
    except Exception as exc:  # e.g. a client with no reachable router
        raise UserError(f"cannot open the zenoh session: {exc}") from exc
    try:
        for rid in node.kinds:  # real time: congestion control drop, never block (docs/protocol.md sec. 6)
            node.publishers[rid] = session.declare_publisher(keys.psi(rid), **put_options("psi", lockstep=not realtime))
        # held until the session closes: a dropped token is undeclared
        token = session.liveliness().declare_token(keys.alive("learner", name, new_instance()))  # noqa: F841 (held, not read)
        heart = Heartbeater(session, keys, name, "learner", period=HEARTBEAT_PERIOD, lockstep=not realtime)
        if node.trainer is not None:
            trainer = threading.Thread(target=node.train_loop, name="learner-trainer", daemon=True)
            trainer.start()
        subscriber = session.declare_subscriber(keys.all_states, node.on_state)  # noqa: F841 (held, not read)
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


def cmd_learner(args) -> int:
    from mrta.config import load_scenario
    from mrta.errors import UserError
    from mrta.wire.process import default_router, log_level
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
        level=log_level(args),
        name=args.name,
    )
