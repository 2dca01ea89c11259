"""The embedded run: the whole method in one process, deterministic, faster than real time.

Per control step (the paper's Algorithm 1, with the Robotarium's safety filter last):
states -> Psi (robust mode) -> mrta.allocator.team_step (rows + MIQP, safety filter,
trace rows; the same function the distributed allocator runs) -> world step
(true, disturbed dynamics). Timings of each part are kept so the benchmark can
say where the time goes.

Psi comes from the a-priori GPs (trained before the run, as in the paper), or, with
online=True, from GPs learned while the team works, starting from no data: every
state of step k >= 1 gives each robot a sample of the interval k-1 -> k, and refits
follow mrta.learner.refit.SteppedLearner's step schedule (a refit started at step k is used
from step k + [learner] refit_delay). The lock-step learner process follows the same
schedule on the same samples, so `mrta launch --online` equals `mrta run --online`.
"""

from __future__ import annotations

import time

from mrta.allocator.team_step import RunStats, team_step
from mrta.config import Scenario, scenario_allocator
from mrta.config.batteries import batteries, stations
from mrta.config.events import Timeline
from mrta.learner.apriori import load_bundle, team_models
from mrta.learner.online import OnlineLearner
from mrta.learner.refit import AsyncRefitter, SteppedLearner
from mrta.run.mission import mission_events, mission_scenario, mission_summary
from mrta.run.outputs import RunResult
from mrta.run.trace import Trace
from mrta.sim.safety import create_safety_filter
from mrta.sim.world import SafetyMonitor, World


def disturbance_models(scenario: Scenario, seed: int) -> dict:
    """The a-priori GPs: the scenario's model file, or a (cached) collection drive and fit.

    Each model predicts once here, at a robot's initial state: that loads the compiled one-state
    prediction (mrta.learner.gp, ~0.5 s in a fresh process) with the models, not in the first control step.
    """
    if scenario.learner.model:
        models = load_bundle(scenario.learner.model)
    else:
        lc = scenario.learner
        models = team_models(
            scenario.robot_ids,
            scenario.models(),
            scenario.world_regions(),
            steps=lc.collect_steps,
            seed=seed,
            dt=scenario.dt,
            capacity=lc.capacity,
            k_c=lc.k_c,
            d_max=lc.d_max,
            share=lc.share,
        )
    for rid, x in zip(scenario.robot_ids, scenario.initial_states()):
        if rid in models:
            models[rid].psi(x)
    return models


def online_learner(scenario: Scenario, seed: int, **overrides) -> OnlineLearner:
    """The scenario's OnlineLearner, untrained ([learner] k_c, d_max, capacity, share, refit_samples,
    optimize_every; `overrides` replace any of them); seed: the optimiser's restarts."""
    lc = scenario.learner
    kw = dict(
        k_c=lc.k_c,
        d_max=lc.d_max,
        capacity=lc.capacity,
        refit_samples=lc.refit_samples,
        optimize_every=lc.optimize_every,
        share=lc.share,
    )
    kw.update({k: v for k, v in overrides.items() if v is not None})
    return OnlineLearner({r.id: r.kind for r in scenario.robots}, seed=seed, **kw)


def stepped_learner(
    scenario: Scenario,
    learner: OnlineLearner,
    *,
    delay: int | None = None,
    refitter: AsyncRefitter | None = None,
    refit_every: float | None = None,
) -> SteppedLearner:
    """The deterministic step schedule of online learning: [learner] refit_delay (steps) and
    refit_every (s, rounded to steps) unless given."""
    lc = scenario.learner
    period = max(1, int(round((refit_every if refit_every is not None else lc.refit_every) / scenario.dt)))
    return SteppedLearner(
        learner, delay=lc.refit_delay if delay is None else delay, period=period, dt=scenario.dt, refitter=refitter
    )


def run_embedded(
    scenario: Scenario,
    mode: str = "robust",
    seed: int = 0,
    models=None,
    progress=None,
    on_step=None,
    online: bool = False,
    refit_delay: int | None = None,
    stop=None,
) -> RunResult:
    """Run the scenario; `models` overrides the disturbance models (robust mode); progress(k, n) is called
    per step, and on_step(k, t, out) with the step's mrta.allocator.team_step.StepOutput (a live view).

    online: robust mode learns its GPs during the run from no data, on the step schedule
    (refit_delay: steps from a refit's start to its use; default [learner] refit_delay).
    stop: an Event (Ctrl-C, SIGTERM) that ends the run after the step in progress, with the steps done as its result.
    """
    ids = scenario.robot_ids
    bodies = scenario.models()
    world = World(
        ids, bodies, scenario.initial_states(), scenario.world_regions(), batteries(scenario), stations(scenario)
    )
    safety = create_safety_filter(**scenario.safety_options(), decompose=scenario.safety_decompose)
    monitor = SafetyMonitor(scenario.arena)
    allocator = scenario_allocator(scenario, mode)
    stats = RunStats()
    t0 = time.perf_counter()
    robust = mode == "robust"
    stepped = (
        stepped_learner(scenario, online_learner(scenario, seed), delay=refit_delay) if robust and online else None
    )
    gps = (models if models is not None else disturbance_models(scenario, seed)) if robust and not online else {}
    stats.add_time("learner_setup", time.perf_counter() - t0)

    trace = Trace(scenario.task_ids)
    timeline = Timeline(scenario.events, scenario.dt)
    n_steps = scenario.steps
    last = None  # the previous world step: what the states of this step measured
    for k in range(n_steps):
        for rid in timeline.take(k * scenario.dt, allocator):  # the mission's events due now (docs/missions.md)
            world.remove(rid)
        prev_ids, ids, bodies = ids, list(world.ids), list(world.models)
        states = [x.copy() for x in world.states]
        t1 = time.perf_counter()
        if stepped is not None:
            if last is not None:  # as the learner process gets them: the RobotState of step k
                for i, rid in enumerate(prev_ids):
                    if rid in ids:
                        stepped.offer(rid, k, states[ids.index(rid)], last.u_applied[i], last.xdot[i])
            psis = [stepped.psi(rid, k, x).vertices for rid, x in zip(ids, states)]
        else:
            psis = [gps[rid].psi(x) if rid in gps else None for rid, x in zip(ids, states)] if gps else None
        stats.add_time("gp_predict", time.perf_counter() - t1)
        charges = list(world.charges) if any(c is not None for c in world.charges) else None
        out = team_step(allocator, safety, k, k * scenario.dt, ids, bodies, states, psis, charges)
        stats.add(out)
        trace.add_block(out.block)
        t2 = time.perf_counter()
        last = world.step(out.u_safe, scenario.dt)
        monitor.update(bodies, world.states, out.u_safe)
        stats.add_time("world", time.perf_counter() - t2)
        if on_step is not None:
            on_step(k, k * scenario.dt, out)
        if progress is not None:
            progress(k + 1, n_steps)
        if stop is not None and stop.is_set():
            break
    events = dict(allocator.events)
    events.update(mission_events(timeline))
    result = RunResult.from_stats(
        stats, mission_scenario(scenario, allocator), mode, seed, trace, monitor.totals, events
    )
    result.tasks = mission_summary(allocator, trace)
    if stepped is not None:
        result.learner = learner_summary(stepped)
    return result


def learner_summary(stepped: SteppedLearner) -> dict:
    """What summary.json reports of an online run's learning: refits, fit errors, late fits, per-model versions."""
    st = stepped.learner.stats()
    models = {}
    for v in st.values():
        models[v["model"]] = {"version": v["model_version"], "samples": v["model_samples"], "refits": v["refits"]}
    return {
        "share": stepped.learner.share,
        "refit_delay": stepped.delay,
        "refit_period": stepped.period,
        "fit_errors": stepped.fit_errors,
        "late": stepped.late,
        "models": models,
    }
