"""`mrta allocator`: the process shell around AllocatorNode (session, tokens, heartbeats, outputs, arguments)."""

from __future__ import annotations

import gc
import logging
import threading
import time
from dataclasses import replace
from pathlib import Path

import zenoh

from mrta.allocator.node.lockstep import LockstepLoop
from mrta.allocator.node.node import AllocatorNode, Observers
from mrta.allocator.node.realtime import RealtimeLoop
from mrta.run.live import LiveView
from mrta.run.outputs import output_dir, save, summary_table, write_outputs
from mrta.wire.process import (
    Heartbeater,
    apply_rt_priority,
    default_router,
    log_level,
    say_ready,
    setup_logging,
    stop_event,
)

log = logging.getLogger("mrta.allocator")


def make_loop(node: AllocatorNode, state_max_age: float | None = None) -> LockstepLoop | RealtimeLoop:
    """The node's loop: the real-time one (`state_max_age` s, default max(0.5 s, 5 dt)) or the lock-step gate."""
    if not node.realtime:
        return LockstepLoop(node)
    return RealtimeLoop(node, node.schedule, node.timing.state_max_age if state_max_age is None else state_max_age)


def main(
    conf: zenoh.Config,
    scenario,
    mode: str = "robust",
    seed: int = 0,
    team: str = "default",
    realtime: bool = False,
    steps: int | None = None,
    out: Path | None = None,
    name: str = "allocator",
    rerun_url=None,
    recording_id: str | None = None,
    record: str | None = None,
    stop: threading.Event | None = None,
    ready=say_ready,
    observers: Observers | None = None,
    plots: bool = True,
    state_max_age: float | None = None,
    **options,
) -> int:
    """Run the allocator until the scenario's steps are done or SIGINT/SIGTERM; write the outputs.

    `observers` watch the run (mrta.allocator.node.node.Observers); `plots=False` writes trace.csv and
    summary.json only (benchmarks: the plots and the .rrd cost seconds of CPU after the run).
    """
    stop = stop if stop is not None else stop_event()
    out = Path(out) if out is not None else Path("out") / scenario.name
    view = LiveView(scenario, recording_id, rerun_url, record, block=not realtime) if (rerun_url or record) else None
    wall0 = time.perf_counter()
    node = None
    try:
        with zenoh.open(conf) as session:
            node = AllocatorNode(
                session, scenario, mode, seed, team, realtime, steps, stop, view=view, observers=observers, **options
            )
            loop = make_loop(node, state_max_age)
            node.subscribe()
            beats = Heartbeater(session, node.keys, name, "allocator", lockstep=not realtime)
            with session.liveliness().declare_token(node.keys.alive("allocator", name, node.instance)):
                log.info(
                    "%s, %s mode, %s, %d steps of %.4g s, instance %s",
                    scenario.name,
                    mode,
                    f"real time ({node.schedule} schedule)" if realtime else "lock-step",
                    node.n_steps,
                    scenario.dt,
                    node.instance,
                )
                ready("allocator ready")
                if node.wait_for_team(beats):
                    # what the set-up left (modules, the compiled kernels) out of the cyclic garbage collector's
                    # sight: a full collection of it took a period or more, at any step (docs/performance.md sec. 3)
                    gc.collect()
                    gc.freeze()
                    wall0 = time.perf_counter()
                    node.observers.call("start", node)
                    try:
                        loop.run(beats)
                    finally:
                        node.observers.call("end", node)
    finally:
        if view is not None:
            view.close()
    wall = time.perf_counter() - wall0
    if node is None or node.k == 0:
        log.warning("no step was run: nothing written")
        return 0
    return _write(node, out, wall, plots, record)


def _write(node: AllocatorNode, out: Path, wall: float, plots: bool, record: str | None) -> int:
    """The run's outputs (plots and the recording too unless interrupted), the last log line and the summary table."""
    scenario, realtime = node.scenario, node.realtime
    result = node.result()
    interrupted = node.k < node.n_steps
    summary, out = save(write_outputs, result, out, wall, full=plots and not interrupted, record=record)
    dropped = result.events["dropped"]
    log.info(
        "%s after %d steps (%.1f s); dropped messages: %s; outputs in %s/",
        "interrupted" if interrupted else "done",
        node.k,
        wall,
        dropped or "none",
        out,
    )
    if not interrupted:
        print(f"{scenario.name} ({'real time' if realtime else 'lock-step'}, distributed)", flush=True)
        print(summary_table([summary]), flush=True)
    return 0


def cmd_allocator(args, observers: Observers | None = None, plots: bool = True) -> int:
    """`mrta allocator` (its arguments: allocator/node/arguments.py)."""
    from mrta.config import load_scenario
    from mrta.errors import UserError
    from mrta.wire.session import config_from_args

    setup_logging("allocator", log_level(args))
    scenario = load_scenario(args.scenario)
    if getattr(args, "open", False):  # --open (a Namespace built by hand may lack it)
        scenario = replace(scenario, open=True)
    output_dir(Path(args.out) if args.out else Path("out") / scenario.name)  # before any step: nothing lost
    if args.steps is not None and args.steps <= 0:
        raise UserError("--steps must be > 0")
    for flag in ("state_timeout", "psi_timeout", "psi_max_age", "start_timeout", "state_max_age"):
        if getattr(args, flag) is not None and getattr(args, flag) < 0:
            raise UserError(f"--{flag.replace('_', '-')} must be >= 0")
    try:
        conf = config_from_args(default_router(args))
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    apply_rt_priority(args.rt_priority, log)
    try:
        return main(
            conf,
            scenario,
            args.mode,
            args.seed,
            args.team,
            args.realtime,
            args.steps,
            Path(args.out) if args.out else None,
            args.name,
            args.rerun_url,
            args.recording_id,
            args.record,
            state_timeout=args.state_timeout,
            psi_timeout=args.psi_timeout,
            psi_max_age=args.psi_max_age,
            start_timeout=args.start_timeout,
            state_max_age=args.state_max_age,
            schedule=args.schedule,
            observers=observers,
            plots=plots,
        )
    except zenoh.ZError as exc:
        raise UserError(f"zenoh: {str(exc).split(' at /')[0]}") from exc
