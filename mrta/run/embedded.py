"""The embedded run: the whole method in one process, deterministic, faster than real time.

Per control step (the paper's Algorithm 1, with the Robotarium's safety filter last):
states -> Psi (robust mode) -> allocator.team_step (rows + MIQP, safety filter,
trace rows; the same function the distributed allocator runs) -> world step
(true, disturbed dynamics). Timings of each part are kept so the benchmark can
say where the time goes.
"""
from __future__ import annotations

import time
import numpy as np

from allocator.controller import AdaptiveAllocator
from allocator.team_step import RunStats, team_step
from learner.apriori import load_bundle, team_models
from mrta.config import Scenario, team_config
from mrta.run.outputs import RunResult
from mrta.run.trace import Trace
from sim.safety import create_safety_filter
from sim.world import SafetyMonitor, World


def disturbance_models(scenario: Scenario, seed: int) -> dict:
    """The a-priori GPs: the scenario's model file, or a (cached) collection drive and fit."""
    if scenario.learner.model:
        return load_bundle(scenario.learner.model)
    lc = scenario.learner
    return team_models(scenario.robot_ids, scenario.models(), scenario.world_regions(), steps=lc.collect_steps,
                       seed=seed, dt=scenario.dt, capacity=lc.capacity, k_c=lc.k_c, d_max=lc.d_max)


def run_embedded(scenario: Scenario, mode: str = "robust", seed: int = 0, models=None,
                 progress=None, on_step=None) -> RunResult:
    """Run the scenario; `models` overrides the disturbance models (robust mode); progress(k, n) is called
    per step, and on_step(k, t, out) with the step's allocator.team_step.StepOutput (a live view)."""
    ids = scenario.robot_ids
    bodies = scenario.models()
    world = World(ids, bodies, scenario.initial_states(), scenario.world_regions())
    safety = create_safety_filter(**scenario.safety_options(), decompose=scenario.safety_decompose)
    monitor = SafetyMonitor()
    s0 = scenario.initial_specializations()
    allocator = AdaptiveAllocator(team_config(scenario, mode), {rid: s0[i] for i, rid in enumerate(ids)})
    stats = RunStats()
    t0 = time.perf_counter()
    gps = (models if models is not None else disturbance_models(scenario, seed)) if mode == "robust" else {}
    stats.add_time("learner_setup", time.perf_counter() - t0)

    trace = Trace(scenario.task_ids)
    n_steps = scenario.steps
    for k in range(n_steps):
        states = [x.copy() for x in world.states]
        t1 = time.perf_counter()
        psis = [gps[rid].psi(x) if rid in gps else None for rid, x in zip(ids, states)] if gps else None
        stats.add_time("gp_predict", time.perf_counter() - t1)
        out = team_step(allocator, safety, k, k * scenario.dt, ids, bodies, states, psis)
        stats.add(out)
        for row in out.rows:
            trace.add(row)
        t2 = time.perf_counter()
        world.step(out.u_safe, scenario.dt)
        monitor.update(bodies, world.states, out.u_safe)
        stats.add_time("world", time.perf_counter() - t2)
        if on_step is not None:
            on_step(k, k * scenario.dt, out)
        if progress is not None:
            progress(k + 1, n_steps)
    return RunResult.from_stats(stats, scenario, mode, seed, trace, monitor.totals, dict(allocator.events))
