"""The loop benchmark's instrumented nodes: `mrta allocator` and `mrta agent` with observers that note times.

`python -m mrta.bench.loop allocator|agent <the node's arguments>` (see __main__.py) runs the node's own
command with observers (mrta.allocator.node.node.Observers, mrta.agents.node.AgentObservers) that write their
records, as JSON, into the directory named by $MRTA_BENCH_LOOP_HOOK. The wire format, the QoS and the
algorithm are untouched, and no extra subscriber loads the router.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

HOOK_ENV = "MRTA_BENCH_LOOP_HOOK"  # the directory where the instrumented nodes write their records
# `MRTA_BENCH_PROFILE=r5` (a robot id, or "allocator"): that node runs under cProfile, its statistics written to
# <hook dir>/<node>.prof at exit (read them with `python -m pstats`); the bench keeps the directory then
PROFILE_ENV = "MRTA_BENCH_PROFILE"


def _profiled(name: str, run):
    """run(), under cProfile when $MRTA_BENCH_PROFILE names this node (its statistics to <hook dir>/<name>.prof)."""
    if os.environ.get(PROFILE_ENV) != name:
        return run()
    import cProfile

    prof = cProfile.Profile()
    try:
        return prof.runcall(run)
    finally:
        prof.dump_stats(str(Path(os.environ[HOOK_ENV]) / f"{name}.prof"))


def allocator_observers(path: str):
    """Observers (mrta.allocator.node.Observers) that record, per real-time step, the states used and the seqs sent.

    Each StepRecord gives the step's times, the (step, t, receipt time) of every state it used and the
    seq of every command it sent; at the end the records go atomically to `path` as JSON.
    """
    from mrta.allocator.node.node import Observers

    rec: dict = {"steps": [], "t0": None}

    def start(node) -> None:
        rec["t0"] = time.monotonic()  # the real-time loop's own t0 is taken microseconds later

    def step(r) -> None:
        rec["steps"].append(
            {
                "k": int(r.k),
                "t": float(r.t),
                "t_in": r.t_in,
                "t_out": r.t_out,
                "t_solved": r.t_solved,
                "t_sent": r.t_sent,
                "grid": r.grid,
                "seq0": int(r.seqs[0]) if r.seqs else -1,
                "seq1": int(r.seqs[-1]) + 1 if r.seqs else -1,
                "ids": list(r.ids),
                "used": [list(u) for u in r.used],
                "miqp": float(r.miqp),
                "timing": {k: float(v) for k, v in r.timing.items()},
            }
        )

    def end(node) -> None:
        rec["t_end"] = time.monotonic()
        rec["events"] = dict(node.events)
        rec["dropped"] = {f"{t}/{r}": n for (t, r), n in sorted(node.drops.snapshot().items())}
        rec["dt"] = node.dt
        tmp = f"{path}.tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(rec, fh)
        os.replace(tmp, path)

    return Observers(start=[start], step=[step], end=[end])


def agent_observers(records: dict, on_allocator_gone=None):
    """Observers (mrta.agents.node.AgentObservers) that note when each state left and each command arrived.

    Each RobotState's (seq, monotonic time just before the put) goes to records["pub"]; each
    valid command's (seq, arrival time in the zenoh callback, before decoding), stale or not, to
    records["rx"]; when the allocator's liveliness token goes away (its run is over)
    `on_allocator_gone()` is called, so the records are saved before the agent is asked to stop.
    """
    from mrta.agents.node.inbox import AgentObservers

    pub, rx = records.setdefault("pub", []), records.setdefault("rx", [])
    return AgentObservers(
        state=[lambda msg, t: pub.append((int(msg.seq), t))],
        command=[lambda msg, t: rx.append((int(msg.seq), t))],
        allocator_gone=[on_allocator_gone] if on_allocator_gone is not None else [],
    )


def _dump_stacks_on_sigusr1() -> None:
    """A child that hangs at teardown gets SIGUSR1 before SIGKILL: its threads' stacks go to its log."""
    import faulthandler

    faulthandler.register(signal.SIGUSR1, all_threads=True)


def _node_args(add_command, name: str, argv: list):
    """`mrta <name> <argv>` parsed by the node's own arguments (mrta.agents.arguments, mrta.allocator.node.arguments)."""
    import argparse

    parser = argparse.ArgumentParser(prog="mrta")
    add_command(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args([name, *argv])


def allocator_child(argv: list) -> int:
    """`python -m mrta.bench.loop allocator <mrta allocator arguments>`."""
    from mrta.allocator.node.arguments import add_command
    from mrta.allocator.node.process import cmd_allocator

    _dump_stacks_on_sigusr1()
    args = _node_args(add_command, "allocator", argv)
    observers = allocator_observers(str(Path(os.environ[HOOK_ENV]) / "allocator.json"))
    return _profiled("allocator", lambda: cmd_allocator(args, observers=observers, plots=False))


def agent_child(argv: list) -> int:
    """`python -m mrta.bench.loop agent --id ID <mrta agent arguments>`: the records go to <hook dir>/agent-ID.json."""
    from mrta.agents.arguments import add_command
    from mrta.agents.node.process import cmd_agent

    _dump_stacks_on_sigusr1()
    args = _node_args(add_command, "agent", argv)
    path = Path(os.environ[HOOK_ENV]) / f"agent-{args.id}.json"
    records: dict = {"robot": args.id}
    lock = threading.Lock()

    def save() -> None:  # from the zenoh callback thread, then from the main thread at exit
        with lock:
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps(records))
            os.replace(tmp, path)

    try:  # saved when the run ends, whatever happens next
        observers = agent_observers(records, on_allocator_gone=save)
        return _profiled(args.id, lambda: cmd_agent(args, observers=observers))
    finally:
        save()
