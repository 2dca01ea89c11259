"""The embedded run: the whole method in one process, deterministic, faster than real time.

Per control step (the paper's Algorithm 1, with the Robotarium's safety filter last):
states -> Psi (robust mode) -> rows + MIQP (AdaptiveAllocator) -> safety filter
-> world step (true, disturbed dynamics) -> trace row. Timings of each part are
kept so the benchmark can say where the time goes.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from allocator.controller import AdaptiveAllocator, TeamConfig
from allocator.rows import energies
from learner.apriori import load_bundle, team_models
from mrta.scenario import Scenario
from mrta.trace import Trace
from sim.safety import create_safety_filter
from sim.world import SafetyMonitor, World


def team_config(scenario: Scenario, mode: str) -> TeamConfig:
    return TeamConfig(task_ids=tuple(scenario.task_ids), goals=scenario.goals(),
                      pi_star=np.array([t.pi_star for t in scenario.tasks]),
                      T=np.array([t.T for t in scenario.tasks]), params=scenario.params,
                      gamma=scenario.gamma, beta=scenario.beta, dt=scenario.dt, mode=mode)


def disturbance_models(scenario: Scenario, seed: int) -> dict:
    """The a-priori GPs: the scenario's model file, or a (cached) collection drive and fit."""
    if scenario.learner.model:
        return load_bundle(scenario.learner.model)
    lc = scenario.learner
    return team_models(scenario.robot_ids, scenario.models(), scenario.world_regions(), steps=lc.collect_steps,
                       seed=seed, dt=scenario.dt, capacity=lc.capacity, k_c=lc.k_c, d_max=lc.d_max)


@dataclass
class RunResult:
    scenario: Scenario
    mode: str
    seed: int
    trace: Trace
    violations: dict
    events: dict
    timing: dict  # seconds per part, summed over the run
    solve_times: list = field(default_factory=list)
    statuses: dict = field(default_factory=dict)
    filter_fallbacks: int = 0


def run_embedded(scenario: Scenario, mode: str = "robust", seed: int = 0, models=None,
                 progress=None) -> RunResult:
    """Run the scenario; `models` overrides the disturbance models (robust mode); progress(k, n) is called per step."""
    ids, kinds = scenario.robot_ids, [r.kind for r in scenario.robots]
    bodies = scenario.models()
    world = World(ids, bodies, scenario.initial_states(), scenario.world_regions())
    safety = create_safety_filter(safety_radius=scenario.safety_radius, barrier_gain=scenario.barrier_gain)
    monitor = SafetyMonitor()
    s0 = scenario.initial_specializations()
    allocator = AdaptiveAllocator(team_config(scenario, mode), {rid: s0[i] for i, rid in enumerate(ids)})
    timing = {"learner_setup": 0.0, "gp_predict": 0.0, "miqp": 0.0, "rows_and_update": 0.0,
              "safety_filter": 0.0, "world": 0.0, "trace": 0.0}
    t0 = time.perf_counter()
    gps = (models if models is not None else disturbance_models(scenario, seed)) if mode == "robust" else {}
    timing["learner_setup"] = time.perf_counter() - t0

    goals, task_ids = scenario.goals(), scenario.task_ids
    trace = Trace(task_ids)
    solve_times, statuses, fallbacks = [], {}, 0
    n_steps = scenario.steps
    for k in range(n_steps):
        states = [x.copy() for x in world.states]
        t1 = time.perf_counter()
        psis = [gps[rid].psi(x) if rid in gps else None for rid, x in zip(ids, states)] if gps else None
        t2 = time.perf_counter()
        decision = allocator.step(ids, bodies, states, psis)
        t3 = time.perf_counter()
        u_safe, info = safety(bodies, states, decision.u)
        if info["status"] != "ok":
            fallbacks += 1
        t4 = time.perf_counter()
        allocator.commit(ids, u_safe)
        for i, (rid, kind, model, x) in enumerate(zip(ids, kinds, bodies, states)):
            p = model.output(x)
            m = int(decision.top[i])
            row = {"step": k, "t": k * scenario.dt, "robot": rid, "kind": kind, "x": float(x[0]), "y": float(x[1]),
                   "theta": float(x[2]) if kind == "unicycle" else 0.0, "px": float(p[0]), "py": float(p[1]),
                   "task": task_ids[m] if m >= 0 else "",
                   "energy": float(energies(model, x, goals[m:m + 1])[0]) if m >= 0 else 0.0,
                   "u1": float(u_safe[i, 0]), "u2": float(u_safe[i, 1]),
                   "wx": float(decision.w[i, 0]), "wy": float(decision.w[i, 1]), "solver": decision.status}
            row.update({f"s_{tid}": float(decision.s[i, j]) for j, tid in enumerate(task_ids)})
            trace.add(row)
        t5 = time.perf_counter()
        world.step(u_safe, scenario.dt)
        monitor.update(bodies, world.states, u_safe)
        t6 = time.perf_counter()
        timing["gp_predict"] += t2 - t1
        timing["miqp"] += decision.solve_time
        timing["rows_and_update"] += (t3 - t2) - decision.solve_time
        timing["safety_filter"] += t4 - t3
        timing["trace"] += t5 - t4
        timing["world"] += t6 - t5
        solve_times.append(decision.solve_time)
        statuses[decision.status] = statuses.get(decision.status, 0) + 1
        if progress is not None:
            progress(k + 1, n_steps)
    return RunResult(scenario, mode, seed, trace, monitor.totals, dict(allocator.events), timing,
                     solve_times, statuses, fallbacks)
