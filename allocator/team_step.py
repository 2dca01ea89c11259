"""One control step of the team, transport-free: the loop body shared by the embedded run and the allocator process.

    rows + MIQP (AdaptiveAllocator.step) -> safety filter, always last -> commit -> trace rows

The caller supplies the states (from its World, or from the robots' messages)
and the Psi hulls (from its GP models, or from the learner's messages), and
afterwards moves the robots with `StepOutput.u_safe` (World.step, or one
Command per robot). Nothing here knows about clocks or transports, so the
embedded run and the distributed allocator compute bit-identical steps from
identical inputs: that is what makes the lock-step trace equal the embedded one.

`RunStats` accumulates what `mrta.run.embedded.RunResult` reports (timings, solve
times, solver statuses, safety-filter fallbacks) over the steps of a run.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mrta.allocator.controller import AdaptiveAllocator
from mrta.allocator.decision import Decision
from mrta.allocator.tasks import TaskSet
from mrta.allocator.trace_block import TraceBlock, trace_block
from mrta.sim.kinds import RobotModel

# The parts of a step whose time a run reports (seconds summed over the run).
TIMING_KEYS = ("learner_setup", "gp_predict", "miqp", "rows_and_update", "safety_filter", "world", "trace")


@dataclass
class StepOutput:
    decision: Decision
    u_safe: np.ndarray  # (N, 2) the inputs to apply, after the safety filter
    filter_info: dict[str, Any]
    block: TraceBlock  # the step's trace rows as columns (mrta.run.trace), one row per robot, in `ids` order
    timing: dict[str, float]  # this step's share of TIMING_KEYS (miqp, rows_and_update, safety_filter, trace)
    tasks: TaskSet | None = None  # the step's tasks (the active ones then), in the order of decision's columns

    @property
    def rows(self) -> list[dict[str, Any]]:
        """The trace rows as dicts (a live view's input)."""
        return self.block.rows()

    @property
    def filter_fallback(self) -> bool:
        return self.filter_info.get("status") != "ok"


def team_step(
    allocator: AdaptiveAllocator,
    safety: Callable[..., tuple[Any, dict[str, Any]]],
    k: int,
    t: float,
    ids: Sequence[str],
    models: Sequence[RobotModel],
    states: Sequence[np.ndarray],
    psis: Sequence[Any] | None,
    charges: Sequence[float | None] | None = None,
    on_inputs: Callable[[np.ndarray], None] | None = None,
) -> StepOutput:
    """Step k (time t, s) for the robots `ids` at `states`; psis: one (p, n) array or None per robot, or None;
    charges: each robot's battery charge (J), None where it has no battery reading; on_inputs(u_safe): called
    as soon as the filter has answered, before the memory and the trace rows (a real-time node's commands go
    out then: nothing after the filter changes them).

    `safety` is a filter from sim.safety.create_safety_filter. The allocator's
    memory is committed with the filtered inputs, as the robots will apply them.
    """
    ids = list(ids)
    t0 = time.perf_counter()
    tasks = allocator.config.tasks  # before the step: a task done by its rule leaves the config after it
    decision = allocator.step(ids, models, states, psis, t, charges)
    t1 = time.perf_counter()
    u_safe, info = safety(models, states, decision.u)
    t2 = time.perf_counter()
    if on_inputs is not None:
        on_inputs(np.asarray(u_safe))
        t2b = time.perf_counter()
    else:
        t2b = t2
    allocator.commit(ids, u_safe)
    block = trace_block(k, t, ids, models, states, decision, u_safe, tasks, charges)
    t3 = time.perf_counter()
    timing = {
        "miqp": decision.solve_time,
        "rows_and_update": (t1 - t0) - decision.solve_time,
        "safety_filter": t2 - t1,
        "trace": t3 - t2b,  # the caller times its own on_inputs
    }
    return StepOutput(decision, np.asarray(u_safe), info, block, timing, tasks)


@dataclass
class RunStats:
    """Per-run sums of what team_step reports (plus the caller's own parts, via `add_time`)."""

    timing: dict[str, float] = field(default_factory=lambda: {k: 0.0 for k in TIMING_KEYS})
    solve_times: list[float] = field(default_factory=list)
    statuses: dict[str, int] = field(default_factory=dict)
    filter_fallbacks: int = 0

    def add(self, out: StepOutput) -> None:
        for key, v in out.timing.items():
            self.add_time(key, v)
        self.solve_times.append(out.decision.solve_time)
        self.statuses[out.decision.status] = self.statuses.get(out.decision.status, 0) + 1
        if out.filter_fallback:
            self.filter_fallbacks += 1

    def add_time(self, key: str, seconds: float) -> None:
        self.timing[key] = self.timing.get(key, 0.0) + seconds
